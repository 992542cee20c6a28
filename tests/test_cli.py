"""The command line as a new user meets it: outputs, exit codes, error messages."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from handgrasp.cli import main, parse_vectors

GRASP = "0.04,0.005,0;-0.04,-0.005,0;0,0.03,0.01"


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def run_argparse(capsys, *argv):
    with pytest.raises(SystemExit) as exc:
        main(list(argv))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def test_objects_lists_builtins(capsys):
    code, out, _ = run(capsys, "objects")
    assert code == 0
    assert "pentakis60   60 faces" in out and "frustum14    14 faces" in out


def test_closure_verdict_and_json(capsys, tmp_path):
    out_path = tmp_path / "fc.json"
    code, out, _ = run(capsys, "closure", "box", "--contacts", GRASP, "--json", str(out_path))
    assert code == 0 and "FORCE CLOSURE" in out
    data = json.loads(out_path.read_text())
    assert data["schema"] == "handgrasp.closure/1" and data["force_closure"] is True
    assert data["margin_rad"] > 0 and len(data["contacts"]) == 3


def test_demo_writes_report(capsys, tmp_path):
    out_path = tmp_path / "demo.html"
    code, out, _ = run(capsys, "demo", "--html", str(out_path), "--quiet")
    assert code == 0 and "reachable by the hand" in out
    assert out_path.read_text().startswith("<!DOCTYPE html>")


def _bad_meshes(tmp_path):
    (tmp_path / "garbage.stl").write_bytes(b"\x00\x01 not a mesh at all")
    (tmp_path / "empty.obj").write_text("# no faces\n")
    open_box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    open_box.export(tmp_path / "open.stl")
    return tmp_path


@pytest.mark.parametrize(
    ("mesh", "message"),
    [
        ("missing.stl", "cannot load mesh '{d}/missing.stl': no such file"),
        ("garbage.stl", "cannot load mesh '{d}/garbage.stl': the file holds no triangles"),
        ("empty.obj", "the file holds no triangles"),
        ("open.stl", "is not watertight: 3 edge(s) are not shared by two triangles"),
        ("sphere", "unknown object 'sphere'; built-in objects: box, prism"),
    ],
)
def test_bad_mesh_inputs(capsys, tmp_path, mesh, message):
    d = _bad_meshes(tmp_path)
    target = mesh if mesh == "sphere" else str(d / mesh)
    code, out, err = run(capsys, "closure", target, "--contacts", GRASP)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert message.format(d=d) in err


@pytest.mark.parametrize(
    ("contacts", "message"),
    [
        (
            "0.1,0,0;-0.04,0,0;0,0.03,0",
            "contact 0 at (0.1, 0, 0) is 0.06 m from the object surface",
        ),
        ("0.04,0,0;0.04,0,0;0,0.03,0", "contacts 0 and 1 coincide"),
        ("0.04,0,0;0.04,0.01,0;0.04,0.02,0", "collinear"),
        ("0.04,0;-0.04,0,0;0,0.03,0", "invalid --contacts"),
        ("0.04,nan,0;-0.04,0,0;0,0.03,0", "coordinates must be finite"),
        ("0.04,inf,0;-0.04,0,0;0,0.03,0", "coordinates must be finite"),
        ("a,b,c", "invalid --contacts"),
    ],
)
def test_bad_contacts(capsys, contacts, message):
    code, out, err = run(capsys, "closure", "box", "--contacts", contacts)
    assert code == 2 and out == "" and message in err and "Traceback" not in err


@pytest.mark.parametrize("mu", ["0", "-0.3", "nan", "inf", "abc"])
def test_bad_mu(capsys, mu):
    code, _, err = run_argparse(capsys, "closure", "box", "--mu", mu, "--contacts", GRASP)
    assert code == 2 and "mu must be a positive finite number" in err


@pytest.mark.parametrize("scale", ["0", "-1", "nan"])
def test_bad_scale(capsys, scale):
    code, _, err = run_argparse(capsys, "closure", "box", "--scale", scale, "--contacts", GRASP)
    assert code == 2 and "invalid scale" in err


def test_does_not_overwrite_foreign_files(capsys, tmp_path):
    precious = tmp_path / "notes.json"
    precious.write_text('{"mine": true}\n')
    code, _, err = run(capsys, "closure", "box", "--contacts", GRASP, "--json", str(precious))
    assert code == 2 and "was not written by handgrasp" in err
    assert precious.read_text() == '{"mine": true}\n'
    code, _, _ = run(
        capsys, "closure", "box", "--contacts", GRASP, "--json", str(precious), "--force"
    )
    assert code == 0 and json.loads(precious.read_text())["schema"] == "handgrasp.closure/1"
    # Our own output may be replaced without --force.
    code, _, _ = run(capsys, "closure", "box", "--contacts", GRASP, "--json", str(precious))
    assert code == 0


def test_failed_run_leaves_no_output(capsys, tmp_path):
    out_path = tmp_path / "out.json"
    code, _, _ = run(
        capsys, "closure", "box", "--contacts", "1,1,1;0,0,0;2,2,2", "--json", str(out_path)
    )
    assert code == 2 and list(tmp_path.iterdir()) == []


def test_console_script_bad_input_has_no_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "handgrasp.cli",
            "closure",
            str(tmp_path / "nope.stl"),
            "--contacts",
            GRASP,
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().startswith("handgrasp closure: error: cannot load mesh")
    assert "Traceback" not in proc.stderr


# --------------------------------------------------------------------------- #
# handgrasp regions
# --------------------------------------------------------------------------- #

BOX_GRASP = "0.04,0.005,0;-0.04,-0.005,0;0,0.03,0.01"


def test_regions_on_builtin_with_auto(capsys, tmp_path):
    out = tmp_path / "r.json"
    code, stdout, _ = run(
        capsys, "regions", "pentakis60", "--auto", "--seed", "3", "--json", str(out)
    )
    assert code == 0
    assert "regions on" in stdout and "best fourth contacts" in stdout
    doc = json.loads(out.read_text())
    assert doc["schema"] == "handgrasp.regions/1" and doc["object"]["n_faces"] == 60
    assert doc["regions"] and doc["candidates"]
    assert {r["source"] for r in doc["regions"]} <= {"paper", "completion"}


def test_regions_summary_lists_patches_and_per_face_lists_regions(capsys, tmp_path):
    sphere = tmp_path / "sphere.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=0.06).export(sphere)
    out = tmp_path / "s.json"
    code, stdout, _ = run(capsys, "regions", str(sphere), "--auto", "--json", str(out))
    assert code == 0
    doc = json.loads(out.read_text())
    n_regions = len(doc["regions"])
    n_patches = len({r["patch"] for r in doc["regions"]})
    assert n_patches < n_regions
    lines = stdout.splitlines()
    head = next(i for i, line in enumerate(lines) if "patches (" in line)
    assert f"{n_regions} regions" in lines[head] and f"{n_patches} patches" in lines[head]
    assert lines[head + 1].split()[:2] == ["patch", "lift"]
    table = lines[head + 2 : lines.index("", head)]
    assert len(table) == min(n_patches, 20)
    assert all(line.split()[0].isdigit() for line in table)
    code, stdout, _ = run(capsys, "regions", str(sphere), "--auto", "--per-face")
    assert code == 0
    lines = stdout.splitlines()
    head = next(i for i, line in enumerate(lines) if "patches (" in line)
    assert lines[head + 1].split()[:2] == ["face", "lift"]
    table = lines[head + 2 : lines.index("", head)]
    assert len(table) == n_regions


def test_regions_on_mesh_file_with_scale(capsys, tmp_path):
    mesh = trimesh.creation.box(extents=(80, 60, 50))  # millimetres
    path = tmp_path / "box_mm.stl"
    mesh.export(path)
    # Without --scale the file's millimetres are read as metres: the contacts
    # (in metres) are then deep inside the object.
    code, _, err = run(capsys, "regions", str(path), "--contacts", BOX_GRASP)
    assert code == 2 and "from the object surface" in err
    out = tmp_path / "r.json"
    code, _, _ = run(
        capsys,
        "regions",
        str(path),
        "--scale",
        "0.001",
        "--contacts",
        BOX_GRASP,
        "--json",
        str(out),
    )
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["object"]["scale"] == 0.001 and doc["object"]["source"] == str(path)
    assert doc["regions"]


def test_regions_for_a_grasp_without_regions_is_a_normal_result(capsys):
    # One contact in the middle of each side of the prism, little friction:
    # force closure (the normals meet at the axis), but a fourth finger can
    # stand in for at most one of them, never two.
    from helpers import exact_lifts, sample_on_faces

    from handgrasp import objects

    grasp = "-0.0175,0.0101036,0;0,-0.0202073,0;0.0175,0.0101036,0"
    code, stdout, _ = run(capsys, "regions", "prism", "--mu", "0.05", "--contacts", grasp)
    assert code == 0 and "FORCE CLOSURE" in stdout and "no region" in stdout
    prism = objects.get("prism")
    c = prism.snap(parse_vectors(grasp, 3, "--contacts"))
    pts, _, nrm = sample_on_faces(prism, np.random.default_rng(0), 5000)
    assert exact_lifts(c.points, c.normals, pts, nrm, 0.05).sum(axis=1).max() <= 1


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["regions", "{d}/missing.stl", "--auto"], "no such file"),
        (["regions", "{d}/garbage.stl", "--auto"], "the file holds no triangles"),
        (["regions", "box", "--contacts", "0.1,0,0;-0.04,0,0;0,0.03,0"], "from the object surface"),
        (
            ["regions", "box", "--contacts", "0,0,0.025;0.01,0,0.025;0,0.01,0.025"],
            "is not force closure",
        ),
        (["regions", "box", "--contacts", "0.04,0,0;-0.04,0,0"], "expected 3 points"),
    ],
)
def test_regions_bad_input(capsys, tmp_path, argv, message):
    d = _bad_meshes(tmp_path)
    code, out, err = run(capsys, *[a.format(d=d) for a in argv])
    assert code == 2 and out == "" and message in err and "Traceback" not in err


@pytest.mark.parametrize("mu", ["0", "-1"])
def test_regions_bad_mu(capsys, mu):
    code, _, err = run_argparse(capsys, "regions", "box", "--mu", mu, "--auto")
    assert code == 2 and "mu must be a positive finite number" in err


def test_regions_needs_contacts_or_auto(capsys):
    code, _, err = run_argparse(capsys, "regions", "box")
    assert code == 2 and "one of the arguments --contacts --auto is required" in err


def test_zero_area_triangles_are_dropped_with_a_note(capsys, tmp_path):
    from helpers import sliver_cube

    v, f = sliver_cube()
    path = tmp_path / "sliver.obj"
    path.write_text(
        "".join(f"v {x} {y} {z}\n" for x, y, z in v)
        + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)
    )
    code, out, err = run(
        capsys, "closure", str(path), "--contacts", "1,0.5,0.5;0,0.5,0.5;0.5,1,0.5"
    )
    assert code == 0 and "FORCE CLOSURE" in out
    assert err == "object: 1 triangle(s) of zero area dropped (they add no surface)\n"


IK_ARGS = [
    "ik",
    "--contacts",
    "0.03,0,0;-0.03,0,0;0,0.03,0;0,-0.03,0",
    "--normals",
    "1,0,0;-1,0,0;0,1,0;0,-1,0",
]


def test_ik_does_not_overwrite_foreign_files(capsys, tmp_path):
    precious = tmp_path / "mine.json"
    precious.write_text('{"mine": true}\n')
    code, _, err = run(capsys, *IK_ARGS, "--json", str(precious))
    assert code == 2 and "was not written by handgrasp" in err
    assert precious.read_text() == '{"mine": true}\n'


def test_ik_bad_mu(capsys):
    code, _, err = run(capsys, *IK_ARGS, "--mu", "-1")
    assert code == 2 and "mu must be a positive finite number" in err


def test_cli_names_the_compiled_kernels_switch_of_the_library():
    from handgrasp import _fc3, cli

    assert cli.JIT_ENV == _fc3.JIT_ENV


def test_cli_switches_the_compiled_kernels_off_for_its_command_only(monkeypatch):
    import os

    from handgrasp import cli

    seen: list[str | None] = []
    monkeypatch.setattr(
        cli, "cmd_objects", lambda args: seen.append(os.environ.get(cli.JIT_ENV)) or 0
    )
    monkeypatch.delenv(cli.JIT_ENV, raising=False)
    assert cli.main(["objects"]) == 0
    assert seen == ["0"] and cli.JIT_ENV not in os.environ  # not left behind for the caller
    monkeypatch.setenv(cli.JIT_ENV, "1")  # the user's own choice wins, and stays
    assert cli.main(["objects"]) == 0
    assert seen == ["0", "1"] and os.environ[cli.JIT_ENV] == "1"


def test_cli_freezes_the_loaded_heap_for_its_command_only(monkeypatch, capsys):
    import gc

    from handgrasp import cli

    seen: list[int] = []
    real = cli.initial_contacts

    def spy(args, poly):  # runs after the object is loaded
        seen.append(gc.get_freeze_count())
        return real(args, poly)

    monkeypatch.setattr(cli, "initial_contacts", spy)
    assert gc.get_freeze_count() == 0
    assert cli.main(["regions", "box", "--contacts", BOX_GRASP]) == 0
    assert seen and seen[0] > 0  # the imports and the object were frozen
    assert gc.get_freeze_count() == 0  # and given back to the collector afterwards
    assert not cli._FREEZE_HEAP
    assert cli.main(["regions", "nonesuch", "--contacts", BOX_GRASP]) == 2  # also on errors
    assert gc.get_freeze_count() == 0 and not cli._FREEZE_HEAP


def test_cli_leaves_a_callers_frozen_heap_alone(monkeypatch, capsys):
    import gc

    from handgrasp import cli

    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        assert frozen > 0
        assert cli.main(["regions", "box", "--contacts", BOX_GRASP]) == 0
        # Neither unfrozen nor grown (objects freed since may leave it a little smaller).
        assert 0 < gc.get_freeze_count() <= frozen
    finally:
        gc.unfreeze()
