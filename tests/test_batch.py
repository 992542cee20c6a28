"""handgrasp.batch: inputs, seeds, fingerprints, the time limit, and real Dask clusters.

The plans a batch writes on a ``LocalCluster`` are compared with
``handgrasp.plan`` called directly in this process with the object's seed (the
reference), and those written on a cluster of ``dask scheduler`` and ``dask
worker`` processes with the LocalCluster's. A command killed halfway is resumed
and checked object by object; workers are killed mid-task.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh
from batch_fixtures import (
    SEED,
    TOP,
    comparable,
    object_names,
    read_plan,
    write_boxes,
    write_broken_folder,
)

import handgrasp
from handgrasp import batch
from handgrasp.batch import BatchInput, BatchOptions, ObjectTask
from handgrasp.cli import main
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.polyhedron import Polyhedron

# --------------------------------------------------------------------------- #
# Inputs.
# --------------------------------------------------------------------------- #


def test_folder_is_searched_recursively_for_mesh_files(tmp_path):
    write_broken_folder(tmp_path)
    items = batch.collect_inputs(tmp_path, scale=2.0)
    names = [i.name for i in items]
    # Sorted by path; the hidden folder and the non-mesh file are skipped.
    assert names == ["box_a", "box_b", "broken", "nested__box_c", "nested__deeper__box_d"]
    assert all(Path(i.path).is_absolute() and Path(i.path).is_file() for i in items)
    assert {i.scale for i in items} == {2.0}


def test_list_file_gives_paths_scales_names_and_builtins(tmp_path):
    write_boxes(tmp_path / "meshes")
    listing = tmp_path / "objects.txt"
    listing.write_text(
        "# objects of the test\n"
        "meshes/box_a.stl            # the default scale\n"
        "meshes/box_b.stl 1.1\n"
        "meshes/box_b.stl 0.9 box_b_small\n"
        "box 1.5\n"
        "'meshes/missing file.stl'\n"
        "\n"
        "meshes/nested 1.2\n"
    )
    items = batch.collect_inputs([listing], scale=1.0)
    got = [(i.name, i.scale) for i in items]
    assert got == [
        ("box_a", 1.0),
        ("box_b", 1.1),
        ("box_b_small", 0.9),
        ("box", 1.5),
        ("missing file", 1.0),
        ("box_c", 1.2),
        ("deeper__box_d", 1.2),
    ]
    assert items[3].path == "box"
    # A listed file that is missing is that object's failure, not a bad argument.
    assert items[4].path == str((tmp_path / "meshes" / "missing file.stl").resolve())


@pytest.mark.parametrize(
    ("setup", "spec", "message"),
    [
        (None, "no/such/place", "no such file or folder"),
        ("empty", "empty", "holds no mesh file"),
        ("notes.md", "notes.md", "not a mesh file"),
        ("bad.txt", "bad.txt", "expected 'PATH [SCALE [NAME]]'"),
        ("badscale.txt", "badscale.txt", "positive finite number"),
        ("dup.txt", "dup.txt", "two inputs give the object name 'box_a'"),
        ("slash.txt", "slash.txt", "must not be empty"),
    ],
)
def test_bad_inputs_are_clear_errors(tmp_path, setup, spec, message):
    write_boxes(tmp_path, {"box_a.stl": (0.1, 0.1, 0.1), "other/box_a.stl": (0.1, 0.1, 0.1)})
    files = {
        "notes.md": "hello\n",
        "bad.txt": "box_a.stl 1.0 name extra\n",
        "badscale.txt": "box_a.stl -2\n",
        "dup.txt": "box_a.stl\nother/box_a.stl\n",
        "slash.txt": "box_a.stl 1 a/b\n",
    }
    if setup == "empty":
        (tmp_path / "empty").mkdir()
    elif setup is not None:
        (tmp_path / setup).write_text(files[setup])
    with pytest.raises(InvalidArgumentError, match=re.escape(message)):
        batch.collect_inputs(tmp_path / spec if setup else spec)


def test_object_seed_is_stable_across_processes_and_differs_per_object():
    here = batch.object_seed(7, "mug_12")
    script = "from handgrasp.batch import object_seed; print(object_seed(7, 'mug_12'))"
    for hash_seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        out = subprocess.run(
            [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
        )
        assert int(out.stdout) == here
    assert 0 <= here < 2**64
    seeds = {batch.object_seed(s, n) for s in (0, 1) for n in ("a", "b", "mug_12")}
    assert len(seeds) == 6


def test_fingerprint_follows_options_scale_and_content_not_the_time_limit(tmp_path):
    write_boxes(tmp_path, {"a.stl": (0.1, 0.1, 0.1)})
    item = batch.collect_inputs(tmp_path / "a.stl")[0]
    opts = BatchOptions()
    base = batch.fingerprint(item, opts, batch.input_digest(item))
    changed = [
        batch.fingerprint(item, BatchOptions(mu=0.5), batch.input_digest(item)),
        batch.fingerprint(item, BatchOptions(top=5), batch.input_digest(item)),
        batch.fingerprint(item, BatchOptions(seed=1), batch.input_digest(item)),
        batch.fingerprint(item, BatchOptions(backend="mink"), batch.input_digest(item)),
        batch.fingerprint(item, BatchOptions(hand="other"), batch.input_digest(item)),
        batch.fingerprint(item._replace(scale=2.0), opts, batch.input_digest(item)),
        batch.fingerprint(item._replace(name="b"), opts, batch.input_digest(item)),
    ]
    assert base not in changed and len(set(changed)) == len(changed)
    assert batch.fingerprint(item, BatchOptions(time_limit=5.0), batch.input_digest(item)) == base
    write_boxes(tmp_path, {"a.stl": (0.1, 0.1, 0.12)})  # same path, new content
    assert batch.fingerprint(item, opts, batch.input_digest(item)) != base


# --------------------------------------------------------------------------- #
# The per-object task, without Dask.
# --------------------------------------------------------------------------- #


def _task(item: BatchInput, **options) -> ObjectTask:
    opts = BatchOptions(top=TOP, seed=SEED, **options)
    digest = batch.input_digest(item)
    return ObjectTask(
        item,
        opts,
        batch.object_seed(SEED, item.name),
        batch.fingerprint(item, opts, digest),
        digest,
    )


def test_time_limit_stops_an_object_in_a_worker_thread_and_only_that_object(monkeypatch):
    # The slow object's plan never ends until the limit stops it (patched: a real plan of
    # pentakis60 x1.5, which reaches nothing, ends in about 0.1 s on a quiet machine; how
    # long it takes depends on the machine). After a minute it is planned for real, so
    # that a limit that never fires fails the test instead of hanging it.
    import handgrasp.ranking as ranking

    real = ranking.plan

    def plan(poly, *args, **kwargs):
        give_up = time.monotonic() + 60.0
        while "pentakis60" in poly.source and time.monotonic() < give_up:
            time.sleep(0.01)
        return real(poly, *args, **kwargs)

    monkeypatch.setattr(ranking, "plan", plan)
    slow = _task(BatchInput("small_ovoid", "pentakis60", 1.5), time_limit=0.1)
    fast = _task(BatchInput("box", "box", 1.5), time_limit=60.0)
    results = {}

    def work() -> None:  # Dask runs tasks in worker threads, not the main thread
        results["fast"] = batch.plan_object(fast)  # also imports the planning stack
        results["slow"] = batch.plan_object(slow)
        time.sleep(0.3)  # a late timer of either task would fire in here
        results["after"] = "clean"

    thread = threading.Thread(target=work)
    thread.start()
    thread.join(timeout=120)
    assert results["slow"]["status"] == "error"
    assert results["slow"]["error"] == "stopped at the time limit of 0.1 s"
    assert results["slow"]["text"] is None
    assert results["fast"]["status"] == "ok", results["fast"]["error"]
    assert results["after"] == "clean"


def test_a_time_limit_that_lands_inside_c_code_is_reported_as_the_limit(monkeypatch):
    # Under load the limit can land while a compiled kernel's dispatcher calls back into
    # Python; CPython then raises SystemError with the TimeLimitExceeded as its cause.
    def landed_in_c(task, info):
        try:
            raise batch.TimeLimitExceeded
        except batch.TimeLimitExceeded as exc:
            raise SystemError(
                "CPUDispatcher(triples) returned a result with an exception set"
            ) from exc

    monkeypatch.setattr(batch, "_warm_up", lambda task: None)
    monkeypatch.setattr(batch, "_plan_doc", landed_in_c)
    out = batch.plan_object(_task(BatchInput("box", "box", 1.5), time_limit=3.0))
    assert out["status"] == "error"
    assert out["error"] == "stopped at the time limit of 3 s"

    def plain_bug(task, info):
        raise SystemError("something else")

    monkeypatch.setattr(batch, "_plan_doc", plain_bug)
    out = batch.plan_object(_task(BatchInput("box", "box", 1.5), time_limit=3.0))
    assert out["error"] == "internal error: SystemError: something else"


def test_time_limit_is_not_lost_to_code_that_catches_base_exception():
    # trimesh's mesh loaders try one parser after another under `except BaseException`;
    # a limit that passes inside one of them must still stop the block.
    outcome = {"swallowed": 0}

    def work() -> None:
        t0 = time.monotonic()
        try:
            with batch._time_limit(0.05):
                while time.monotonic() < t0 + 0.3:
                    try:
                        time.sleep(0.001)
                    except BaseException:  # the library behaviour under test
                        outcome["swallowed"] += 1
                while time.monotonic() < t0 + 30:  # plain Python: the limit lands again
                    pass
        except batch.TimeLimitExceeded:
            outcome["stopped"] = time.monotonic() - t0
        time.sleep(0.2)  # no late exception after the block
        outcome["after"] = "clean"

    thread = threading.Thread(target=work)
    thread.start()
    thread.join(timeout=60)
    assert outcome["swallowed"] >= 1
    assert 0.3 <= outcome["stopped"] < 20
    assert outcome["after"] == "clean"


def test_time_limit_waits_for_an_import_to_finish(tmp_path, monkeypatch):
    # A module whose import outlasts the limit: cut in the middle, it would stay
    # half-initialised for the rest of the worker process.
    (tmp_path / "slow_import_module.py").write_text(
        "import time\nfor _ in range(40):\n    time.sleep(0.01)\nCOMPLETE = True\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    outcome = {}

    def work() -> None:
        try:
            with batch._time_limit(0.05):
                import slow_import_module  # noqa: F401

                outcome["imported"] = True
                deadline = time.monotonic() + 30
                while time.monotonic() < deadline:  # Python bytecode: the limit lands here
                    pass
        except batch.TimeLimitExceeded:
            outcome["stopped"] = True

    thread = threading.Thread(target=work)
    thread.start()
    thread.join(timeout=60)
    assert outcome == {"imported": True, "stopped": True}
    assert sys.modules["slow_import_module"].COMPLETE is True
    del sys.modules["slow_import_module"]


def test_broken_mesh_is_an_error_result_not_an_exception(tmp_path):
    bad = tmp_path / "bad.stl"
    bad.write_text("solid nothing\nendsolid\n")
    result = batch.plan_object(_task(BatchInput("bad", str(bad), 1.0)))
    assert result["status"] == "error" and "cannot load mesh" in result["error"]
    assert result["n_faces"] is None and result["text"] is None


# --------------------------------------------------------------------------- #
# A real LocalCluster.
# --------------------------------------------------------------------------- #


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The broken folder planned on a LocalCluster of 2 worker processes."""
    root = tmp_path_factory.mktemp("batch_local")
    write_broken_folder(root / "in")
    seen = []
    table = batch.run(
        root / "in",
        root / "out",
        workers=2,
        top=TOP,
        seed=SEED,
        progress=lambda row, done, total: seen.append((row["object"], done, total)),
    )
    return root, table, seen


