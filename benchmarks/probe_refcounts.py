"""How many atomic reference counts numba's runtime makes in one regions call, per kernel.

    python benchmarks/probe_refcounts.py [--object pentakis60] [--no-completion]

A child process compiles the region kernels with ``NUMBA_DEBUG_NRT=1`` (numba's runtime
then prints every ``NRT_Incref`` and ``NRT_Decref``) into a fresh temporary cache, so the
program's own cache is left alone; the compile takes a minute or two. It runs one
``contact_regions`` call of the object's initial grasp (seed 1, mu = 0.36) to warm up,
then one more between markers, each kernel call wrapped in markers of its own, and this
script counts the increfs and decrefs between them.

Each of those is an atomic add on the array's reference count, a few nanoseconds: tens
of thousands per call were a tenth of the kernels' time. They come from arrays bound or
reassigned inside loops, from views made per iteration, and from calls to kernel
functions whose exception branches keep numba's refcount pruning from removing the pair
around them. The counts depend on the code only, not on the machine.
"""

from __future__ import annotations

import argparse
import collections
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The child: each kernel call between markers on stdout (flushed with the C stdio
#: buffers, where the runtime prints), then one regions call between START and STOP.
CHILD = r"""
import ctypes, importlib, os, sys, warnings
import numpy as np
warnings.simplefilter("ignore")
from numba.core.registry import CPUDispatcher
from handgrasp import objects, regions
from handgrasp.initial import find_initial_grasps
libc = ctypes.CDLL(None)
name, completion = sys.argv[1], sys.argv[2] == "1"
poly = objects.get(name)
grasp = find_initial_grasps(poly, 0.36, np.random.default_rng(1), count=1, check_regions=False)[0]
regions.contact_regions(poly, grasp, 0.36, completion=completion)

def mark(text):
    libc.fflush(None)
    os.write(1, ("@@" + text + "\n").encode())

def wrap(module, attr):
    kernel = getattr(module, attr)
    def call(*args, **kwargs):
        mark("B " + module.__name__.split(".")[-1] + "." + attr)
        try:
            return kernel(*args, **kwargs)
        finally:
            mark("E")
    setattr(module, attr, call)

for name_ in ("_overlay_jit", "_sets_jit", "_setup_jit", "_fc3_jit"):
    module = importlib.import_module("handgrasp." + name_)
    for attr in dir(module):
        if isinstance(getattr(module, attr), CPUDispatcher) and not attr.startswith("_"):
            wrap(module, attr)
mark("START")
regions.contact_regions(poly, grasp, 0.36, completion=completion)
mark("STOP")
"""


def count(lines: list[str]) -> collections.Counter[str]:
    """Increfs and decrefs per kernel between the START and STOP markers."""
    counts: collections.Counter[str] = collections.Counter()
    on, kernel = False, "(outside the kernels)"
    for line in lines:
        if line.startswith("@@START"):
            on = True
        elif line.startswith("@@STOP"):
            break
        elif not on:
            continue
        elif line.startswith("@@B "):
            kernel = line[4:].strip()
        elif line.startswith("@@E"):
            kernel = "(outside the kernels)"
        elif "NRT_Incref" in line or "NRT_Decref" in line:
            counts[kernel] += 1
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--object", default="pentakis60")
    ap.add_argument("--no-completion", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="handgrasp-nrt-") as cache:
        env = dict(os.environ, NUMBA_DEBUG_NRT="1", NUMBA_CACHE_DIR=cache, HANDGRASP_JIT="1")
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep
        )
        out = subprocess.run(
            [sys.executable, "-c", CHILD, args.object, "0" if args.no_completion else "1"],
            env=env, capture_output=True, text=True, errors="replace", check=True,
        )  # fmt: skip
    counts = count(out.stdout.splitlines())
    what = "paper only" if args.no_completion else "paper + completion"
    print(f"NRT increfs + decrefs in one regions call, {args.object}, {what}")
    for kernel, n in counts.most_common():
        print(f"{n:8d}  {kernel}")
    print(f"{sum(counts.values()):8d}  total")


if __name__ == "__main__":
    main()
