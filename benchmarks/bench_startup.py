"""Start-up time of the command line: ``handgrasp objects`` and ``handgrasp --help``.

    python benchmarks/bench_startup.py [--runs 21]

Each command runs as a fresh process (the console script's interpreter), the
way a user starts it; the median wall time over ``--runs`` runs is reported.
The baseline, measured alternately in the same process, is a bare
``python -c pass`` (the interpreter's own start-up), and the eager import of
the whole package as it was before imports were made lazy (``import
handgrasp.polyhedron, handgrasp.objects, handgrasp.closure,
handgrasp.regions``). The aim is at most 0.3 s for both commands.

handgrasp's bytecode is written first, as an installed package has it (see
``_bytecode.py``); ``--source-compile`` leaves it out.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from _bytecode import compile_package

COMMANDS = {
    "python -c pass (baseline)": [sys.executable, "-c", "pass"],
    "handgrasp objects": [sys.executable, "-m", "handgrasp.cli", "objects"],
    "handgrasp --help": [sys.executable, "-m", "handgrasp.cli", "--help"],
    "handgrasp regions --help": [sys.executable, "-m", "handgrasp.cli", "regions", "--help"],
    "eager import of the package (baseline)": [
        sys.executable,
        "-c",
        "import handgrasp.polyhedron, handgrasp.objects, handgrasp.closure, handgrasp.regions",
    ],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=21)
    parser.add_argument(
        "--source-compile",
        action="store_true",
        help="do not write handgrasp's bytecode first (see _bytecode.py)",
    )
    args = parser.parse_args()
    if not args.source_compile:
        compile_package()
    times: dict[str, list[float]] = {k: [] for k in COMMANDS}
    for _ in range(args.runs):
        for name, cmd in COMMANDS.items():  # alternately, so that load changes hit all
            t0 = time.perf_counter()
            subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
            times[name].append(time.perf_counter() - t0)
    base = statistics.median(times["python -c pass (baseline)"])
    print(f"median of {args.runs} runs, fresh process each")
    print(f"{'command':<42}{'median [s]':>11}{'x python':>10}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:<42}{med:>11.3f}{med / base:>10.1f}")


if __name__ == "__main__":
    main()
