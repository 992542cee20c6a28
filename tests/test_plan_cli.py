"""``handgrasp plan``: outputs, exit codes, no partial files on failure."""

from __future__ import annotations

import json

import pytest

from handgrasp.cli import main

BASE = ["plan", "box", "--scale", "1.5", "--auto", "--top", "3", "--workers", "1", "--quiet"]


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_plan_writes_json_and_html(capsys, tmp_path):
    js, html = tmp_path / "p.json", tmp_path / "p.html"
    code, out, err = run(capsys, *BASE, "--json", str(js), "--html", str(html))
    assert code == 0, err
    assert "reachable by the hand" in out and "rank" in out
    doc = json.loads(js.read_text())
    assert doc["schema"] == "handgrasp.plan/1" and len(doc["ranking"]) == 3
    assert html.read_text().startswith("<!DOCTYPE html>")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.html", "p.json"]


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--hand", "no_such_hand"], "unknown hand"),
        (["--hand", "BADTOML"], "bad hand model"),
        (["--contacts", "0.06,0,0;0,0.045,0;0,0,0.0375"], "force closure"),
    ],
)
def test_bad_input_exit_2_and_no_output(capsys, tmp_path, extra, needle):
    bad = tmp_path / "hand.toml"
    bad.write_text("this is [not toml")
    extra = [str(bad) if e == "BADTOML" else e for e in extra]
    argv = [a for a in BASE if a != "--auto"] if "--contacts" in extra else list(BASE)
    js, html = tmp_path / "o.json", tmp_path / "o.html"
    code, _out, err = run(capsys, *argv, *extra, "--json", str(js), "--html", str(html))
    assert code == 2
    assert needle in err.lower() and len(err.strip().splitlines()) == 1, err
    assert not js.exists() and not html.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hand.toml"]


def test_unreadable_mesh(capsys, tmp_path):
    mesh = tmp_path / "garbage.stl"
    mesh.write_bytes(b"\x00\x01 not a mesh")
    js = tmp_path / "o.json"
    code, _, err = run(capsys, "plan", str(mesh), "--auto", "--json", str(js))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert not js.exists()


def test_foreign_output_file_kept(capsys, tmp_path):
    foreign = tmp_path / "notes.json"
    foreign.write_text("mine")
    code, _, err = run(capsys, *BASE, "--json", str(foreign))
    assert code == 2 and "--force" in err
    assert foreign.read_text() == "mine"


def test_unreachable_is_exit_0_with_reason(capsys):
    code, out, _ = run(
        capsys, "plan", "box", "--scale", "0.3", "--auto", "--top", "2", "--workers", "1", "--quiet"
    )
    assert code == 0 and "note:" in out


def test_initial_source_reported(capsys, tmp_path):
    js = tmp_path / "p.json"
    code, out, err = run(capsys, *BASE, "--json", str(js))
    assert code == 0, err
    doc = json.loads(js.read_text())
    assert doc["initial_source"] in {"held", "geometric", "given", "hand-first"}
    if doc["initial_source"] == "held":
        assert "initial grasp held by the hand" in out


def test_closed_stdout_keeps_outputs_and_exits_0(tmp_path):
    # `handgrasp plan ... | head -0`: the reader goes away before any line; the
    # JSON is still written and the command ends quietly with exit code 0.
    import subprocess
    import sys

    js = tmp_path / "p.json"
    cmd = [sys.executable, "-m", "handgrasp.cli", *BASE, "--json", str(js)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    proc.stdout.close()  # the reader is gone before the first line is written
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()
    assert b"Traceback" not in err and b"internal error" not in err, err.decode()
    assert json.loads(js.read_text())["schema"] == "handgrasp.plan/1"


@pytest.mark.parametrize("value", ["0", "-1", "soon"])
def test_bad_time_budget_exits_2_on_one_line(capsys, value):
    with pytest.raises(SystemExit) as exc:
        main([*BASE, "--time-budget", value])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--time-budget" in err[-1] and "seconds" in err[-1]


def test_table_shows_epsilon(capsys):
    code, out, _err = run(capsys, *BASE, "--time-budget", "60")
    assert code == 0
    assert "epsilon" in out and "eps lift" in out
    row = next(line for line in out.splitlines() if line.strip().startswith("1 "))
    cells = row.split()  # rank, face, 4 assignment digits, lift, reach, quality, epsilon
    assert cells[7] == "yes" and float(cells[9]) > 0.0


def test_progress_bar_names_the_stage():
    import io

    from handgrasp.plan_command import ProgressBar

    stream = io.StringIO()
    bar = ProgressBar(stream, "IK", delay=0.0)
    bar.stage("holds", 2, 16)
    bar.stage("regions", 1, 0)
    bar(3, 4)
    bar.close()
    text = stream.getvalue()
    assert "holds [" in text and "2/16" in text and "regions 1" in text and "IK [" in text
