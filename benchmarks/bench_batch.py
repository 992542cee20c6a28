"""Throughput of ``handgrasp.batch.run`` on Dask against a plain loop of ``plan``.

A folder of generated objects the Allegro hand grasps (boxes and hexagonal and
octagonal prisms of 10 to 15 cm, STL files) is planned, alternately in the same
process, ``--runs`` times each, by

- loop: ``Polyhedron.from_file`` and ``plan(..., workers=1)`` per object in
  this process, with the object's batch seed (the baseline);
- dask 1 / dask 2: ``batch.run`` on a ``LocalCluster`` of 1 or 2 single-threaded
  worker processes, into a fresh output folder each time (nothing is resumed).

The clusters are started once, before the runs, and each worker plans one
object untimed first (imports, hand model); their start-up is reported apart.
The loop is warmed up the same way.

Reported (medians over runs): wall time, objects per minute, the ratio to the
loop, the planning time per object (loop: wall / objects; Dask: the tasks' own
``time_s``, measured inside the task), and Dask's overhead per object:
``(wall x workers - sum of the tasks' own time_s) / objects``, the time a
worker slot spends on anything but planning (scheduling, transfers, the
client's writes, run()'s checks and summary). A batch of empty mesh files,
which fail at once, gives the overhead with no planning at all.

Usage: python benchmarks/bench_batch.py [--objects 12] [--runs 3] [--top 32]
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

# Dask's nanny starts each worker with one BLAS / OpenMP thread; the loop in this
# process gets the same, or it would compete with itself for the cores.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from handgrasp import batch  # noqa: E402
from handgrasp.hands import load_hand  # noqa: E402
from handgrasp.polyhedron import Polyhedron  # noqa: E402
from handgrasp.ranking import plan  # noqa: E402


def generated_objects(folder: Path, count: int, rng: np.random.Generator) -> list[Path]:
    """``count`` boxes and prisms of hand size, as STL files in ``folder``."""
    paths = []
    for k in range(count):
        kind = ("box", "hex", "oct")[k % 3]
        if kind == "box":
            extents = rng.uniform([0.11, 0.085, 0.07], [0.15, 0.11, 0.09])
            mesh = trimesh.creation.box(extents=extents)
        else:
            sections = 6 if kind == "hex" else 8
            mesh = trimesh.creation.cylinder(
                radius=rng.uniform(0.055, 0.07), height=rng.uniform(0.08, 0.11), sections=sections
            )
        path = folder / f"{kind}_{k:03d}.stl"
        mesh.export(path)
        paths.append(path)
    return paths


def plain_loop(paths: list[Path], top: int, seed: int) -> float:
    hand = load_hand("allegro_right")
    t0 = time.perf_counter()
    for path in paths:
        rng = np.random.default_rng(batch.object_seed(seed, path.stem))
        plan(Polyhedron.from_file(path), hand, 0.36, top=top, rng=rng, workers=1)
    return time.perf_counter() - t0


def _warm_worker() -> None:
    from handgrasp import objects
    from handgrasp.batch import _hand
    from handgrasp.polyhedron import Polyhedron as Poly
    from handgrasp.ranking import plan as plan_

    box = objects.get("box")
    plan_(Poly.from_trimesh(box.mesh, scale=1.5), _hand("allegro_right"), 0.36, top=2, workers=1)


def start_cluster(n: int) -> tuple[Any, Any, float]:
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        silence_logs=logging.ERROR,
    )
    client = Client(cluster)
    client.run(_warm_worker)
    return cluster, client, time.perf_counter() - t0


def dask_run(client: Any, inputs: Path, out: Path, top: int, seed: int) -> tuple[float, float]:
    """Wall time of run(), and the sum of the tasks' own time_s."""
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    table = batch.run(inputs, out, client, top=top, seed=seed)
    wall = time.perf_counter() - t0
    busy = sum(t or 0.0 for t in table.column("time_s").to_pylist())
    return wall, busy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=12)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--top", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    logging.getLogger("distributed").setLevel(logging.ERROR)
    root = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    try:
        inputs = root / "objects"
        inputs.mkdir()
        paths = generated_objects(inputs, args.objects, np.random.default_rng(args.seed))
        empty = root / "empty"
        empty.mkdir()
        for k in range(args.objects):
            (empty / f"empty_{k:03d}.stl").write_text("solid empty\nendsolid empty\n")

        plain_loop(paths[:1], 2, args.seed)  # warm-up: imports, hand model, caches
        clusters = {}
        for n in (1, 2):
            cluster, client, startup = start_cluster(n)
            clusters[n] = (cluster, client)
            print(f"LocalCluster of {n} worker(s): started and warmed up in {startup:.1f} s")

        loop_walls: list[float] = []
        dask_walls: dict[int, list[float]] = {1: [], 2: []}
        overheads: dict[int, list[float]] = {1: [], 2: []}
        task_times: dict[int, list[float]] = {1: [], 2: []}
        empty_overheads: dict[int, list[float]] = {1: [], 2: []}
        for run in range(args.runs):
            loop_walls.append(plain_loop(paths, args.top, args.seed))
            for n, (_, client) in clusters.items():
                wall, busy = dask_run(client, inputs, root / f"out{n}_{run}", args.top, args.seed)
                dask_walls[n].append(wall)
                task_times[n].append(busy / args.objects)
                overheads[n].append((wall * n - busy) / args.objects)
                wall, busy = dask_run(client, empty, root / f"empty{n}_{run}", args.top, args.seed)
                empty_overheads[n].append((wall * n - busy) / args.objects)
            print(f"run {run + 1}/{args.runs} done", flush=True)

        for _, (cluster, client) in clusters.items():
            client.close()
            cluster.close()

        loop = statistics.median(loop_walls)
        print(
            f"\n{args.objects} objects, top {args.top}, {args.runs} runs (medians); "
            "objects/min = objects / wall time"
        )
        print(
            f"| {'set-up':<26} | {'wall [s]':>8} | {'objects/min':>11} | {'x loop':>6} | "
            f"{'plan/object [s]':>15} | {'overhead/object [ms]':>20} | "
            f"{'same, empty meshes [ms]':>23} |"
        )
        print(f"|{'-' * 28}|{'-' * 9}:|{'-' * 12}:|{'-' * 7}:|{'-' * 16}:|{'-' * 21}:|{'-' * 24}:|")
        print(
            f"| {'plain loop of plan':<26} | {loop:8.2f} | {60 * args.objects / loop:11.1f} | "
            f"{1.0:6.2f} | {loop / args.objects:15.2f} | {'':>20} | {'':>23} |"
        )
        for n in (1, 2):
            wall = statistics.median(dask_walls[n])
            print(
                f"| {f'batch.run, {n} worker(s)':<26} | {wall:8.2f} | "
                f"{60 * args.objects / wall:11.1f} | {loop / wall:6.2f} | "
                f"{statistics.median(task_times[n]):15.2f} | "
                f"{1e3 * statistics.median(overheads[n]):20.0f} | "
                f"{1e3 * statistics.median(empty_overheads[n]):23.0f} |"
            )
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
