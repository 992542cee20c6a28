"""Output files: written whole or not at all, never over a file we did not write."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import tempfile
import threading
from collections.abc import Iterator, Mapping, Sequence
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
    output marker in its first kilobytes) or ``force`` is set. The folder is
    probed by creating and removing a temporary file in it, which is the only
    reliable test of writability (read-only mounts, immutable folders, /proc).

    Raises:
        OutputFileError: the folder does not exist or cannot be written, the
            path is a folder, or an existing file was not written by handgrasp
            (and ``force`` is off).
    """
    p = Path(path)
    if not str(path):
        raise OutputFileError(str(p), "the path is empty")
    if p.is_dir():
        raise OutputFileError(str(p), "it is a directory")
    parent = _parent(p)
    if not parent.is_dir():
        raise OutputFileError(str(p), f"the folder {str(parent)!r} does not exist")
    if p.exists() and not force and not _written_by_us(p):
        raise OutputFileError(
            str(p),
            "the file exists and was not written by handgrasp; choose another path "
            "or pass --force to replace it",
        )
    with _interrupts_held():  # a Ctrl-C in here would leave the probe behind
        try:
            fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".probe", dir=parent)
        except OSError as exc:
            raise OutputFileError(
                str(p), f"the folder {str(parent)!r} is not writable ({_reason(exc)})"
            ) from None
        try:
            os.close(fd)
        finally:
            _unlink(probe)
    return p


@contextlib.contextmanager
def _interrupts_held() -> Iterator[None]:
    """Hold Ctrl-C back while a few file operations run: a SIGINT that arrives meanwhile
    is recorded and handed to the previous handler right after them (so it raises
    there). Python runs signal handlers in the main thread whichever thread the signal
    reaches, so the handler is swapped there; elsewhere, or where the handler was not
    set from Python, nothing is held (the callers also clean up on any exception)."""
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or previous is None:
        yield
        return
    caught: list[Any] = []

    def hold(signum: int, frame: Any) -> None:
        caught.append(frame)

    signal.signal(signal.SIGINT, hold)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            if callable(previous):
                previous(signal.SIGINT, caught[0])
            elif previous == signal.SIG_DFL:
                os.kill(os.getpid(), signal.SIGINT)


def check_output_paths(
    paths: Mapping[str, str | os.PathLike[str] | None], *, force: bool = False
) -> dict[str, Path]:
    """Check every output of one command (option name -> path or None) before any work.

    Raises:
        OutputFileError: a path cannot be written (see :func:`check_output_path`),
            or two options name the same file.
    """
    out: dict[str, Path] = {}
    seen: dict[str, str] = {}
    for option, path in paths.items():
        if path is None:
            continue
        p = check_output_path(path, force=force)
        key = os.path.realpath(p)
        if key in seen:
            raise OutputFileError(
                str(p), f"{seen[key]} and {option} name the same file; give two different paths"
            )
        seen[key] = option
        out[option] = p
    return out


#: Set by the command line when Ctrl-C was pressed during the command: a library
#: that swallowed the ``KeyboardInterrupt`` (trimesh's imports catch ``BaseException``,
#: an exception in a finalizer is only printed) must not let the outputs be written.
INTERRUPTED = False


def write_all(texts: Sequence[tuple[Path, str]]) -> None:
    """Write several output files so that either all of them land or none does.

    Each text goes to a temporary file beside its target first; only when all
    are written are they renamed into place. On any OS error the temporary
    files, and targets already renamed in this call, are removed.

    Raises:
        OutputFileError: an OS error while writing or renaming (one line).
        KeyboardInterrupt: Ctrl-C was pressed during the command (:data:`INTERRUPTED`).
    """
    if INTERRUPTED:
        raise KeyboardInterrupt
    temps: list[tuple[str, Path]] = []
    placed: list[Path] = []
    current: Path | None = None
    with _interrupts_held():
        try:
            for path, text in texts:
                current = path
                temps.append((_write_temp(path, text), path))
            for tmp, path in temps:
                current = path
                os.replace(tmp, path)
                placed.append(path)
        except BaseException as exc:  # OS errors, and an interrupt where none is held
            for tmp, path in temps:
                if path not in placed:
                    _unlink(tmp)
            for path in placed:
                _unlink(path)
            if isinstance(exc, OSError):
                raise OutputFileError(str(current), _reason(exc)) from None
            raise


def _parent(p: Path) -> Path:
    return p.parent if str(p.parent) else Path(".")


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _unlink(path: str | os.PathLike[str]) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _write_temp(path: Path, text: str) -> str:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=_parent(path))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        # mkstemp creates the file private (0600); give it the usual mode.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
    except BaseException:
        _unlink(tmp)
        raise
    return tmp


def _written_by_us(p: Path) -> bool:
    try:
        with p.open("rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return b'"schema": "handgrasp.' in head or b"<!-- handgrasp.report" in head


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place.

    Raises:
        OutputFileError: an OS error while writing (nothing is left behind).
    """
    write_all([(Path(path), text)])


def json_text(data: dict[str, Any]) -> str:
    """A JSON document as handgrasp writes it (``schema`` key first, 2-space indent)."""
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike[str], data: dict[str, Any]) -> None:
    """Write a JSON document atomically (``schema`` key first, 2-space indent)."""
    atomic_write_text(path, json_text(data))
