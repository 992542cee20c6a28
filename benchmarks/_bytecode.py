"""Bytecode of the handgrasp package, written before a benchmark times fresh processes.

An installed package has its bytecode (pip compiles it on install), and Python
writes it on the first import of an editable install -- unless
``PYTHONDONTWRITEBYTECODE`` is set, when every process compiles all of
handgrasp's sources again (about 0.1-0.2 s for ``regions``, 15 modules). The
start-up benchmarks measure what a user's process costs, so they write the
bytecode first (into the package's ``__pycache__`` folders, as Python itself
would); ``--source-compile`` skips this, for the cost with sources only (the
bytecode of earlier runs stays: delete ``__pycache__`` to measure that).
"""

from __future__ import annotations

import compileall
import importlib.util
from pathlib import Path


def compile_package() -> int:
    """Write (or refresh) the bytecode of every handgrasp module; return how many."""
    spec = importlib.util.find_spec("handgrasp")
    if spec is None or spec.origin is None:
        raise SystemExit("handgrasp is not importable")
    root = Path(spec.origin).parent
    # py_compile writes even when sys.dont_write_bytecode is set.
    if not compileall.compile_dir(root, quiet=1):
        raise SystemExit(f"could not compile the sources under {root}")
    return sum(1 for _ in root.rglob("*.py"))