def test_local_cluster_plans_every_object_and_marks_the_broken_one(local_run):
    root, table, seen = local_run
    rows = table.to_pylist()
    names = [r["object"] for r in rows]
    assert names == ["box_a", "box_b", "broken", "nested__box_c", "nested__deeper__box_d"]
    by_name = {r["object"]: r for r in rows}
    broken = by_name.pop("broken")
    assert broken["status"] == "error" and "cannot load mesh" in broken["error"]
    assert broken["n_faces"] is None and broken["n_feasible"] is None
    assert {(r["gait_reached"], r["gait_moves"]) for r in rows} == {(None, None)}  # not asked
    assert not list((root / "out").glob("*.gait.json"))
    assert not (root / "out" / "broken.plan.json").exists()
    assert {r["status"] for r in by_name.values()} == {"ok"}
    assert sorted(n for n, _, _ in seen) == sorted(names)
    assert [d for _, d, _ in seen] == [1, 2, 3, 4, 5] and {t for _, _, t in seen} == {5}
    workers = {r["worker"] for r in by_name.values()}
    assert all(w.startswith("tcp://127.0.0.1:") for w in workers)


def test_local_cluster_outputs_equal_plan_called_directly(local_run):
    root, table, _ = local_run
    hand = handgrasp.load_hand("allegro_right")
    for row in table.to_pylist():
        if row["status"] != "ok":
            continue
        doc = read_plan(root / "out", row["object"])
        assert doc["schema"] == "handgrasp.plan/1"
        seed = batch.object_seed(SEED, row["object"])
        assert doc["batch"]["seed"] == str(seed) and row["seed"] == seed
        poly = Polyhedron.from_file(row["path"])
        ref = handgrasp.plan(poly, hand, 0.36, top=TOP, rng=np.random.default_rng(seed), workers=1)
        ref_doc = comparable(ref.to_json())
        got = comparable(doc)
        got.pop("batch")
        assert got == ref_doc, row["object"]
        # The summary row is the document's figures.
        ranking = doc["ranking"]
        feasible = [g for g in ranking if g["feasible"]]
        assert row["n_faces"] == doc["object"]["n_faces"] == 6
        assert row["n_regions"] == len(doc["regions"])
        assert (row["n_feasible"], row["n_ranked"]) == (len(feasible), len(ranking))
        assert row["best_quality"] == feasible[0]["quality"]["quality"]
        assert row["time_s"] > 0


