"""The command line's deferred start-up modules (:mod:`handgrasp._startup`).

Each check runs in a fresh interpreter: the placeholders only matter before
the modules are imported, and the test process has imported them already.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from handgrasp.cli import main


def _python(code: str, *, cwd: Path | None = None) -> str:
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_placeholders_load_the_real_modules_on_first_use():
    out = _python(
        """
        import sys
        from handgrasp import _startup
        print(sorted(_startup.prepare()))
        import scipy.ndimage, numpy.testing
        from scipy import ndimage
        print(type(ndimage).__name__, type(numpy.testing).__name__)
        import trimesh  # imports scipy.ndimage through trimesh.voxel: stays deferred
        print(type(sys.modules["scipy.ndimage"]).__name__)
        import numpy as np
        delta = np.zeros((5, 5)); delta[2, 2] = 1.0
        blurred = ndimage.gaussian_filter(delta, 1.0)  # the first read loads it
        print(type(ndimage).__name__, round(float(blurred.sum()), 12), blurred[2, 2] < 1.0)
        np.testing.assert_allclose(1.0, 1.0 + 1e-12)
        print(type(sys.modules["numpy.testing"]).__name__, "assert_allclose" in dir(np.testing))
        print("numpy.f2py" in _startup.defer())
        """
    )
    lines = out.splitlines()
    assert lines[0] == "['numpy.f2py', 'numpy.testing', 'scipy.ndimage']"
    assert lines[1] == "_Deferred _Deferred"
    assert lines[2] == "_Deferred"
    assert lines[3] == "module 1.0 True"
    assert lines[4] == "module True"
    assert lines[5] == "False"  # already there: not deferred twice


def test_imported_or_orphan_modules_are_left_alone():
    out = _python(
        """
        import sys
        from handgrasp import _startup
        # The parent is not imported: no placeholder (numpy would recurse on it).
        print(_startup.defer(("numpy.testing",)), "numpy" in sys.modules)
        import numpy.testing
        print(_startup.defer(("numpy.testing", "no_such_module_xyz")))
        print(type(numpy.testing).__name__)
        """
    )
    assert out.splitlines() == ["[] False", "[]", "module"]


def test_a_module_that_fails_to_import_raises_and_is_not_kept(tmp_path):
    pkg = tmp_path / "deferpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "bad.py").write_text("raise ValueError('broken on import')\n")
    out = _python(
        """
        import sys
        import deferpkg
        from handgrasp import _startup
        print(_startup.defer(("deferpkg.bad",)))
        from deferpkg import bad
        try:
            bad.anything
        except ValueError as exc:
            print("raised", exc)
        print("deferpkg.bad" in sys.modules)
        """,
        cwd=tmp_path,
    )
    assert out.splitlines() == ["['deferpkg.bad']", "raised broken on import", "False"]


def test_the_program_prints_what_main_prints(capsys):
    # ``python -m handgrasp.cli`` starts as a program (placeholders installed);
    # main(argv) in this process does not install them: the same output.
    argv = ["regions", "frustum14", "--auto", "--seed", "1"]
    assert main(argv) == 0
    want = capsys.readouterr().out
    proc = subprocess.run(
        [sys.executable, "-m", "handgrasp.cli", *argv],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr

    def strip_ms(text: str) -> list[str]:  # the regions' own timing differs run to run
        return [line.split(" patches (")[0] for line in text.splitlines()]

    assert strip_ms(proc.stdout) == strip_ms(want)
