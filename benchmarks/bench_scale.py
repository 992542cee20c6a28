"""Regions at mesh scale: icospheres of 1 280 to 81 920 faces.

    python benchmarks/bench_scale.py [--sizes 3,4,5,6] [--runs 3]

For each icosphere (radius 6 cm, subdivisions 3..6: 1 280, 5 120, 20 480 and
81 920 faces, written as STL files to a temporary folder) it runs the command a
user types, ``handgrasp regions MESH --auto --seed 0``, as a child process and
reports its wall time (median of N runs, Python start-up and imports
included), its CPU time (user + system, median; steadier than the wall time on
a shared machine) and its peak resident memory (from the child's rusage), then
the cost per face as it grows. In the same run, one child per size also reports
the in-process split: load, initial grasp, regions. The baseline is the same
command on the smallest mesh: the ratio column says how the cost grows
against the face count.

handgrasp's bytecode is written first, as an installed package has it (see
``_bytecode.py``); ``--source-compile`` leaves it out.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import trimesh
from _bytecode import compile_package

SPLIT = """
import json, sys, time
import numpy as np
t0 = time.perf_counter()
from handgrasp import Polyhedron, contact_regions, find_initial_grasps
t1 = time.perf_counter()
poly = Polyhedron.from_file(sys.argv[1])
t2 = time.perf_counter()
grasp = find_initial_grasps(poly, 0.36, np.random.default_rng(0), count=1)[0]
t3 = time.perf_counter()
rs = contact_regions(poly, grasp, 0.36)
t4 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "load": t2 - t1, "initial": t3 - t2, "regions": t4 - t3,
                  "n_regions": len(rs.regions), "n_patches": len(rs.patches())}))
"""


def run_measured(argv: list[str]) -> tuple[float, float, str, float]:
    t0 = time.perf_counter()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(r)
        os.dup2(w, 1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.execvp(argv[0], argv)
    os.close(w)
    chunks = []
    while True:
        data = os.read(r, 1 << 16)
        if not data:
            break
        chunks.append(data)
    os.close(r)
    _, status, usage = os.wait4(pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(argv)} failed with status {status}")
    cpu = usage.ru_utime + usage.ru_stime
    return wall, usage.ru_maxrss / 1024.0, b"".join(chunks).decode(), cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--sizes", default="3,4,5,6", help="icosphere subdivisions")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument(
        "--source-compile",
        action="store_true",
        help="do not write handgrasp's bytecode first (see _bytecode.py)",
    )
    args = parser.parse_args()
    if not args.source_compile:
        compile_package()
    exe = str(Path(sys.executable).with_name("handgrasp"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for sub in (int(s) for s in args.sizes.split(",")):
            mesh = trimesh.creation.icosphere(subdivisions=sub, radius=0.06)
            path = Path(tmp) / f"icosphere{sub}.stl"
            mesh.export(path)
            walls, peaks, cpus = [], [], []
            for _ in range(args.runs):
                wall, peak, _, cpu = run_measured(
                    [exe, "regions", str(path), "--auto", "--seed", "0"]
                )
                walls.append(wall)
                peaks.append(peak)
                cpus.append(cpu)
            _, _, out, _ = run_measured([sys.executable, "-c", SPLIT, str(path)])
            split = json.loads(out.strip().splitlines()[-1])
            cpu = statistics.median(cpus)
            rows.append((len(mesh.faces), statistics.median(walls), max(peaks), split, cpu))
    base_faces, base_wall = rows[0][0], rows[0][1]
    print(
        "handgrasp regions ICOSPHERE.stl --auto --seed 0 (child process, median of "
        f"{args.runs}; peak RSS over the runs)"
    )
    print(
        f"{'faces':>7} {'wall':>8} {'cpu':>7} {'peak':>9} {'ms/face':>8} {'x smallest':>11} | "
        f"{'import':>7} {'load':>6} {'initial':>8} {'regions':>8} {'regions#':>9} {'patches':>8}"
    )
    for faces, wall, peak, sp, cpu in rows:
        print(
            f"{faces:>7} {wall:7.2f}s {cpu:6.2f}s {peak:6.0f} MiB {wall / faces * 1e3:8.3f} "
            f"{wall / base_wall:6.1f} (faces x{faces / base_faces:g}) | "
            f"{sp['import']:6.2f}s {sp['load']:5.2f}s {sp['initial']:7.2f}s {sp['regions']:7.2f}s "
            f"{sp['n_regions']:>9} {sp['n_patches']:>8}"
        )


if __name__ == "__main__":
    main()
