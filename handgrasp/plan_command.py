"""The ``handgrasp plan`` and ``handgrasp demo`` subcommands.

Kept out of :mod:`handgrasp.cli` so that the parser stays light: the planning
stack (Pinocchio, coal, shapely) is imported only when a plan runs.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any, NamedTuple, TextIO

from handgrasp.cli_types import non_negative_int
from handgrasp.cli_types import positive_float as _positive_float
from handgrasp.cli_types import positive_int as _positive_int

if TYPE_CHECKING:
    from handgrasp.hands import Hand
    from handgrasp.polyhedron import Polyhedron
    from handgrasp.ranking import Plan

__all__ = [
    "DEMO_OBJECT",
    "DEMO_SCALE",
    "CommandStart",
    "ProgressBar",
    "add_plan_arguments",
    "add_start_arguments",
    "run_demo",
    "run_plan",
]

#: The demo object and its scale: an 12 x 9 x 7.5 cm box, which the Allegro
#: hand (fingertips 24 mm wide, about 30 mm apart) grasps with thumb opposition.
DEMO_OBJECT = "box"
DEMO_SCALE = 1.5
DEMO_TOP = 8

_ROLE_LETTER = {"thumb": "T", "index": "I", "middle": "M", "ring": "R"}


#: The default of --top, as in :data:`handgrasp.ranking.DEFAULT_TOP` (a test keeps
#: them equal; the parser must not import the planning stack).
DEFAULT_TOP = 32


def add_start_arguments(p: argparse.ArgumentParser, auto_help: str) -> None:
    """``--contacts`` | ``--auto``, ``--seed`` and ``--hand`` (``plan`` and ``gait``)."""
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument("--contacts", help="initial grasp 'x,y,z;x,y,z;x,y,z' [m]")
    group.add_argument("--auto", action="store_true", help=auto_help)
    p.add_argument(
        "--seed",
        type=non_negative_int("--seed"),
        default=0,
        help="seed of all randomness, an integer >= 0 (default 0)",
    )
    p.add_argument("--hand", default="allegro_right", help="hand name or hand.toml path")


def add_plan_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``handgrasp plan`` after MESH, --scale and --mu."""
    add_start_arguments(p, "find an initial grasp suited to the hand")
    p.add_argument(
        "--top",
        type=_positive_int("--top"),
        default=DEFAULT_TOP,
        help=f"grasps in the ranking, each verified by IK (default {DEFAULT_TOP})",
    )
    p.add_argument("--backend", choices=["pinocchio", "mink"], default="pinocchio")
    p.add_argument(
        "--workers",
        type=_positive_int("--workers"),
        default=None,
        help="IK processes (default min(2, CPU count); results do not depend on it)",
    )
    p.add_argument(
        "--time-budget",
        type=_positive_float("--time-budget", "expected a positive number of seconds"),
        default=None,
        metavar="S",
        help="seconds for the whole search; no stage starts after them (default: no limit)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_capacity_arguments(p)


def add_capacity_arguments(p: argparse.ArgumentParser) -> None:
    """--mass, --rank-by and --simulate of ``handgrasp plan`` (load capacity, MuJoCo)."""
    p.add_argument(
        "--mass",
        type=_positive_float("--mass"),
        default=None,
        help="object mass [kg] the grasps must carry (default: mesh volume x 500 kg/m^3)",
    )
    p.add_argument(
        "--rank-by",
        choices=["quality", "capacity"],
        default="quality",
        help="order reached grasps by quality (default) or by torque-limited load capacity",
    )
    p.add_argument(
        "--simulate",
        action="store_true",
        help="MuJoCo hold and lift tests of the reached grasps (about 0.5 s per grasp)",
    )


class ProgressBar:
    """A one-line progress bar on a terminal, shown only after ``delay`` seconds.

    Call it as ``bar(done, total)`` (the IK), or pass :meth:`stage` as the
    planner's ``stage_progress``: the line then names the stage running
    (``total`` 0 shows a count without a bar).
    """

    def __init__(self, stream: TextIO, label: str, *, delay: float = 1.0, width: int = 30):
        self.stream = stream
        self.label = label
        self.delay = delay
        self.width = width
        self.start = time.perf_counter()
        self.shown = False
        self._last = 0

    @staticmethod
    def wanted(stream: TextIO, quiet: bool) -> bool:
        """True unless ``quiet`` or the stream is not a terminal."""
        isatty = getattr(stream, "isatty", None)
        return not quiet and bool(isatty and isatty())

    def __call__(self, done: int, total: int) -> None:
        self._draw(self.label, done, total)

    def stage(self, stage: str, done: int, total: int) -> None:
        """Progress of a planning stage (``handgrasp.planning.plan``'s ``stage_progress``)."""
        self._draw(stage, done, total)

    def _draw(self, label: str, done: int, total: int) -> None:
        elapsed = time.perf_counter() - self.start
        if elapsed < self.delay and (done < total or not self.shown):
            return
        if total > 0:
            filled = int(self.width * done / max(total, 1))
            bar = "[" + "#" * filled + "-" * (self.width - filled) + f"] {done}/{total}"
        else:
            bar = f"{done}"
        text = f"{label} {bar} {elapsed:5.1f} s"
        pad = " " * max(0, self._last - len(text))
        self.stream.write(f"\r{text}{pad}")
        self.stream.flush()
        self._last = len(text)
        self.shown = True

    def close(self) -> None:
        """End the line if anything was drawn."""
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


class CommandStart(NamedTuple):
    """What ``plan`` and ``gait`` read from their common arguments, checked once."""

    #: The checked ``--json`` and ``--html`` paths (None when not asked).
    json_out: Any
    html_out: Any
    polyhedron: Polyhedron
    hand: Hand
    #: The ``--contacts`` points (3, 3), or None with ``--auto``.
    contacts: Any
    #: A progress bar on a terminal (None when quiet or piped).
    bar: ProgressBar | None


def start_command(
    args: argparse.Namespace,
    load_object: Callable[[str, float], Polyhedron],
    parse_vectors: Callable[[str, int | None, str], Any],
    label: str,
) -> CommandStart:
    """The output paths (checked before any work), the object, the hand, the contacts."""
    from handgrasp._io import check_output_paths
    from handgrasp.hands import load_hand

    outs = check_output_paths({"--json": args.json, "--html": args.html}, force=args.force)
    poly = load_object(args.mesh, args.scale)
    hand = load_hand(args.hand)
    contacts = None if args.auto else parse_vectors(args.contacts, 3, "--contacts")
    bar = ProgressBar(sys.stderr, label) if ProgressBar.wanted(sys.stderr, args.quiet) else None
    return CommandStart(outs.get("--json"), outs.get("--html"), poly, hand, contacts, bar)


def write_outputs(texts: list[tuple[Any, str]], print_result: Callable[[TextIO], None]) -> None:
    """Write every output file, then print the result and the files written.

    Files first: a closed stdout (``| head``) must not cost the user their outputs.
    """
    from handgrasp._io import write_all

    write_all(texts)
    print_result(sys.stdout)
    for path, _text in texts:
        print(f"wrote {path}")


def run_plan(
    args: argparse.Namespace,
    load_object: Callable[[str, float], Polyhedron],
    parse_vectors: Callable[[str, int | None, str], Any],
) -> int:
    """Run ``handgrasp plan``; return the exit code (0; bad input raises).

    Output files are checked before any work, rendered completely in memory
    and written atomically only when everything succeeded.

    Raises
    ------
    HandGraspError
        Bad input: unknown hand, bad hand TOML, unreadable mesh, contacts that
        are not force closure, unwritable output paths.
    """
    import numpy as np

    from handgrasp.planning import plan

    json_out, html_out, poly, hand, contacts, bar = start_command(
        args, load_object, parse_vectors, "IK"
    )
    try:
        result = plan(
            poly,
            hand,
            args.mu,
            contacts,
            top=args.top,
            rng=np.random.default_rng(args.seed),
            backend=args.backend,
            workers=args.workers,
            time_budget=getattr(args, "time_budget", None),
            stage_progress=None if bar is None else bar.stage,
        )
    finally:
        if bar is not None:
            bar.close()
    result, extra, sim = capacity_and_simulation(result, args)
    doc = result.to_json()
    doc.update(extra)
    texts: list[tuple[Any, str]] = []
    if json_out is not None:
        import json

        texts.append((json_out, json.dumps(doc, indent=2, allow_nan=False) + "\n"))
    if html_out is not None:
        html = _render_html(doc, poly, hand)
        if html is not None:
            from handgrasp.sim_command import render_capacity_section, render_sim_table

            more = render_capacity_section(extra["capacity"])
            if sim is not None:
                more += render_sim_table(sim)
            html = html.replace("</body>", more + "</body>", 1)
        if html is None:
            print("HTML report skipped: handgrasp.report is not available", file=sys.stderr)
        else:
            texts.append((html_out, html))
    write_outputs(
        texts, lambda out: print_plan(result, out, sim=sim, capacity_note=extra["capacity"]["note"])
    )
    return 0


def capacity_and_simulation(result: Plan, args: argparse.Namespace) -> tuple[Plan, dict, Any]:
    """Annotate the plan with load capacities (and simulate with --simulate).

    Returns the annotated plan, the extra plan-JSON keys (``capacity``, and
    ``simulation`` holding a ``handgrasp.sim/1`` document) and the sim report or None.
    """
    from handgrasp.capacity import DEFAULT_DENSITY, annotate_capacity, capacity_note, default_mass

    mass = getattr(args, "mass", None)
    rank_by = getattr(args, "rank_by", "quality")
    m = default_mass(result.polyhedron) if mass is None else float(mass)
    t0 = time.perf_counter()
    result = annotate_capacity(result, m, rank_by_capacity=rank_by == "capacity")
    note = capacity_note(result, m)
    timings = {**result.timings, "capacity": time.perf_counter() - t0}
    extra: dict[str, Any] = {
        "capacity": {
            "mass_kg": m,
            "mass_source": "given" if mass is not None else f"{DEFAULT_DENSITY:g} kg/m^3 x volume",
            "rank_by": rank_by,
            "note": note,
        }
    }
    sim = None
    if getattr(args, "simulate", False):
        from handgrasp.simulate import simulate

        t0 = time.perf_counter()
        sim = simulate(result, mass=m)
        extra["simulation"] = sim.to_json()
        timings["simulate"] = time.perf_counter() - t0
    return replace(result, timings=timings), extra, sim


def _render_html(doc: dict[str, Any], poly: Polyhedron, hand: Any) -> str | None:
    try:
        from handgrasp.report import render_plan_html
    except ImportError:
        return None
    return render_plan_html(doc, poly, hand=hand)


def run_demo(
    args: argparse.Namespace,
    load_object: Callable[[str, float], Polyhedron],
    parse_vectors: Callable[[str, int | None, str], Any],
) -> int:
    """Run ``handgrasp demo``: plan on the demo object with the Allegro hand, write HTML."""
    from handgrasp import objects
    from handgrasp.ranking import default_workers

    print(
        f"demo: {DEMO_OBJECT} x{DEMO_SCALE:g} ({objects.describe(DEMO_OBJECT)}, scaled), "
        "Allegro right hand, mu 0.36, initial grasp found automatically"
    )
    ns = argparse.Namespace(
        mesh=DEMO_OBJECT,
        scale=DEMO_SCALE,
        mu=0.36,
        contacts=None,
        auto=True,
        seed=0,
        hand="allegro_right",
        top=DEMO_TOP,
        backend="pinocchio",
        workers=default_workers(),
        quiet=getattr(args, "quiet", False),
        time_budget=None,
        json=None,
        html=args.html,
        force=getattr(args, "force", False),
    )
    return run_plan(ns, load_object, parse_vectors)


def _eps(value: float | None) -> str:
    """An epsilon for the table: 4 decimals, "-" when not computed (unreached grasps)."""
    return "-" if value is None or not math.isfinite(value) else f"{value:.4f}"


def print_plan(result: Plan, out: TextIO, *, sim: Any = None, capacity_note: str = "") -> None:
    """The ranking as a table (degrees and millimetres), with the plan's note.

    Grasps annotated with load capacities (``capacity_kg`` in their quality) get the
    columns ``cap kg`` (four fingers) and ``gait kg`` (worst promised lift), marked
    ``!`` when below the mass; with ``sim`` (a :class:`~handgrasp.simulate.SimReport`)
    the column ``sim`` gives the hold test and the promised lifts kept.
    """
    sims = {g.rank: g for g in sim.grasps} if sim is not None else {}
    poly = result.polyhedron
    regions = result.regions
    alpha = math.degrees(math.atan(result.mu))
    desc = poly.describe()
    print(
        f"object {desc['source']} (scale {desc['scale']:g}, {desc['n_faces']} faces), "
        f"hand {result.hand.name}, mu {result.mu:g} (cone half-angle {alpha:.1f} deg)",
        file=out,
    )
    if regions is not None:
        for i, (p, f) in enumerate(
            zip(regions.contacts.points, regions.contacts.faces, strict=True)
        ):
            print(
                f"  P{i + 1} = ({p[0]: .4f}, {p[1]: .4f}, {p[2]: .4f}) m   face {int(f)}", file=out
            )
        source = {
            "held": "held by the hand with thumb and two fingers",
            "geometric": "from the object's geometry (no three-finger hold found)",
            "given": "as given (no three-finger hold found)",
            "hand-first": "from a four-finger configuration the hand reaches",
        }.get(result.initial_source, "")
        if source:
            print(f"  initial grasp {source}", file=out)
        print(f"  {len(regions.regions)} fourth-finger regions", file=out)
    n_ok = len(result.feasible)
    print(f"{n_ok}/{len(result.grasps)} candidates reachable by the hand", file=out)
    if result.grasps:
        head = (
            f"{'rank':>4} {'P4 face':>7} {'T I M R':>9} {'lift':<12} {'reach':<5} "
            f"{'quality':>7} {'epsilon':>7} {'eps lift':>8} {'FC marg':>7} {'pad max':>7} "
            f"{'tip err':>7}"
        )
        has_cap = any("capacity_kg" in g.quality for g in result.grasps)
        if has_cap:
            head += f" {'cap kg':>7} {'gait kg':>7}"
        if sims:
            head += f" {'sim':>9}"
        head += "  reason"
        print(head, file=out)
        print(
            f"{'':>4} {'':>7} {'(contact)':>9} {'':<12} {'':<5} {'':>7} {'(L1)':>7} "
            f"{'(min)':>8} {'[deg]':>7} {'[deg]':>7} {'[mm]':>7}",
            file=out,
        )
        for g in result.grasps:
            cand = result.candidates[g.candidate]
            a = g.ik.assignment
            assign = " ".join(str(a[r] + 1) for r in ("thumb", "index", "middle", "ring"))
            lift = ",".join(f"P{k + 1}" for k in g.lift) or "none"
            pads = [v for v in g.ik.pad_angle_deg.values() if math.isfinite(v)]
            margin = math.degrees(g.worst_lift_margin) if g.lift else float("nan")
            reason = g.ik.reasons[0] if g.ik.reasons else ""
            print(
                f"{g.rank:>4} {cand.face:>7} {assign:>9} {lift:<12} "
                f"{'yes' if g.feasible else 'no':<5} {g.quality['quality']:>7.3f} "
                f"{_eps(g.quality.get('epsilon')):>7} {_eps(g.quality.get('epsilon_lift_min')):>8} "
                f"{margin:>7.1f} {max(pads) if pads else float('nan'):>7.1f} "
                f"{g.ik.max_tip_error_mm:>7.2f}{_capacity_cells(g, has_cap)}"
                f"{_sim_cell(sims.get(g.rank), g.feasible, bool(sims))}  {reason}",
                file=out,
            )
    if result.note:
        print(f"note: {result.note}", file=out)
    if not any(g.feasible for g in result.grasps):
        # On curved and non-convex meshes the outcome depends strongly on the draws.
        print(
            "hint: a plan's random draws (initial grasps, palm placements, candidates) "
            "follow --seed; another seed may reach grasps where this one did not",
            file=out,
        )
    if capacity_note:
        print(f"load: {capacity_note}", file=out)
    if sim is not None:
        kept = [r.ok for g in sim.grasps for _c, _f, p, _cap, r in g.lifts if p]
        print(
            f"simulated (MuJoCo, {sim.mass_kg:.3f} kg): {sum(g.hold.ok for g in sim.grasps)}/"
            f"{len(sim.grasps)} hold, {sum(kept)}/{len(kept)} promised lifts kept",
            file=out,
        )
    t = result.timings
    print(
        "time: "
        + ", ".join(f"{k} {v:.2f} s" for k, v in t.items())
        + f"; total {sum(t.values()):.2f} s",
        file=out,
    )


def _capacity_cells(g: Any, has_cap: bool) -> str:
    if not has_cap:
        return ""
    q = g.quality
    if "capacity_kg" not in q:
        return f" {'':>7} {'':>7}"
    mass = q.get("mass_kg", 0.0)

    def cell(v: float) -> str:
        return f"{v:.3f}" + ("!" if v < mass else " ")

    return f" {cell(q['capacity_kg']):>7} {cell(q['gait_capacity_kg']):>7}"


def _sim_cell(s: Any, feasible: bool, shown: bool) -> str:
    if not shown:
        return ""
    if s is None:
        return f" {'-' if not feasible else '':>9}"
    promised = [r for _c, _f, p, _cap, r in s.lifts if p]
    text = f"{'H' if s.hold.ok else 'h!'} {sum(r.ok for r in promised)}/{len(promised)}"
    return f" {text:>9}"