def test_summary_parquet_and_overview_page(local_run):
    root, table, _ = local_run
    stored = pq.read_table(root / "out" / "summary.parquet")
    assert stored.equals(table)
    assert batch.read_summary(root / "out" / "summary.parquet").equals(table)
    assert stored.schema.metadata[b"schema"] == b"handgrasp.batch-summary/1"
    assert stored.column_names[:5] == ["object", "path", "scale", "n_faces", "status"]
    page = (root / "out" / "summary.html").read_text()
    assert "<!-- handgrasp.report -->" in page.splitlines()[1]
    assert 'href="box_a.plan.json"' in page and "cannot load mesh" in page
    # Nothing is loaded from the network, anywhere in the page (plotly.js included).
    for pattern in ('src="http', "src='http", "<link", "@import", "url(http", "<img"):
        assert pattern not in page, pattern
    assert "Plotly.newPlot" in page
    # The plot's data: reached grasps per object, 0 for the broken one.
    start = page.index('data-target="reached">') + len('data-target="reached">')
    fig = json.loads(page[start : page.index("</script>", start)])
    reached = dict(zip(fig["data"][1]["x"], fig["data"][1]["y"], strict=True))
    assert reached == {r["object"]: r["n_feasible"] or 0 for r in table.to_pylist()}


