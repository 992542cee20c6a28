"""Run a benchmark's measurements on the code of an earlier commit, in the same run.

:class:`Baseline` extracts ``handgrasp/`` and ``tests/`` of a git revision
(``git archive``) into a temporary directory and starts the calling benchmark
script again as a server (``--serve``) with that directory first on
``PYTHONPATH``; :meth:`Baseline.call` runs one of the script's measurement
functions there and returns its JSON result. The benchmark alternates its
own measurements with the baseline's, so both see the same machine load.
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
        return json.loads(line)

    def close(self) -> None:
        if self._proc.stdin is not None:
            self._proc.stdin.close()
        self._proc.wait(timeout=60)
        self._tmp.cleanup()


def _where() -> str:
    import handgrasp

    return str(Path(handgrasp.__file__).resolve())


def serve(functions: dict[str, Callable[..., Any]]) -> None:
    """Answer :meth:`Baseline.call` requests on stdin/stdout until stdin closes."""
    table = {"_where": _where, **functions}
    out = sys.stdout
    for line in sys.stdin:
        request = json.loads(line)
        with contextlib.redirect_stdout(sys.stderr):
            result = table[request["fn"]](**request["kwargs"])
        out.write(json.dumps(result) + "\n")
        out.flush()
