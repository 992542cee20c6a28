"""Run every benchmark of this folder, one after the other (``make bench``).

    python benchmarks/run.py [--quick] [--list] [NAME ...]

Each benchmark runs as its own process with the arguments below, so that one
benchmark's imports and caches do not distort another's. ``--quick`` uses the
short arguments (a look in about a minute on 2 cores, 47 s here, instead of tens of
minutes); the figures in the README come from the full arguments. ``--list``
prints the scripts and their arguments without running them. Names select
benchmarks (``startup``, ``closure``, ...). Exits 1 if any benchmark failed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: script -> (full arguments, quick arguments)
BENCHMARKS: dict[str, tuple[list[str], list[str]]] = {
    "bench_startup.py": (["--runs", "21"], ["--runs", "5"]),
    "bench_closure.py": ([], ["--triples", "2000", "--repeats", "3"]),
    "bench_regions.py": ([], ["--rounds", "2", "--runs", "3", "--grid", "2", "--no-coverage"]),
    "bench_ik.py": (["--count", "100"], ["--count", "10", "--backends", "pinocchio"]),
    "bench_plan.py": (["--runs", "7"], ["--runs", "1", "--objects", "box:1.5"]),
    "bench_multibody.py": ([], ["--skip-plan"]),
    "bench_scale.py": ([], ["--sizes", "3,4", "--runs", "1"]),
    "bench_load.py": ([], ["--runs", "1", "--objects", "hip,elbow", "--no-baseline"]),
    "bench_regions_baseline.py": ([], ["--samples", "2000"]),
    "bench_regions_ab.py": ([], ["--runs", "3", "box"]),
    "bench_sim.py": (["--top", "8"], ["--top", "1", "--objects", "box:1.5", "--rounds", "1"]),
    "bench_batch.py": ([], ["--objects", "2", "--runs", "1", "--top", "4"]),
    "bench_gait.py": (["--seeds", "8"], ["--seeds", "2", "--objects", "box:1.5"]),
    "bench_decomposition_cache.py": (["--runs", "3"], ["--runs", "1"]),
    "probe_box_faces.py": (["--gaits"], ["--scales", "1", "--tries", "20"]),
    "bench_plan_seeds.py": ([], ["--objects", "capsule", "--seeds", "2"]),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs, for a quick look")
    parser.add_argument("--list", action="store_true", help="print the benchmarks, run none")
    parser.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    args = parser.parse_args()
    chosen = [
        s for s in BENCHMARKS if not args.names or s.removeprefix("bench_")[:-3] in args.names
    ]
    unknown = set(args.names) - {s.removeprefix("bench_")[:-3] for s in BENCHMARKS}
    if unknown:
        parser.error(f"unknown benchmark(s) {sorted(unknown)}; choose from {_names()}")
    failed = []
    for script in chosen:
        extra = BENCHMARKS[script][1 if args.quick else 0]
        if args.list:
            print(script, *extra)
            continue
        print(f"== {script} {' '.join(extra)}", flush=True)
        t0 = time.perf_counter()
        code = subprocess.call([sys.executable, str(HERE / script), *extra])
        print(f"== {script}: exit {code}, {time.perf_counter() - t0:.0f} s\n", flush=True)
        if code != 0:
            failed.append(script)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


def _names() -> list[str]:
    return [s.removeprefix("bench_")[:-3] for s in BENCHMARKS]


if __name__ == "__main__":
    sys.exit(main())
