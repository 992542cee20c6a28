"""Calibration of the MuJoCo tests against the analytic load capacity, and their time.

For each object, ``plan`` (mu 0.36, seed 0, ``--top`` grasps), then for every reached
grasp, in one process (MuJoCo uses one core):

- **calibration**: the hold test at 0.5x and 2x the grasp's analytic capacity
  (:mod:`handgrasp.capacity`), and the lift test of every contact whose three
  remaining fingers have a capacity above 5 g, at 0.5x and 2x that capacity. Counted:
  the share that hold at 0.5x (aim >= 95 %) and that fail at 2x (aim >= 80 %);
- **default mass** (500 kg/m^3 x volume, or ``--mass``): the hold and every lift
  test, and whether each verdict is the analysis's (holds iff capacity >= mass). Promised
  lifts that hold, side by side with non-promised lifts whose three remaining contacts
  are not force closure that fail; those are split into *one side* (the three normals
  within 90 deg of each other: one face, or nearly coplanar neighbours) and *opposing*
  (hard negatives); the plans give few of the latter, so more are made on the box by
  moving the thumb on its face (``_hard_negatives``);
- **time** per simulated grasp: hold + 4 lifts at the default mass (scene build
  included, and apart), median, and the real-time factor (simulated seconds per wall
  second) as a ratio measured in the same process.

Then the ranking by capacity on the box x1.5 for a 0.2 kg object: which grasps carry
it, or why none does.

Usage: python benchmarks/bench_sim.py [--top 8] [--objects box:1.5,pentakis60:2.5,...]
       [--mass M]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from handgrasp import objects
from handgrasp.capacity import annotate_capacity, capacity_note, default_mass
from handgrasp.closure import force_closure
from handgrasp.hands import load_hand
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import plan
from handgrasp.simulate import GraspRunner, SimGrasp, SimSettings

MU = 0.36
MIN_CAPACITY_KG = 0.005


def _share(flags: list[bool]) -> str:
    if not flags:
        return "n/a (0)"
    return f"{100.0 * sum(flags) / len(flags):.0f} % ({sum(flags)}/{len(flags)})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=8)
    parser.add_argument("--objects", default="box:1.5,pentakis60:2.5,frustum14:2.0,l_block:2.0")
    parser.add_argument("--mass", type=float, default=None)
    parser.add_argument("--rounds", type=int, default=3, help="timing rounds")
    args = parser.parse_args()
    hand = load_hand("allegro_right")
    cfg = SimSettings()
    per_test_sim_s = cfg.settle_s + 6 * (cfg.ramp_s + cfg.load_s)
    half_ok: list[bool] = []
    twice_fail: list[bool] = []
    promised_ok: list[bool] = []
    one_face_fail: list[bool] = []
    hard_fail: list[bool] = []
    agree: list[bool] = []
    grasp_times: list[float] = []
    build_times: list[float] = []
    rt_factors: list[float] = []
    rows = []
    for spec in args.objects.split(","):
        name, scale = spec.split(":")
        base = objects.get(name)
        poly = Polyhedron.from_trimesh(base.mesh, scale=float(scale), source=base.source)
        p = plan(poly, hand, MU, top=args.top, rng=np.random.default_rng(0), workers=1)
        mass = default_mass(poly) if args.mass is None else args.mass
        counts: dict[str, list[bool]] = {
            k: [] for k in ("half", "twice", "promised", "one", "hard", "agree")
        }
        for g in p.feasible:
            sg = SimGrasp.from_ranked(g)
            t0 = time.process_time()
            run = GraspRunner(hand, poly, sg, MU)
            t1 = time.process_time()
            # Time: hold + 4 lifts at the default mass (also gives the default-mass verdicts).
            hold = run.hold(mass)
            lifts = [run.lift(k, mass) for k in range(4)]
            t2 = time.process_time()
            build_times.append(t1 - t0)
            grasp_times.append(t2 - t0)
            rt_factors.append(5 * per_test_sim_s / (t2 - t1))
            counts["agree"].append(hold.ok == (run.capacity_kg >= mass))
            for k, res in enumerate(lifts):
                counts["agree"].append(res.ok == (run.lift_capacity_kg[k] >= mass))
                keep = [i for i in range(4) if i != k]
                if k in sg.lift:
                    counts["promised"].append(res.ok)
                    continue
                fc = force_closure(sg.contacts[keep], sg.normals[keep], MU)
                if fc.is_force_closure:
                    continue
                # Opposing: two of the three normals more than 90 deg apart.
                opposing = np.min(sg.normals[keep] @ sg.normals[keep].T) < 0.0
                counts["hard" if opposing else "one"].append(not res.ok)
            # Calibration against the analytic capacity.
            tests = [(None, run.capacity_kg)] + [
                (k, c) for k, c in enumerate(run.lift_capacity_kg) if c > MIN_CAPACITY_KG
            ]
            for k, cap in tests:
                if cap <= MIN_CAPACITY_KG:
                    continue
                for factor, key in ((0.5, "half"), (2.0, "twice")):
                    res = run.hold(factor * cap) if k is None else run.lift(k, factor * cap)
                    counts[key].append(res.ok if key == "half" else not res.ok)
        half_ok += counts["half"]
        twice_fail += counts["twice"]
        promised_ok += counts["promised"]
        one_face_fail += counts["one"]
        hard_fail += counts["hard"]
        agree += counts["agree"]
        rows.append(
            f"| {name} x{scale} | {len(p.feasible)} | {mass:.3f} | {_share(counts['half'])} | "
            f"{_share(counts['twice'])} | {_share(counts['promised'])} | "
            f"{_share(counts['one'])} | {_share(counts['hard'])} | {_share(counts['agree'])} |"
        )
        print(f"done {spec}", flush=True)
    print()
    print(
        "| object | grasps | default mass [kg] | hold at 0.5x capacity | fail at 2x | "
        "promised lifts hold (default mass) | non-FC lifts fail: one side | "
        "non-FC lifts fail: opposing faces | sim verdict = (capacity >= mass) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(r)
    print(
        f"| all | {len(grasp_times)} | | {_share(half_ok)} | {_share(twice_fail)} | "
        f"{_share(promised_ok)} | {_share(one_face_fail)} | {_share(hard_fail)} | "
        f"{_share(agree)} |"
    )
    print()
    print(
        f"CPU time per simulated grasp at that mass (hold + 4 lifts, 6 directions each, "
        "one core): median "
        f"{statistics.median(grasp_times):.2f} s (scene build {statistics.median(build_times):.2f}"
        f" s of it); real-time factor {statistics.median(rt_factors):.1f}x "
        f"({5 * per_test_sim_s:.2f} s simulated per grasp)"
    )
    # Ranking by capacity for a 0.2 kg object on the box x1.5.
    box = objects.get("box")
    poly = Polyhedron.from_trimesh(box.mesh, scale=1.5, source=box.source)
    p = plan(poly, hand, MU, top=32, rng=np.random.default_rng(0), workers=1)
    _hard_negatives(hand, poly, p, mass=args.mass)
    _timing(hand, poly, p, args.rounds)
    ranked = annotate_capacity(p, 0.2, rank_by_capacity=True)
    print()
    print("box x1.5, mu 0.36, 0.2 kg, top 32, --rank-by capacity:")
    print("  " + capacity_note(ranked, 0.2))
    for g in ranked.grasps[:3]:
        q = g.quality
        print(
            f"  rank {g.rank}: capacity {q['capacity_kg']:.3f} kg, worst promised lift "
            f"{q['gait_capacity_kg']:.3f} kg, lifts {list(g.lift)}"
        )


def _hard_negatives(hand: object, poly: Polyhedron, p: object, mass: float | None) -> None:
    """Reachable non-FC triples on opposing faces, made by moving the thumb on its face.

    For the first 2 reached grasps on the box x1.5, the thumb's contact is moved by 2-4 cm
    on its face (grid), the grasp re-solved by IK with the same fingers; every lift of a
    finger that leaves the thumb and two fingers on the opposite face not force closure
    is simulated at the default mass and at 45 g.
    """
    from handgrasp.ik import solve_grasp_ik

    rng = np.random.default_rng(0)
    masses = sorted({default_mass(poly) if mass is None else mass, 0.045}, reverse=True)
    fails = {m: [] for m in masses}
    margins: list[float] = []
    capacities: list[float] = []
    for g in p.feasible[:2]:  # type: ignore[attr-defined]
        thumb = g.ik.assignment["thumb"]
        for dx in (-0.04, -0.03, -0.02, 0.0, 0.02):
            for dy in (-0.03, -0.02, 0.0, 0.02, 0.03):
                if max(abs(dx), abs(dy)) < 0.02:
                    continue
                moved = g.contacts.copy()
                moved[thumb] += [dx, dy, 0.0]
                half = poly.mesh.bounds[1] - 0.003
                if np.any(np.abs(moved[thumb][:2]) > half[:2]):
                    continue
                snap = poly.snap(moved)
                lifts = []
                for k in range(4):
                    keep = [i for i in range(4) if i != k]
                    fc = force_closure(snap.points[keep], snap.normals[keep], MU)
                    opposing = np.min(snap.normals[keep] @ snap.normals[thumb]) < -0.99
                    if k != thumb and not fc.is_force_closure and opposing:
                        lifts.append((k, fc.margin))
                if not lifts:
                    continue
                ik = solve_grasp_ik(
                    hand,  # type: ignore[arg-type]
                    snap.points,
                    snap.normals,
                    MU,
                    obstacle=poly.mesh,
                    assignment=g.ik.assignment,
                    rng=rng,
                )
                if not ik.feasible:
                    continue
                sg = SimGrasp(
                    0,
                    snap.points,
                    snap.normals,
                    dict(ik.assignment),
                    ik.palm_position,
                    ik.palm_quaternion_wxyz,
                    dict(ik.joints),
                    (),
                )
                run = GraspRunner(hand, poly, sg, MU)  # type: ignore[arg-type]
                for k, margin in lifts:
                    margins.append(float(np.degrees(margin)))
                    capacities.append(run.lift_capacity_kg[k])
                    for m in masses:
                        fails[m].append(not run.lift(k, m).ok)
    print()
    print(
        f"hard negatives on box x1.5 (thumb moved on its face, the lift leaves it and two "
        f"fingers on the opposite face, not FC): {len(margins)} lifts, FC margins "
        f"{min(margins, default=0):.1f} to {max(margins, default=0):.1f} deg, analytic "
        f"capacity max {max(capacities, default=0):.3f} kg"
    )
    for m, f in fails.items():
        print(f"  fail at {m:.3f} kg: {_share(f)}")


def _timing(hand: object, poly: Polyhedron, p: object, rounds: int) -> None:
    """Hold + 4 lifts at 45 g (every promised lift holds: full-length tests) on 4 box
    grasps, the default 2 ms step against a 1 ms step (the baseline), alternately."""
    grasps = [SimGrasp.from_ranked(g) for g in p.feasible[:4]]  # type: ignore[attr-defined]
    times: dict[str, list[float]] = {"default (2 ms)": [], "baseline (1 ms)": []}
    configs = {"default (2 ms)": SimSettings(), "baseline (1 ms)": SimSettings(timestep=0.001)}
    for _ in range(rounds):
        for label, cfg in configs.items():
            for sg in grasps:
                t0 = time.process_time()
                run = GraspRunner(hand, poly, sg, MU, settings=cfg)  # type: ignore[arg-type]
                run.hold(0.045)
                for k in range(4):
                    run.lift(k, 0.045)
                times[label].append(time.process_time() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    print()
    print(f"CPU time per grasp, box x1.5, 45 g, 4 grasps x {rounds} rounds (median):")
    for k, v in med.items():
        print(f"  {k}: {v:.2f} s")
    print(f"  baseline / default: {med['baseline (1 ms)'] / med['default (2 ms)']:.2f}")


if __name__ == "__main__":
    main()
