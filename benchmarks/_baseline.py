"""Run a benchmark's measurements on the code of an earlier commit, in the same run.

:class:`Baseline` extracts ``handgrasp/`` and ``tests/`` of a git revision
(``git archive``) into a temporary directory and starts the calling benchmark
script again as a server (``--serve``) with that directory first on
``PYTHONPATH``; :meth:`Baseline.call` runs one of the script's measurement
functions there and returns its JSON result. The benchmark alternates its
own measurements with the baseline's, so both see the same machine load.

The server imports only the baseline's code: a module the revision lacks is
an ``ImportError`` there (not the checkout's module, which an editable install
would otherwise supply), and a measurement that fails in the server comes back
as :class:`BaselineError` with the server still running.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
#: The commit before issue 11's changes ("today's pipeline").
DEFAULT_REV = "33c9ae0"


class BaselineError(RuntimeError):
    """A measurement failed in the baseline server (e.g. the revision lacks a module)."""


class Baseline:
    """A server process running ``script``'s functions on the code of ``rev``."""

    def __init__(self, script: str, rev: str = DEFAULT_REV) -> None:
        self.rev = rev
        self._tmp = tempfile.TemporaryDirectory(prefix="handgrasp-baseline-")
        # Later revisions keep the bundled hands in robots/ (next to handgrasp/).
        has_robots = (
            subprocess.run(
                ["git", "-C", str(REPO), "cat-file", "-e", f"{rev}:robots"], capture_output=True
            ).returncode
            == 0
        )
        paths = ["handgrasp", "tests"] + (["robots"] if has_robots else [])
        archive = subprocess.run(
            ["git", "-C", str(REPO), "archive", rev, *paths],
            capture_output=True,
            check=True,
        ).stdout
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(self._tmp.name, filter="data")
        env = {**os.environ, "PYTHONPATH": self._tmp.name, "HANDGRASP_BASELINE_REV": rev}
        self._proc = subprocess.Popen(
            [sys.executable, str(Path(script).resolve()), "--serve"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=self._tmp.name,
        )
        where = self.call("_where")
        if not str(where).startswith(self._tmp.name):
            raise RuntimeError(f"baseline server imported handgrasp from {where}")

    @property
    def path(self) -> str:
        """The directory holding the baseline's ``handgrasp/`` and ``tests/``."""
        return self._tmp.name

    def call(self, fn: str, /, **kwargs: Any) -> Any:
        """``fn(**kwargs)`` in the baseline process; JSON in, JSON out."""
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._proc.stdin.write(json.dumps({"fn": fn, "kwargs": kwargs}) + "\n")
        self._proc.stdin.flush()
        line = self._proc.stdout.readline()
        if not line:
            raise RuntimeError(f"baseline server ({self.rev}) ended while running {fn}")
        out = json.loads(line)
        if isinstance(out, dict) and "__error__" in out:
            raise BaselineError(f"{fn} failed on {self.rev}: {out['__error__']}")
        return out

    def close(self) -> None:
        if self._proc.stdin is not None:
            self._proc.stdin.close()
        self._proc.wait(timeout=60)
        self._tmp.cleanup()


def _where() -> str:
    import handgrasp

    return str(Path(handgrasp.__file__).resolve())


def _isolate() -> None:
    """Drop import finders that map ``handgrasp`` to the checkout (editable installs).

    They answer for any ``handgrasp.*`` name that the baseline's tree lacks,
    which would mix the checkout's modules into the baseline's code.
    """
    sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]


def serve(functions: dict[str, Callable[..., Any]]) -> None:
    """Answer :meth:`Baseline.call` requests on stdin/stdout until stdin closes."""
    _isolate()
    table = {"_where": _where, **functions}
    out = sys.stdout
    for line in sys.stdin:
        request = json.loads(line)
        with contextlib.redirect_stdout(sys.stderr):
            try:
                result = table[request["fn"]](**request["kwargs"])
            except Exception as exc:  # reported to the caller; the server goes on
                result = {"__error__": f"{type(exc).__name__}: {exc}"}
        out.write(json.dumps(result) + "\n")
        out.flush()
