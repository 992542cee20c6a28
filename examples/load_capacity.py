"""How heavy an object does the hand hold, and while a finger lifts? Analysis and MuJoCo.

Plans grasps on the box scaled to 12 x 9 x 7.5 cm, ranks them by the torque-limited load
capacity of their worst promised lift, prints the capacities of the best grasp, and
checks them in MuJoCo: the hold and each lift at half and at twice the analytic value.
"""

import numpy as np

import handgrasp as hg
from handgrasp.capacity import annotate_capacity, capacity_note
from handgrasp.simulate import GraspRunner, SimGrasp


def main() -> None:
    box = hg.Polyhedron.from_trimesh(hg.objects.get("box").mesh, scale=1.5, source="builtin:box")
    hand = hg.load_hand("allegro_right")
    result = hg.plan(box, hand, 0.36, top=4, rng=np.random.default_rng(0), workers=1)
    ranked = annotate_capacity(result, 0.1, rank_by_capacity=True)
    print(capacity_note(ranked, 0.1))
    best = ranked.feasible[0]
    roles = {v: k for k, v in best.ik.assignment.items()}
    print(f"best grasp (rank {best.rank}): four fingers carry {best.quality['capacity_kg']:.3f} kg")
    run = GraspRunner(hand, box, SimGrasp.from_ranked(best), 0.36)
    for k in range(4):
        cap = best.quality[f"capacity_lift{k}_kg"]
        promised = "promised" if k in best.lift else "not promised"
        line = f"  lift P{k + 1} ({roles[k]}, {promised}): three fingers carry {cap:.3f} kg"
        if cap > 0.005:
            half, twice = run.lift(k, 0.5 * cap), run.lift(k, 2.0 * cap)
            line += (
                f"; MuJoCo at half: {'holds' if half.ok else 'drops'} ({half.drift_mm:.1f} mm),"
                f" at twice: {'holds' if twice.ok else 'drops'} ({twice.drift_mm:.0f} mm)"
            )
        print(line)


if __name__ == "__main__":
    main()