def test_second_run_keeps_every_matching_output_and_only_those(local_run, tmp_path):
    root, table, _ = local_run
    out = tmp_path / "out"
    shutil.copytree(root / "out", out)
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("*.plan.json")}
    again = batch.run(root / "in", out, workers=1, top=TOP, seed=SEED)
    rows = {r["object"]: r for r in again.to_pylist()}
    assert {n for n, r in rows.items() if r["resumed"]} == {n.split(".")[0] for n in before}
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.plan.json")} == before
    # The broken object has no output: it is tried again, and fails again.
    assert rows["broken"]["status"] == "error" and not rows["broken"]["resumed"]
    for name, row in rows.items():  # kept rows are read back from the documents
        if row["resumed"]:
            old = next(r for r in table.to_pylist() if r["object"] == name)
            assert {k: row[k] for k in ("n_feasible", "best_quality", "worker")} == {
                k: old[k] for k in ("n_feasible", "best_quality", "worker")
            }
    # An output planned with other options, or from another mesh, is not kept.
    item = batch.collect_inputs(root / "in" / "box_a.stl")[0]
    path = out / "box_a.plan.json"
    assert batch._kept_result(path, _task(item)) is not None
    assert batch._kept_result(path, _task(item, mu=0.5)) is None
    assert batch._kept_result(path, _task(item._replace(scale=1.01))) is None
    assert (
        batch._kept_result(path, _task(item._replace(path=str(root / "in" / "box_b.stl")))) is None
    )


