"""The ``handgrasp gait`` subcommand: plan a finger gait with the palm fixed.

Kept out of :mod:`handgrasp.cli` so that the parser stays light: the planning
stack is imported only when a gait is planned.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TextIO

from handgrasp.cli_types import positive_float, positive_int

if TYPE_CHECKING:
    from handgrasp.gait import Gait
    from handgrasp.polyhedron import Polyhedron

__all__ = ["add_gait_arguments", "print_gait", "run_gait"]

_DEFAULT_MAX_STEPS = 12  # handgrasp.gait.DEFAULT_MAX_STEPS (a test keeps them equal)
_DEFAULT_BUDGET_S = 30.0  # handgrasp.gait.DEFAULT_TIME_BUDGET_S


def add_gait_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``handgrasp gait`` after MESH, --scale and --mu."""
    from handgrasp.plan_command import add_start_arguments

    add_start_arguments(p, "start from an initial grasp the hand holds")
    p.add_argument(
        "--goal",
        required=True,
        help="cycle, cycle:K (K fingers lifted and placed again), free-face:F "
        "(no contact left on face F) or relocate:FINGER:F (FINGER ends on face F)",
    )
    p.add_argument(
        "--max-steps",
        type=positive_int("--max-steps"),
        default=_DEFAULT_MAX_STEPS,
        metavar="N",
        help=f"largest number of moves (default {_DEFAULT_MAX_STEPS})",
    )
    p.add_argument(
        "--time-budget",
        type=positive_float("--time-budget", "expected a positive number of seconds"),
        default=_DEFAULT_BUDGET_S,
        metavar="S",
        help=f"seconds for the search (default {_DEFAULT_BUDGET_S:g})",
    )
    p.add_argument(
        "--mass",
        type=positive_float("--mass"),
        default=None,
        help="object mass [kg] every state must carry with the joints' torque limits "
        "(default: not required; each state's capacity is reported)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run_gait(
    args: argparse.Namespace,
    load_object: Callable[[str, float], Polyhedron],
    parse_vectors: Callable[[str, int | None, str], Any],
) -> int:
    """Run ``handgrasp gait``; return the exit code (0, also when the goal is not reached).

    Output files are checked before any work and written atomically at the end.
    """
    import numpy as np

    from handgrasp.gait import Goal, plan_gait
    from handgrasp.plan_command import start_command, write_outputs

    json_out, html_out, poly, hand, contacts, bar = start_command(
        args, load_object, parse_vectors, "gait"
    )
    try:
        goal = Goal.parse(args.goal, hand.roles, poly.n_faces)
        gait = plan_gait(
            poly,
            hand,
            args.mu,
            contacts,
            goal=goal,
            max_steps=args.max_steps,
            rng=np.random.default_rng(args.seed),
            time_budget=args.time_budget,
            progress=None if bar is None else bar.stage,
            mass=args.mass,
        )
    finally:
        if bar is not None:
            bar.close()
    doc = gait.to_json()
    texts: list[tuple[Any, str]] = []
    if json_out is not None:
        import json

        texts.append((json_out, json.dumps(doc, indent=2, allow_nan=False) + "\n"))
    if html_out is not None:
        html = _render_html(doc, poly, hand)
        if html is None:
            print("HTML report skipped: handgrasp.gait_report is not available", file=sys.stderr)
        else:
            texts.append((html_out, html))
    write_outputs(texts, lambda out: print_gait(gait, out))
    return 0


def _render_html(doc: dict[str, Any], poly: Polyhedron, hand: Any) -> str | None:
    try:
        from handgrasp.gait_report import render_gait_html
    except ImportError:
        return None
    return str(render_gait_html(doc, poly, hand=hand))


def _touching(state: Any) -> str:
    return " ".join(f"{t.finger[0].upper()}@{t.face}" for t in state.touches)


def print_gait(gait: Gait, out: TextIO) -> None:
    """The states and moves as a table (degrees and millimetres), with the note."""
    desc = gait.polyhedron.describe()
    alpha = math.degrees(math.atan(gait.mu))
    print(
        f"object {desc['source']} (scale {desc['scale']:g}, {desc['n_faces']} faces), "
        f"hand {gait.hand.name}, mu {gait.mu:g} (cone half-angle {alpha:.1f} deg), "
        f"goal {gait.goal.text()}",
        file=out,
    )
    if gait.states:
        palm = gait.states[0].q[:3]
        print(
            f"palm fixed at ({palm[0]: .4f}, {palm[1]: .4f}, {palm[2]: .4f}) m; "
            "fingers as F@face (T thumb, I index, M middle, R ring)",
            file=out,
        )
        print(
            f"{'step':>4} {'move':<14} {'touching':<22} {'margin':>7} {'lift':<18} "
            f"{'waypts':>6} {'clear':>6} {'carries':>7}",
            file=out,
        )
        print(
            f"{'':>4} {'':<14} {'':<22} {'[deg]':>7} {'':<18} {'':>6} {'[mm]':>6} {'[kg]':>7}",
            file=out,
        )
        s0 = gait.states[0]
        print(
            f"{0:>4} {'start (held)':<14} {_touching(s0):<22} {math.degrees(s0.margin):>7.1f} "
            f"{','.join(s0.lift) or '-':<18} {'':>6} {'':>6} {s0.capacity_kg:>7.3f}",
            file=out,
        )
        for m in gait.moves:
            s = gait.states[m.end]
            print(
                f"{m.end:>4} {m.action + ' ' + m.finger:<14} {_touching(s):<22} "
                f"{math.degrees(s.margin):>7.1f} {','.join(s.lift) or '-':<18} "
                f"{len(m.waypoints):>6} {m.min_distance * 1e3:>6.1f} {s.capacity_kg:>7.3f}",
                file=out,
            )
    print(f"{'reached' if gait.reached else 'not reached'}: {gait.note}", file=out)
    if gait.states:
        weakest = min(s.capacity_kg for s in gait.states)
        asked = f" (asked: {gait.mass:g} kg)" if gait.mass is not None else ""
        print(
            f"load: every state carries {weakest:.3f} kg with the joints' torque limits "
            f"(worst of six gravity directions){asked}",
            file=out,
        )
    t = gait.timings
    c = gait.counts
    stages = ", ".join(f"{k} {v:.2f} s" for k, v in t.items() if k != "total")
    print(
        "time: "
        + (f"{stages}; " if stages else "")
        + f"total {t.get('total', 0.0):.2f} s; "
        + ", ".join(f"{v} {k}" for k, v in c.items()),
        file=out,
    )
