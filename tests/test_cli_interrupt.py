"""Ctrl-C on the command line: exit 130 and no output, also when the interrupt
lands inside an import that swallows it (trimesh guards its optional imports with
``except BaseException``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from handgrasp import _io, cli

pytestmark = pytest.mark.skipif(
    not hasattr(signal, "SIGINT") or os.name != "posix", reason="POSIX signals"
)

# A child that runs the command line as a program, with an import hook that is
# Ctrl-C'd while trimesh is being imported and swallows what it gets, as trimesh's
# guarded imports do; it says on stderr whether it swallowed an interrupt.
_CHILD = textwrap.dedent(
    """
    import os, signal, sys, time

    class GuardedImport:
        fired = False

        def find_spec(self, name, path=None, target=None):
            if name == "trimesh" and not GuardedImport.fired and os.environ.get("HG_KILL"):
                GuardedImport.fired = True
                try:
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(0.3)
                except BaseException:
                    print("swallowed", file=sys.stderr)
            return None

    sys.meta_path.insert(0, GuardedImport())
    sys.argv = ["handgrasp", *sys.argv[1:]]
    from handgrasp import cli
    from handgrasp.cli import main

    if os.environ.get("HG_NO_GUARD"):  # the command line as it was before the guard
        cli._interrupts_after_imports = lambda: None

    raise SystemExit(main())
    """
)


def _run_child(tmp_path: Path, *args: str, **env_extra: str) -> subprocess.CompletedProcess[str]:
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root), HANDGRASP_CACHE_DIR="", **env_extra)
    return subprocess.run(
        [sys.executable, "-c", _CHILD, *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


_PLAN = ("plan", "box", "--scale", "1.5", "--auto", "--top", "2", "--json")


def test_ctrl_c_inside_a_guarded_import_still_stops_the_command(tmp_path):
    out = tmp_path / "plan.json"
    done = _run_child(tmp_path, *_PLAN, str(out), HG_KILL="1")
    assert done.returncode == 130, done.stderr
    assert "swallowed" not in done.stderr  # held back during the import, raised after it
    assert done.stderr.strip().endswith("handgrasp: interrupted"), done.stderr
    assert "Traceback" not in done.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_scene_reproduces_the_swallowed_interrupt_without_the_guard(tmp_path):
    # The same child without the guard: the interrupt is swallowed in the import and
    # the command runs to its end (what users saw), so the test above can fail.
    out = tmp_path / "plan.json"
    done = _run_child(tmp_path, *_PLAN, str(out), HG_KILL="1", HG_NO_GUARD="1")
    assert "swallowed" in done.stderr
    assert done.returncode == 0 and out.is_file(), done.stderr


def test_the_same_child_without_ctrl_c_writes_its_output(tmp_path):
    out = tmp_path / "plan.json"
    done = _run_child(tmp_path, *_PLAN, str(out))
    assert done.returncode == 0, done.stderr
    assert out.is_file() and "swallowed" not in done.stderr


def test_in_import_sees_the_import_system_on_the_stack(tmp_path, monkeypatch):
    (tmp_path / "hg_probe_module.py").write_text(
        "import sys\nfrom handgrasp import cli\nINSIDE = cli._in_import(sys._getframe())\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import hg_probe_module  # type: ignore[import-not-found]

    assert hg_probe_module.INSIDE is True
    assert cli._in_import(sys._getframe()) is False


@pytest.fixture
def default_sigint():
    """SIGINT raising KeyboardInterrupt, as in a terminal (a run under nohup or in a
    background job starts with it ignored); the caller's handler is put back after."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_an_interrupt_seen_during_the_command_blocks_every_later_output(tmp_path, default_sigint):
    restore = cli._interrupts_after_imports()
    assert restore is not None  # pytest runs tests in the main thread
    try:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        assert _io.INTERRUPTED
        # As if a library had swallowed it: the outputs still do not land.
        with pytest.raises(KeyboardInterrupt):
            _io.write_all([(tmp_path / "a.json", "{}"), (tmp_path / "b.html", "")])
        assert list(tmp_path.iterdir()) == []
    finally:
        restore()
    assert not _io.INTERRUPTED
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    _io.write_all([(tmp_path / "a.json", "{}")])
    assert (tmp_path / "a.json").read_text() == "{}"


def test_a_process_started_with_ctrl_c_ignored_keeps_it_ignored():
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert cli._interrupts_after_imports() is None
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


def test_ctrl_c_during_the_output_probe_or_writes_lands_after_them(tmp_path, default_sigint):
    """A Ctrl-C that arrives while the output folder is probed or the outputs are
    renamed into place is held back and raised right after: no probe or temporary
    file is left, and the outputs land whole (as in the Ctrl-C test above, where the
    retried interrupt once hit the probe)."""
    real_close, real_replace = os.close, os.replace
    fired = []

    def close_then_interrupt(fd):
        real_close(fd)
        if not fired:
            fired.append("probe")
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.MonkeyPatch.context() as m:
        m.setattr(_io.os, "close", close_then_interrupt)
        with pytest.raises(KeyboardInterrupt):
            _io.check_output_path(tmp_path / "plan.json")
            time.sleep(1.0)  # not reached: the held interrupt is raised on leaving
    assert fired == ["probe"] and list(tmp_path.iterdir()) == []

    def replace_then_interrupt(src, dst):
        real_replace(src, dst)
        if len(fired) == 1:
            fired.append("write")
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.MonkeyPatch.context() as m:
        m.setattr(_io.os, "replace", replace_then_interrupt)
        with pytest.raises(KeyboardInterrupt):
            _io.write_all([(tmp_path / "a.json", "{}"), (tmp_path / "b.html", "<p>")])
    assert fired == ["probe", "write"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.html"]
    assert (tmp_path / "b.html").read_text() == "<p>"


def test_an_interrupt_raised_inside_the_writes_leaves_nothing(tmp_path):
    """Where the interrupt is not held (a raised KeyboardInterrupt, another thread),
    the temporary files and the outputs already renamed are removed."""
    real_replace = os.replace
    calls = []

    def replace_once_then_raise(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real_replace(src, dst)

    with pytest.MonkeyPatch.context() as m:
        m.setattr(_io.os, "replace", replace_once_then_raise)
        with pytest.raises(KeyboardInterrupt):
            _io.write_all([(tmp_path / "a.json", "{}"), (tmp_path / "b.html", "<p>")])
    assert len(calls) == 2 and list(tmp_path.iterdir()) == []
