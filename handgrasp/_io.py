"""Output files: written whole or not at all, never over a file we did not write."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from handgrasp.exceptions import HandGraspError

#: Every file handgrasp writes carries this marker, so that it may later be
#: replaced without asking; any other existing file is left alone.
OUTPUT_MARKER = "handgrasp."


class OutputFileError(HandGraspError):
    """An output path that cannot or must not be written."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"cannot write {path!r}: {reason}")


def check_output_path(path: str | os.PathLike[str], *, force: bool = False) -> Path:
    """Validate an output path before any work is done.

    An existing file is replaced only if handgrasp wrote it (it holds the
    output marker in its first kilobytes) or ``force`` is set.

    Raises:
        OutputFileError: the folder does not exist, the path is a folder, or an
            existing file was not written by handgrasp (and ``force`` is off).
    """
    p = Path(path)
    if p.is_dir():
        raise OutputFileError(str(p), "it is a directory")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OutputFileError(str(p), f"the folder {str(parent)!r} does not exist")
    if p.exists() and not force and not _written_by_us(p):
        raise OutputFileError(
            str(p),
            "the file exists and was not written by handgrasp; choose another path "
            "or pass --force to replace it",
        )
    return p


def _written_by_us(p: Path) -> bool:
    try:
        with p.open("rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return b'"schema": "handgrasp.' in head or b"<!-- handgrasp.report" in head


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        # mkstemp creates the file private (0600); give it the usual mode.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_json(path: str | os.PathLike[str], data: dict[str, Any]) -> None:
    """Write a JSON document atomically (``schema`` key first, 2-space indent)."""
    atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")