def _kill_worker_running(client, key_prefix: str, timeout: float = 60) -> str:
    """SIGKILL the worker process that runs the task whose key starts with ``key_prefix``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for worker, keys in client.processing().items():
            if any(str(k).startswith(key_prefix) for k in keys):
                pid = client.run(os.getpid, workers=[worker])[worker]
                assert any(str(k).startswith(key_prefix) for k in client.processing()[worker])
                os.kill(pid, signal.SIGKILL)
                return worker
        time.sleep(0.02)
    raise AssertionError(f"no task {key_prefix}* started within {timeout} s")


def test_a_killed_local_worker_s_object_is_planned_again_elsewhere(local_run, tmp_path):
    root, _, _ = local_run
    listing = tmp_path / "objects.txt"
    listing.write_text(f"{root / 'in' / 'box_a.stl'} 1 first\n{root / 'in' / 'box_b.stl'}\n")
    found: dict[str, object] = {}
    result = {}

    def batch_run() -> None:
        result["table"] = batch.run(
            listing,
            tmp_path / "out",
            workers=2,
            allowed_failures=1,  # one worker death per object is retried
            top=32,  # about a second per object: long enough to be killed mid-task
            seed=SEED,
            on_client=lambda client: found.update(client=client),
        )

    thread = threading.Thread(target=batch_run)
    thread.start()
    try:
        deadline = time.monotonic() + 60
        while "client" not in found and time.monotonic() < deadline:
            time.sleep(0.02)
        victim = _kill_worker_running(found["client"], "handgrasp-plan-first-")
    finally:
        thread.join(timeout=180)
    rows = {r["object"]: r for r in result["table"].to_pylist()}
    assert rows["first"]["status"] == "ok", rows["first"]["error"]
    assert rows["first"]["worker"] != victim  # planned again, by another worker process
    assert rows["box_b"]["status"] == "ok"
    assert read_plan(tmp_path / "out", "first")["batch"]["worker"] == rows["first"]["worker"]


def test_outputs_not_written_by_handgrasp_are_left_alone(tmp_path):
    write_boxes(tmp_path / "in", {"a.stl": (0.12, 0.09, 0.075)})
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "a.plan.json").write_text("my own notes\n")
    with pytest.raises(handgrasp.HandGraspError, match="not written by handgrasp"):
        batch.run(tmp_path / "in", tmp_path / "out", workers=1)
    assert (tmp_path / "out" / "a.plan.json").read_text() == "my own notes\n"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.plan.json"]


# --------------------------------------------------------------------------- #
# The command: bad arguments, and resume after a run killed halfway.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["batch", "no/such/mesh.stl", "--out", "o"], "no such file or folder"),
        (["batch", "box", "--out", "o", "--scheduler", "tcp://h:1", "--workers", "2"], "--workers"),
        (["batch", "box", "--out", "o", "--hand", "no_such_hand"], "no_such_hand"),
        (["batch", "box", "--out", "file.txt"], "exists and is not a folder"),
        (["batch", "box", "--out", "o", "--gait", "free-face:2"], "different face on every"),
        (["batch", "box", "--out", "o", "--gait", "cycle:0"], "invalid gait"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_and_no_output(
    tmp_path, monkeypatch, capsys, argv, message
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file.txt").write_text("x\n")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


def _cli(*args: str) -> list[str]:
    return [
        sys.executable,
        "-c",
        "import sys; from handgrasp.cli import main; sys.exit(main())",
        *args,
    ]


def test_resume_after_killing_a_run_halfway(tmp_path):
    boxes = {f"box_{k}.stl": (0.12 + 0.005 * k, 0.09, 0.075 + 0.002 * k) for k in range(6)}
    write_boxes(tmp_path / "in", boxes)
    out = tmp_path / "out"
    argv = _cli("batch", str(tmp_path / "in"), "--out", str(out), "--workers", "1")
    argv += ["--top", str(TOP), "--seed", str(SEED)]
    first = subprocess.Popen(argv, start_new_session=True, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("*.plan.json")) and time.monotonic() < deadline:
            time.sleep(0.02)
        # Kill the command and its cluster (the worker processes are in its session).
        os.killpg(first.pid, signal.SIGKILL)
    finally:
        first.wait(timeout=30)
    kept = {p.name: p.read_bytes() for p in out.glob("*.plan.json")}
    assert 1 <= len(kept) < len(boxes), "the run was not killed halfway"
    assert not (out / "summary.parquet").exists()

    second = subprocess.run(argv, capture_output=True, text=True, timeout=180)
    assert second.returncode == 0, second.stderr
    rows = pq.read_table(out / "summary.parquet").to_pylist()
    names = object_names(boxes)
    assert [r["object"] for r in rows] == names  # no object lost
    assert {r["status"] for r in rows} == {"ok"}
    resumed = {r["object"] for r in rows if r["resumed"]}
    assert resumed == {n.removesuffix(".plan.json") for n in kept}
    # No object done twice: the kept files are untouched, the second run planned
    # exactly the others (one progress line each) and kept the rest.
    for name, data in kept.items():
        assert (out / name).read_bytes() == data
    lines = [line for line in second.stderr.splitlines() if line.startswith("[")]
    assert len(lines) == len(boxes)
    assert sum("kept from an earlier run" in line for line in lines) == len(kept)
    assert sum(": ok, " in line for line in lines) == len(boxes) - len(kept)
    assert not list(out.glob(".*.tmp"))
    # Kept or planned after the kill, every output is the object's plan.
    hand = handgrasp.load_hand("allegro_right")
    for row in rows:
        rng = np.random.default_rng(batch.object_seed(SEED, row["object"]))
        ref = handgrasp.plan(Polyhedron.from_file(row["path"]), hand, 0.36, top=TOP, rng=rng)
        got = comparable(read_plan(out, row["object"]))
        got.pop("batch")
        assert got == comparable(ref.to_json()), row["object"]


# --------------------------------------------------------------------------- #
# A real cluster: `dask scheduler` and `dask worker` processes on 127.0.0.1.
# --------------------------------------------------------------------------- #


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """A scheduler and two single-threaded workers, each its own process group.

    The scheduler gives up on an object at its first worker death
    (allowed-failures 0); as ``batch.run`` submits one object per worker
    thread, killing a worker fails exactly the object it plans.
    """
    from distributed import Client

    logs = tmp_path_factory.mktemp("dask_processes")
    address = f"tcp://127.0.0.1:{_free_port()}"
    env = {
        **os.environ,
        "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
    }
    port = address.rsplit(":", 1)[1]
    scheduler = ["scheduler", "--host", "127.0.0.1", "--port", port]
    scheduler += ["--dashboard-address", f"127.0.0.1:{_free_port()}"]
    worker = ["worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-dashboard"]
    commands = [scheduler, *([*worker, "--name", f"w{k}"] for k in range(2))]
    procs = []
    try:
        for k, args in enumerate(commands):
            log = (logs / f"{args[0]}{k}.log").open("w")
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "dask", *args],
                    env=env,
                    cwd=logs,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
            )
        client = Client(address, timeout="60s")
        client.wait_for_workers(2, timeout=120)
        try:
            yield address, client
        finally:
            client.close()
    finally:
        for proc in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=20)


def test_external_cluster_gives_the_same_outputs_as_the_local_run(
    local_run, dask_cluster, tmp_path
):
    root, table, _ = local_run
    address, client = dask_cluster
    out = tmp_path / "out"
    argv = _cli("batch", str(root / "in"), "--out", str(out), "--scheduler", address)
    proc = subprocess.run(
        [*argv, "--top", str(TOP), "--seed", str(SEED)], capture_output=True, text=True, timeout=180
    )
    assert proc.returncode == 3, proc.stderr  # the broken mesh failed, the others did not
    assert f"dask: scheduler {address}, 2 workers, dashboard http://127.0.0.1:" in proc.stderr
    assert "5 objects: 4 ok (0 kept from an earlier run), 1 failed" in proc.stdout
    assert "failed: broken: cannot load mesh" in proc.stdout
    rows = pq.read_table(out / "summary.parquet").to_pylist()
    local = table.to_pylist()
    assert [(r["object"], r["status"]) for r in rows] == [(r["object"], r["status"]) for r in local]
    assert {r["worker"] for r in rows if r["status"] == "ok"} <= set(
        client.scheduler_info()["workers"]
    )
    for row in rows:
        if row["status"] == "ok":
            name = row["object"]
            assert comparable(read_plan(out, name)) == comparable(read_plan(root / "out", name))


def test_worker_killed_mid_task_fails_that_object_and_the_batch_goes_on(
    local_run, dask_cluster, tmp_path
):
    root, _, _ = local_run
    _, client = dask_cluster
    (tmp_path / "in").mkdir()
    for name in ("box_a.stl", "box_b.stl"):  # the same meshes as the local run's
        shutil.copy(root / "in" / name, tmp_path / "in" / name)
    listing = tmp_path / "objects.txt"
    # pentakis60 at x1.5 plans for several seconds: it is running when its worker dies.
    listing.write_text("pentakis60 1.5 slow\nin/box_a.stl\nin/box_b.stl\n")
    result = {}

    def batch_run() -> None:
        result["table"] = batch.run(listing, tmp_path / "out", client, top=TOP, seed=SEED)

    thread = threading.Thread(target=batch_run)
    thread.start()
    try:
        victim = _kill_worker_running(client, "handgrasp-plan-slow-")
    finally:
        thread.join(timeout=180)
    rows = {r["object"]: r for r in result["table"].to_pylist()}
    assert list(rows) == ["slow", "box_a", "box_b"]
    assert rows["slow"]["status"] == "error"
    assert "worker process died while planning it" in rows["slow"]["error"]
    assert victim in rows["slow"]["error"]
    assert not (tmp_path / "out" / "slow.plan.json").exists()
    for name in ("box_a", "box_b"):
        assert rows[name]["status"] == "ok", rows[name]["error"]
        got, ref = read_plan(tmp_path / "out", name), read_plan(root / "out", name)
        for doc in (got, ref):  # only the folder of the mesh file differs
            doc["batch"].pop("path"), doc["object"].pop("source")
        assert comparable(got) == comparable(ref)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted the killed worker


def test_time_limit_on_a_cluster_worker_fails_that_object_only(dask_cluster, tmp_path):
    _, client = dask_cluster

    # The slow object is a 1 152-face torus whose plan, in the worker processes,
    # never ends (patched through client.run): how long a real plan takes depends
    # on the machine, and a real plan of it fits in the limit on a quiet one. The
    # mesh still loads for real, so its row has its face count. The other object
    # is a 1.5 x 1 x 0.75 cm box, which the size test ends in milliseconds with
    # an empty plan (status ok). Each worker's one-off set-up is paid before the
    # limit starts (batch._warm_up).
    def endless_plans_of(name: str) -> None:
        import time

        import handgrasp.ranking as ranking

        real = getattr(ranking.plan, "real", ranking.plan)

        def plan(poly, *args, **kwargs):
            # Until the time limit stops it; after a minute, a real plan (so that a
            # limit that never fires fails the test instead of hanging it).
            give_up = time.monotonic() + 60.0
            while name in poly.source and time.monotonic() < give_up:
                time.sleep(0.01)
            return real(poly, *args, **kwargs)

        plan.real = real  # type: ignore[attr-defined]
        ranking.plan = plan

    def real_plans() -> None:
        import handgrasp.ranking as ranking

        ranking.plan = getattr(ranking.plan, "real", ranking.plan)

    torus = tmp_path / "torus.obj"
    trimesh.creation.torus(
        major_radius=0.045, minor_radius=0.018, major_sections=48, minor_sections=24
    ).export(torus)
    listing = tmp_path / "objects.txt"
    listing.write_text(f"{torus} 1.0 slow\nbox 0.1 tiny\n")
    client.run(endless_plans_of, "torus.obj")
    try:
        table = batch.run(listing, tmp_path / "out", client, top=TOP, seed=SEED, time_limit=3.0)
        rows = {r["object"]: r for r in table.to_pylist()}
        assert rows["slow"]["status"] == "error"
        assert rows["slow"]["error"] == "stopped at the time limit of 3 s"
        assert rows["slow"]["n_faces"] == 1152
        assert rows["tiny"]["status"] == "ok", rows["tiny"]["error"]
        assert rows["tiny"]["n_feasible"] == 0
        # A failed object is tried again by the next run; the object that was ok is kept.
        again = batch.run(listing, tmp_path / "out", client, top=TOP, seed=SEED, time_limit=3.0)
        rows = {r["object"]: r for r in again.to_pylist()}
        assert (rows["slow"]["resumed"], rows["slow"]["status"]) == (False, "error")
        assert (rows["tiny"]["resumed"], rows["tiny"]["status"]) == (True, "ok")
    finally:
        client.run(real_plans)


def test_simulate_puts_capacity_and_the_sim_document_in_the_plan():
    plain = _task(BatchInput("box", "box", 1.5))
    simulated = _task(BatchInput("box", "box", 1.5), simulate=True)
    # Plans made without --simulate keep their fingerprints; with it they differ.
    assert "simulate" not in plain.options.fingerprinted()
    assert plain.fingerprint != simulated.fingerprint
    result = batch.plan_object(simulated)
    assert result["status"] == "ok", result["error"]
    doc = json.loads(result["text"])
    assert doc["batch"]["options"]["simulate"] is True
    sim = doc["simulation"]
    assert sim["schema"] == "handgrasp.sim/1"
    reached = [g for g in doc["ranking"] if g["feasible"]]
    assert reached and len(sim["grasps"]) == len(reached)
    assert {g["rank"] for g in sim["grasps"]} == {g["rank"] for g in reached}
    for g in sim["grasps"]:
        assert len(g["lifts"]) == 4 and isinstance(g["hold"]["ok"], bool)
    assert doc["capacity"]["mass_kg"] > 0
    assert all("capacity_kg" in g["quality"] for g in reached)


# --------------------------------------------------------------------------- #
# Gaits in a batch.
# --------------------------------------------------------------------------- #


def test_gait_goal_writes_each_object_s_gait_and_resumes_only_with_it(tmp_path):
    from handgrasp.gait import plan_gait

    out = tmp_path / "out"
    opts = {"scale": 1.5, "top": TOP, "seed": SEED, "gait": "cycle:1"}
    table = batch.run(["box"], out, workers=1, **opts)
    (row,) = table.to_pylist()
    assert row["status"] == "ok", row["error"]
    doc = json.loads((out / "box.gait.json").read_text())
    plan_doc = read_plan(out, "box")
    assert doc["schema"] == "handgrasp.gait/1" and doc["goal"] == {"kind": "cycle", "count": 1}
    assert doc["batch"]["fingerprint"] == plan_doc["batch"]["fingerprint"]
    assert doc["batch"]["options"]["gait"] == "cycle:1"
    assert (row["gait_reached"], row["gait_moves"]) == (doc["reached"], len(doc["moves"]))
    # The same gait as plan_gait called directly with the object's seed.
    poly = Polyhedron.from_trimesh(handgrasp.objects.get("box").mesh, scale=1.5, source="box")
    ref = plan_gait(
        poly, handgrasp.load_hand("allegro_right"), 0.36, goal="cycle:1",
        rng=np.random.default_rng(batch.object_seed(SEED, "box")),
    ).to_json()  # fmt: skip
    assert doc["reached"] and ref["reached"]
    assert doc["states"] == ref["states"] and doc["moves"] == ref["moves"]
    page = (out / "summary.html").read_text()
    assert 'href="box.gait.json"' in page
    # A second run keeps both files; without the gait file the object is planned again.
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("box.*.json")}
    again = batch.run(["box"], out, workers=1, **opts).to_pylist()[0]
    assert again["resumed"] and again["gait_moves"] == row["gait_moves"]
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("box.*.json")} == stamps
    (out / "box.gait.json").unlink()
    third = batch.run(["box"], out, workers=1, **opts).to_pylist()[0]
    assert not third["resumed"] and (out / "box.gait.json").exists()
    # Without a goal the plan's fingerprint is the old one, and no gait column is filled.
    item = batch.collect_inputs(["box"], 1.5)[0]
    assert _task(item).fingerprint != _task(item, gait="cycle:1").fingerprint
    assert "gait" not in _task(item).options.fingerprinted()
