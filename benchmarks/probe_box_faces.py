"""Which box faces the Allegro hand holds at once: the evidence behind free-face on the box.

    python benchmarks/probe_box_faces.py [--scales 0.5,1,1.5,2] [--tries 150] [--seed 0]
                                          [--gaits]

A gait that clears face F of a box (``goal=free-face:F``) must, at some state,
hold the box without F. With mu < 0.5 every force-closure grasp of a box has
contacts on two opposite faces (on three mutually perpendicular faces the
normal forces would need N_x <= mu (N_y + N_z) for every axis, whose sum gives
sum N <= 2 mu sum N). Every held start the planner finds has the thumb on one
face A and two fingers on the opposite face B. Clearing A or B then needs a
contact on a third face; the first state that has one is a place move, so the
hand holds at once two contacts on A and B and one on a third face X, each
with its finger's pad inside the cone and nothing inside the object. This
script asks the hand's own IK (the feasibility test every gait state passes)
to hold such triples.

For each scale of the built-in ``box``, ``--tries`` triples are sampled: a
point on face A, a point on the opposite face B within 0.3 rad of opposing
it (a thumb-finger opposition), and a point on a third face X (force closure
not required: the sub-grasp of a held four-finger state need not be). Every
assignment of the thumb and two fingers to the three points (18) is fitted
with the hand's postures, and the 4 best are solved with the Pinocchio IK (4
starts each, the fourth finger free). As a control in the same run, the same
number of opposed triples (the third point on B as well, the grasps the
planner holds) is solved the same way. A local IK that fails is no proof of
infeasibility; the counts are the measured evidence.

``--gaits`` also runs the planner end to end at each scale: ``plan_gait`` with
``free-face:F`` for each face the auto start touches (10 s budget each), and
prints whether it was reached and the note.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time

import numpy as np

from handgrasp import load_hand, objects
from handgrasp.ik.pinocchio_backend import (
    GraspTargets,
    PinocchioHandModel,
    solve_pinocchio,
    warm_starts,
)
from handgrasp.ik.tolerances import IKTolerances
from handgrasp.polyhedron import Polyhedron

MU = 0.36
OPPOSED_RAD = 0.3
FITTED = 4
STARTS = 4


def _box(scale: float) -> Polyhedron:
    base = objects.get("box")
    return Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)


def _opposite(poly: Polyhedron) -> dict[int, int]:
    n = poly.face_arrays.normals
    return {f: int(np.argmin(n @ n[f])) for f in range(poly.n_faces)}


def _point(poly: Polyhedron, face: int, rng: np.random.Generator) -> np.ndarray:
    mesh = poly.mesh
    tri = np.flatnonzero(poly.triangle_faces == face)
    corners = np.asarray(mesh.vertices)[np.asarray(mesh.faces)[rng.choice(tri)]]
    return rng.dirichlet(np.ones(3)) @ corners


def _triples(poly: Polyhedron, count: int, third: bool, rng: np.random.Generator):
    """``count`` sampled (points, normals, faces): A, opposite B, then X (a third face or B)."""
    opp = _opposite(poly)
    normals = poly.face_arrays.normals
    out = []
    while len(out) < count:
        a = int(rng.integers(poly.n_faces))
        b = opp[a]
        pa, pb = _point(poly, a, rng), _point(poly, b, rng)
        d = (pb - pa) / np.linalg.norm(pb - pa)
        if float(d @ -normals[a]) < np.cos(OPPOSED_RAD):
            continue
        x = int(rng.choice([f for f in range(poly.n_faces) if f not in (a, b)])) if third else b
        px = _point(poly, x, rng)
        faces = (a, b, x)
        out.append((np.array([pa, pb, px]), normals[list(faces)], faces))
    return out


def _held(hand, pm, poly, pts, nrm, rng) -> bool:
    """Whether the IK holds the three points with some thumb-and-two-fingers assignment."""
    fingers = [r for r in hand.roles if r != "thumb"]
    fits = []
    for thumb in range(3):
        others = [k for k in range(3) if k != thumb]
        for a, b in itertools.permutations(fingers, 2):
            targets = GraspTargets.build(
                hand, pts, nrm, MU, {"thumb": thumb, a: others[0], b: others[1]}
            )
            fits.append((warm_starts(pm, targets, rng, len(hand.postures))[0][0], targets))
    fits.sort(key=lambda f: f[0])
    for _fit, targets in fits[:FITTED]:
        res = solve_pinocchio(
            hand,
            targets,
            obstacle=poly.mesh,
            tolerances=IKTolerances(),
            rng=rng,
            max_starts=STARTS,
        )
        if res.feasible:
            return True
    return False


def probe(scales: list[float], tries: int, seed: int) -> None:
    hand = load_hand("allegro_right")
    pm = PinocchioHandModel.for_hand(hand)
    print(
        f"box, mu={MU}: triples the IK holds ({FITTED} best-fitting of 18 assignments, "
        f"{STARTS} starts each)"
    )
    print(f"{'scale':>6} {'two faces (control)':>20} {'three faces':>12} {'time':>7}")
    for scale in scales:
        poly = _box(scale)
        rng = np.random.default_rng(seed)
        t0 = time.perf_counter()
        counts = []
        for third in (False, True):
            held = sum(
                _held(hand, pm, poly, p, n, rng) for p, n, _f in _triples(poly, tries, third, rng)
            )
            counts.append(held)
        print(
            f"{scale:>6g} {f'{counts[0]}/{tries}':>20} {f'{counts[1]}/{tries}':>12} "
            f"{time.perf_counter() - t0:6.1f}s"
        )


def gaits(scales: list[float], seed: int) -> None:
    from handgrasp.gait import plan_gait

    hand = load_hand("allegro_right")
    print("\nplan_gait free-face:F from the auto start, each face the start touches (10 s each)")
    for scale in scales:
        poly = _box(scale)
        start = plan_gait(poly, hand, MU, goal="cycle:1", rng=np.random.default_rng(seed))
        if not start.states:
            print(f"x{scale:g}: no start ({start.note})")
            continue
        first = start.states[0]
        touched = sorted({t.face for t in first.touches})
        for face in touched:
            out = plan_gait(
                poly, hand, MU, np.array([t.point for t in first.touches]),
                faces=[t.face for t in first.touches], goal=f"free-face:{face}",
                rng=np.random.default_rng(seed), time_budget=10.0,
            )  # fmt: skip
            who = ",".join(t.finger for t in first.touches if t.face == face)
            print(f"x{scale:g} face {face} ({who}): reached={out.reached}; {out.note}")


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scales", default="0.5,1,1.5,2")
    parser.add_argument("--tries", type=int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gaits", action="store_true")
    args = parser.parse_args()
    scales = [float(s) for s in args.scales.split(",")]
    probe(scales, args.tries, args.seed)
    if args.gaits:
        gaits(scales, args.seed)


if __name__ == "__main__":
    sys.exit(main())
