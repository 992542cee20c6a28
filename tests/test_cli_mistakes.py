"""Every mistake of issue 10's "Found" list, as a user makes it on the command line.

Each case checks the exit code, the one-line message and the files left behind
(none). The multi-body case (Found 1) is in tests/test_multibody.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from handgrasp.cli import main

GRASP = "0.04,0.005,0;-0.04,-0.005,0;0,0.03,0.01"
PLAN = ["plan", "box", "--scale", "1.5", "--auto", "--top", "2", "--workers", "1", "--quiet"]
IK = [
    "ik",
    "--contacts",
    "0.03,0,0;-0.03,0,0;0,0.03,0;0,-0.03,0",
    "--normals",
    "1,0,0;-1,0,0;0,1,0;0,-1,0",
]
#: A folder nobody can create files in, root included.
UNWRITABLE = "/proc"


def run(capsys, *argv):
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> bool:
    return err.count("\n") == 1 and err.endswith("\n") and "Traceback" not in err


def files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --------------------------------------------------------------------------- #
# Found 2 and 4: unwritable outputs, the same path twice; outputs all or nothing.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize(
    "argv",
    [
        ["closure", "box", "--contacts", GRASP],
        ["regions", "box", "--auto"],
        [*IK],
        [*PLAN],
    ],
    ids=["closure", "regions", "ik", "plan"],
)
def test_unwritable_json_is_one_line_exit_2(capsys, argv):
    target = f"{UNWRITABLE}/handgrasp-out.json"
    code, out, err = run(capsys, *argv, "--json", target)
    assert code == 2 and out == ""
    assert one_line(err)
    assert f"cannot write '{target}': the folder '{UNWRITABLE}' is not writable" in err


@pytest.mark.parametrize("command", ["regions", "plan"])
def test_unwritable_html_leaves_no_json(capsys, tmp_path, command):
    argv = ["regions", "box", "--auto"] if command == "regions" else PLAN
    ok = tmp_path / "ok.json"
    code, out, err = run(capsys, *argv, "--json", str(ok), "--html", f"{UNWRITABLE}/r.html")
    assert code == 2 and out == "" and one_line(err) and "is not writable" in err
    assert files(tmp_path) == []


def test_a_failure_while_writing_leaves_nothing(capsys, tmp_path, monkeypatch):
    # The folder is writable when checked, then the second rename fails (disk
    # full, folder removed...): the first output, already in place, goes too.
    real_replace = os.replace
    calls = []

    def failing_replace(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", failing_replace)
    js, html = tmp_path / "r.json", tmp_path / "r.html"
    code, out, err = run(capsys, "regions", "box", "--auto", "--json", str(js), "--html", str(html))
    assert len(calls) == 2
    assert code == 2 and out == "" and one_line(err)
    assert f"cannot write '{html}': No space left on device" in err
    assert files(tmp_path) == []


@pytest.mark.parametrize("command", ["regions", "plan"])
def test_same_path_twice_is_an_error(capsys, tmp_path, command):
    argv = ["regions", "box", "--auto"] if command == "regions" else PLAN
    same = tmp_path / "out"
    code, out, err = run(capsys, *argv, "--json", str(same), "--html", str(same))
    assert code == 2 and out == "" and one_line(err)
    assert "--json and --html name the same file" in err
    assert files(tmp_path) == []


def test_same_file_through_a_symlink_is_an_error(capsys, tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "sub")
    code, _, err = run(
        capsys,
        "regions",
        "box",
        "--auto",
        "--json",
        str(tmp_path / "sub" / "x"),
        "--html",
        str(tmp_path / "link" / "x"),
    )
    assert code == 2 and "name the same file" in err
    assert files(tmp_path / "sub") == []


# --------------------------------------------------------------------------- #
# Found 3: --seed must be a non-negative integer.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize(
    "argv",
    [["regions", "box", "--auto"], [*PLAN], [*IK]],
    ids=["regions", "plan", "ik"],
)
@pytest.mark.parametrize("seed", ["-1", "1.5", "x"])
def test_bad_seed(capsys, tmp_path, argv, seed):
    out_path = tmp_path / "o.json"
    code, out, err = run(capsys, *argv, f"--seed={seed}", "--json", str(out_path))
    assert code == 2 and out == "" and one_line(err)
    assert f"invalid --seed '{seed}': expected a non-negative integer" in err
    assert files(tmp_path) == []


# --------------------------------------------------------------------------- #
# Found 5: a mesh in millimetres without --scale.
# --------------------------------------------------------------------------- #


def test_millimetre_mesh_without_scale_warns_naming_scale(capsys, tmp_path):
    path = tmp_path / "box_mm.stl"
    trimesh.creation.box(extents=(80, 60, 50)).export(path)
    code, out, err = run(capsys, "regions", str(path), "--auto", "--candidates", "1")
    assert code == 0 and "regions on" in out
    assert err.count("\n") == 1 and err.startswith(f"warning: mesh '{path}' is 111.8 m across")
    assert "--scale 0.001 for millimetres" in err
    code, _, err = run(capsys, "regions", str(path), "--scale", "0.001", "--auto")
    assert code == 0 and err == ""


# --------------------------------------------------------------------------- #
# Found 6: --hand with a path that does not exist.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("argv", [[*PLAN], [*IK]], ids=["plan", "ik"])
def test_missing_hand_file_says_file_not_found(capsys, tmp_path, argv):
    missing = tmp_path / "hands" / "mine.toml"
    code, out, err = run(capsys, *argv, "--hand", str(missing), "--json", str(tmp_path / "o.json"))
    assert code == 2 and out == "" and one_line(err)
    assert f"hand file not found: '{missing}'" in err and "unknown hand" not in err
    assert files(tmp_path) == []


def test_unknown_hand_name_still_lists_the_bundled_ones(capsys):
    code, _, err = run(capsys, *IK, "--hand", "shadow_hand")
    assert code == 2 and "unknown hand 'shadow_hand'; bundled hands: allegro_left" in err


# --------------------------------------------------------------------------- #
# Found 7: make bench.
# --------------------------------------------------------------------------- #


def test_make_bench_runs_an_existing_script_with_a_quick_mode():
    root = Path(__file__).parents[1]
    makefile = (root / "Makefile").read_text()
    target = makefile.split("\nbench:", 1)[1].split("\n\n", 1)[0]
    assert "benchmarks/run.py" in target
    proc = subprocess.run(
        [sys.executable, str(root / "benchmarks" / "run.py"), "--list"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    scripts = [line.split()[0] for line in proc.stdout.splitlines() if line.strip()]
    assert "bench_startup.py" in scripts and "bench_multibody.py" in scripts
    for script in scripts:
        assert (root / "benchmarks" / script).is_file(), script


# --------------------------------------------------------------------------- #
# Found 8: argparse errors are one line.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ([], "handgrasp: error: the following arguments are required: COMMAND"),
        (["frobnicate"], "handgrasp: error: argument COMMAND: invalid choice: 'frobnicate'"),
        (["regions"], "handgrasp regions: error: the following arguments are required: MESH"),
        (["regions", "box"], "one of the arguments --contacts --auto is required"),
        (["regions", "box", "--auto", "--bogus"], "unrecognized arguments: --bogus"),
        (["plan", "box", "--auto", "--backend", "x"], "argument --backend: invalid choice"),
        (["closure", "box", "--mu", "-1", "--contacts", GRASP], "mu must be a positive"),
    ],
)
def test_argparse_errors_are_one_line(capsys, argv, message):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == "" and one_line(err), err
    assert message in err and "usage:" not in err and "--help" in err


# --------------------------------------------------------------------------- #
# Found 9: start-up does not import the heavy stack.
# --------------------------------------------------------------------------- #


def test_objects_and_help_import_no_heavy_module():
    code = (
        "import sys, contextlib, io\n"
        "from handgrasp.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['objects'])\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "heavy = ['numpy', 'trimesh', 'scipy', 'shapely', 'pinocchio', 'mujoco', 'plotly']\n"
        "print(','.join(m for m in heavy if m in sys.modules))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""


def test_objects_face_counts_match_the_built_objects():
    from handgrasp import objects

    for name in objects.names():
        assert objects.face_count(name) == objects.get(name).n_faces, name


# --------------------------------------------------------------------------- #
# Found 10: every command says what it wrote.
# --------------------------------------------------------------------------- #


def test_closure_and_regions_say_what_they_wrote(capsys, tmp_path):
    fc = tmp_path / "fc.json"
    code, out, _ = run(capsys, "closure", "box", "--contacts", GRASP, "--json", str(fc))
    assert code == 0 and out.endswith(f"wrote {fc}\n")
    js, html = tmp_path / "r.json", tmp_path / "r.html"
    code, out, _ = run(capsys, "regions", "box", "--auto", "--json", str(js), "--html", str(html))
    assert code == 0 and out.endswith(f"wrote {js}\nwrote {html}\n")
    assert json.loads(js.read_text())["schema"] == "handgrasp.regions/1"
    assert files(tmp_path) == ["fc.json", "r.html", "r.json"]


# --------------------------------------------------------------------------- #
# Found 11: open seams and holes: the error suggests --repair, which fixes them.
# --------------------------------------------------------------------------- #


def test_open_mesh_suggests_repair_and_repair_fixes_it(capsys, tmp_path):
    box = trimesh.creation.box(extents=(0.08, 0.06, 0.05)).subdivide().subdivide()
    box.update_faces(np.arange(len(box.faces)) != 5)
    path = tmp_path / "holed.stl"
    box.export(path)
    code, out, err = run(capsys, "closure", str(path), "--contacts", GRASP)
    assert code == 2 and out == "" and one_line(err)
    assert "3 edge(s) are not shared by two triangles" in err and "--repair" in err
    code, out, err = run(capsys, "closure", str(path), "--repair", "--contacts", GRASP)
    assert code == 0 and "FORCE CLOSURE" in out
    assert err == "object: repair: 1 hole(s) filled\n"


# --------------------------------------------------------------------------- #
# A new user's first hour (ninth session): a cut-short download, ik without a mesh.
# --------------------------------------------------------------------------- #


def test_a_truncated_binary_stl_is_named_as_such(tmp_path, capsys):
    whole = tmp_path / "whole.stl"
    trimesh.creation.icosphere(subdivisions=2, radius=0.05).export(whole)
    data = whole.read_bytes()
    assert len(data) == 84 + 50 * 320
    cut = tmp_path / "cut.stl"
    cut.write_bytes(data[:5000])
    code, out, err = run(capsys, "regions", str(cut), "--auto")
    assert code == 2 and one_line(err) and out == ""
    assert "a truncated binary STL: its header announces 320 triangles (16084 bytes)" in err
    assert "holds 5000 bytes (98 whole triangles)" in err
    # The whole file loads (the check does not misfire on a good binary STL).
    code, out, err = run(capsys, "regions", str(whole), "--auto")
    assert code == 0, err


def test_ik_without_a_mesh_asks_for_the_normals(capsys):
    code, _out, err = run(capsys, *IK[:3])
    assert code == 2 and one_line(err)
    assert "--normals is required when no MESH is given" in err
