"""Regions of this tree against a git revision's, in one process, calls alternating.

    python benchmarks/bench_regions_ab.py [--baseline REV] [--runs N] [--wall] [OBJECT ...]
    python benchmarks/bench_regions_ab.py --plan mug,capsule,hip,scan [--runs N] [--baseline REV]

The revision's ``handgrasp/regions.py`` and ``handgrasp/region_sets.py`` are read
from git (default ``f54b2f5``) and imported beside the current package (the
rest of handgrasp is shared). Where the revision's compiled kernels
(``handgrasp/_sets_jit.py``, ``_overlay_jit.py``, ``_setup_jit.py``) differ from this tree's,
its own are written under the user cache (``handgrasp-ab/REV``, where numba keeps
their compiled code for the next run) and its modules call those. For each object
(built-in names, or mesh files) and with and without the completion, the two
constructions run on the same initial grasp in turns, N times each after a
warm-up, and the medians are compared. Alternating in one process keeps the two
under the same load: on a shared machine the ratio is steadier than two runs of
``bench_regions.py``. CPU time by default (``--wall``: wall time).

``--plan OBJECTS`` times the planner's calls instead: ``plan`` of each
``bench_plan.py`` object (seed 0, one worker) is run once with its
``contact_regions`` calls recorded, then each recorded call runs in turns as
above; the per-object sums of the medians are printed.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from handgrasp import objects
from handgrasp import regions as current
from handgrasp.initial import find_initial_grasps
from handgrasp.polyhedron import Polyhedron

MU = 0.36
ROOT = Path(__file__).resolve().parents[1]


def _git_show(rev: str, path: str) -> str:
    return subprocess.run(
        ["git", "show", f"{rev}:{path}"], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout


#: The compiled kernels a revision's regions and region_sets call (``compiled(name)``).
KERNELS = ("_sets_jit", "_overlay_jit", "_setup_jit")


def baseline_kernels(rev: str) -> dict[str, ModuleType]:
    """The revision's kernel modules that differ from this tree's, loaded from files
    under the user cache (so that numba's on-disk cache of them is reused)."""
    out: dict[str, ModuleType] = {}
    folder = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "handgrasp-ab" / rev
    for name in KERNELS:
        try:
            src = _git_show(rev, f"handgrasp/{name}.py")
        except subprocess.CalledProcessError:
            continue  # the revision has no such kernel: nothing calls it
        if src == (ROOT / "handgrasp" / f"{name}.py").read_text():
            continue
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{name}.py"
        if not path.exists() or path.read_text() != src:
            path.write_text(src)
        mod_name = f"handgrasp._baseline{name}"
        spec = importlib.util.spec_from_file_location(mod_name, path)
        module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
        sys.modules[mod_name] = module
        spec.loader.exec_module(module)  # type: ignore[union-attr]
        out[name] = module
    return out


def _with_kernels(module: ModuleType, kernels: dict[str, ModuleType]) -> None:
    """Make ``module``'s ``compiled(name)`` return the revision's kernels where given."""
    real = vars(module).get("compiled")
    if real is None or not kernels:
        return

    def compiled(name: str) -> Any:
        got = real(name)
        return kernels.get(name, got) if got is not None else None

    vars(module)["compiled"] = compiled


def baseline_regions(rev: str) -> ModuleType:
    """The revision's regions module, using the revision's region_sets and kernels."""
    kernels = baseline_kernels(rev)
    sets_name = "handgrasp._baseline_region_sets"
    spec = importlib.util.spec_from_loader(sets_name, loader=None)
    sets = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[sets_name] = sets
    exec(
        compile(_git_show(rev, "handgrasp/region_sets.py"), "region_sets@" + rev, "exec"),
        vars(sets),
    )
    _with_kernels(sets, kernels)
    src = _git_show(rev, "handgrasp/regions.py")
    src = src.replace("from handgrasp import region_sets as rs_", f"import {sets_name} as rs_")
    src = src.replace("from handgrasp.region_sets import", f"from {sets_name} import")
    name = "handgrasp._baseline_regions"
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader=None))  # type: ignore[arg-type]
    sys.modules[name] = module
    exec(compile(src, "regions@" + rev, "exec"), vars(module))
    _with_kernels(module, kernels)
    return module


def plan_calls(spec: str) -> tuple[Polyhedron, list[tuple[Any, float, dict[str, Any]]]]:
    """The object of a ``bench_plan.py`` spec and the ``contact_regions`` calls its plan makes."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_plan

    from handgrasp import planning

    calls: list[tuple[Any, float, dict[str, Any]]] = []
    real = planning.contact_regions

    def recorded(poly: Polyhedron, contacts: Any, mu: float, **kw: Any) -> Any:
        calls.append((np.array(contacts), mu, dict(kw)))
        return real(poly, contacts, mu, **kw)

    planning.contact_regions = recorded  # type: ignore[assignment]
    try:
        bench_plan.measure(spec, 32, 1)
    finally:
        planning.contact_regions = real  # type: ignore[assignment]
    return bench_plan._object(spec), calls


def plan_main(specs: str, base: ModuleType, runs: int, clock: Any) -> None:
    print(f"{'object':<12} {'calls':>5} {'baseline':>10} {'this tree':>10} {'ratio':>6}")
    for spec in specs.split(","):
        poly, calls = plan_calls(spec)
        total = [0.0, 0.0]
        for contacts, mu, kw in calls:
            times: dict[int, list[float]] = {0: [], 1: []}
            for k in range(2 * runs + 2):
                module = (base, current)[k % 2]
                t0 = clock()
                module.contact_regions(poly, contacts, mu, **kw)
                if k >= 2:
                    times[k % 2].append(clock() - t0)
            for i in (0, 1):
                total[i] += 1e3 * statistics.median(times[i])
        a, b = total
        print(f"{spec:<12} {len(calls):>5} {a:8.1f} ms {b:7.1f} ms {b / a:6.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("objects", nargs="*", default=["pentakis60", "box", "frame"])
    parser.add_argument("--baseline", default="f54b2f5")
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--wall", action="store_true")
    parser.add_argument("--plan", help="bench_plan objects whose plan's regions calls to time")
    args = parser.parse_args()
    clock = time.perf_counter if args.wall else time.process_time
    base = baseline_regions(args.baseline)
    print(
        f"regions: this tree against {args.baseline}, median of {args.runs} alternating calls "
        f"({'wall' if args.wall else 'CPU'} time)"
    )
    if args.plan:
        plan_main(args.plan, base, args.runs, clock)
        return
    print(f"{'object':<12} {'construction':<19} {'baseline':>10} {'this tree':>10} {'ratio':>6}")
    for name in args.objects:
        if Path(name).suffix:
            poly = Polyhedron.from_file(name)
            grasp = find_initial_grasps(poly, MU, np.random.default_rng(0), count=1)[0]
        else:
            poly = objects.get(name)
            grasp = find_initial_grasps(
                poly, MU, np.random.default_rng(1), count=1, check_regions=False
            )[0]
        for completion in (True, False):
            times: dict[int, list[float]] = {0: [], 1: []}
            for k in range(2 * args.runs + 4):
                module = (base, current)[k % 2]
                t0 = clock()
                module.contact_regions(poly, grasp, MU, completion=completion)
                if k >= 4:
                    times[k % 2].append(clock() - t0)
            a, b = (1e3 * statistics.median(times[i]) for i in (0, 1))
            label = "paper + completion" if completion else "paper only"
            print(f"{Path(name).stem:<12} {label:<19} {a:8.2f} ms {b:7.2f} ms {b / a:6.2f}")


if __name__ == "__main__":
    main()
