"""The ``handgrasp simulate`` subcommand: MuJoCo hold and lift tests of a saved plan.

``handgrasp simulate PLAN.json [--mass M] [--top K] [--json OUT] [--html OUT]
[--video OUT.mp4]`` reads a ``handgrasp.plan/1`` document, rebuilds the object and the
hand it names, and runs :func:`handgrasp.simulate.simulate` on its reached grasps.
"""

from __future__ import annotations

import argparse
import html
import json
import math
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from handgrasp.cli_types import positive_float, positive_int
from handgrasp.exceptions import InvalidArgumentError

if TYPE_CHECKING:
    from handgrasp.polyhedron import Polyhedron
    from handgrasp.simulate import SimReport

__all__ = [
    "add_sim_arguments",
    "load_plan_document",
    "print_sim",
    "render_capacity_section",
    "render_sim_html",
    "render_sim_table",
    "run_simulate",
]


def add_sim_arguments(p: argparse.ArgumentParser) -> None:
    """PLAN, --mass, --top and --video of ``handgrasp simulate``."""
    p.add_argument(
        "plan",
        metavar="PLAN_OR_GAIT",
        help="a plan (or gait) JSON written by handgrasp plan --json",
    )
    p.add_argument(
        "--mass",
        type=positive_float("--mass"),
        default=None,
        help="object mass [kg] (default: mesh volume x 500 kg/m^3)",
    )
    p.add_argument(
        "--top", type=positive_int("--top"), default=None, help="simulate the first K grasps"
    )
    p.add_argument("--video", metavar="OUT.mp4", help="render the first grasp's tests to OUT.mp4")


def load_plan_document(
    path: str, load_object: Callable[[str, float], Polyhedron]
) -> tuple[dict[str, Any], Polyhedron, Any]:
    """Read a plan JSON; return (document, polyhedron, hand).

    Raises
    ------
    InvalidArgumentError
        Missing or unreadable file, not JSON, not a ``handgrasp.plan/1`` document.
    HandGraspError
        The object or hand it names cannot be loaded.
    """
    from handgrasp.hands import load_hand

    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidArgumentError(
            "PLAN", path, f"a readable plan JSON file ({exc.strerror})"
        ) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidArgumentError(
            "PLAN", path, f"a JSON document (line {exc.lineno}: {exc.msg})"
        ) from None
    schema = doc.get("schema") if isinstance(doc, dict) else None
    if schema not in ("handgrasp.plan/1", "handgrasp.gait/1"):
        raise InvalidArgumentError(
            "PLAN", path, f"a handgrasp.plan/1 or gait/1 document (its schema is {schema!r})"
        )
    try:
        obj = doc["object"]
        source, scale = str(obj["source"]), float(obj["scale"])
        hand_name = str(doc["hand"]["name"])
        mu = float(doc["mu"])
        ranking = doc["ranking"] if schema == "handgrasp.plan/1" else doc["states"]
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidArgumentError(
            "PLAN", path, f"a complete plan document (missing {exc})"
        ) from None
    if not isinstance(ranking, list) or not math.isfinite(mu) or mu <= 0:
        raise InvalidArgumentError("PLAN", path, "a document with a ranking/states list, mu > 0")
    name = source.removeprefix("builtin:")
    poly = load_object(name, scale)
    return doc, poly, load_hand(hand_name)


def run_simulate(args: argparse.Namespace, load_object: Callable[[str, float], Polyhedron]) -> int:
    """Run ``handgrasp simulate``; return the exit code (0; bad input raises)."""
    from handgrasp._io import atomic_write_text, check_output_path
    from handgrasp.simulate import simulate_document

    outs = {}
    for option in ("json", "html", "video"):
        value = getattr(args, option, None)
        if value:
            outs[option] = check_output_path(value, force=args.force)
    resolved = [p.resolve() for p in outs.values()]
    if len(set(resolved)) != len(resolved):
        raise InvalidArgumentError("--json/--html/--video", "", "different paths")
    doc, poly, hand = load_plan_document(args.plan, load_object)
    video_note = _video_backend() if "video" in outs else ""
    report = simulate_document(doc, poly, hand, mass=args.mass, top=args.top)
    texts: list[tuple[Any, str]] = []
    if "json" in outs:
        texts.append((outs["json"], json.dumps(report.to_json(), indent=2, allow_nan=False) + "\n"))
    if "html" in outs:
        texts.append((outs["html"], render_sim_html(report)))
    for path, text in texts:
        atomic_write_text(path, text)
    wrote = [p for p, _ in texts]
    if "video" in outs:
        if video_note:
            print(f"video skipped: {video_note}", file=sys.stderr)
        elif not report.grasps:  # a gait, or a plan without reached grasps
            print("video skipped: no reached grasp to show", file=sys.stderr)
        else:
            from handgrasp.simulate import record_video

            record_video(doc, poly, hand, report, outs["video"])
            wrote.append(outs["video"])
    print_sim(report, sys.stdout)
    for path in wrote:
        print(f"wrote {path}")
    return 0


def _video_backend() -> str:
    """'' when MuJoCo can render offscreen and write MP4, else why not (one line)."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return "writing MP4 needs imageio and imageio-ffmpeg (pip install 'handgrasp[video]')"
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco

        m = mujoco.MjModel.from_xml_string(
            '<mujoco><worldbody><geom size="0.1"/></worldbody></mujoco>'
        )
        renderer = mujoco.Renderer(m, 16, 16)
        renderer.close()
    except Exception as exc:  # any GL failure: say it in one line
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return (
            f"no OpenGL backend for MuJoCo's offscreen renderer (MUJOCO_GL="
            f"{os.environ.get('MUJOCO_GL')}; try egl or osmesa): {first}"
        )
    return ""


def _fmt_test(ok: bool, mm: float, deg: float) -> str:
    return f"{'ok  ' if ok else 'FAIL'} {mm:6.1f} {deg:5.1f}"


def print_sim(report: SimReport, out: TextIO) -> None:
    """The simulation results as a table."""
    s = report.settings
    count = len(report.states) or len(report.grasps)
    what = ("gait state" if report.states else "grasp") + ("" if count == 1 else "s")
    print(
        f"simulated {count} {what} of {report.source}, "
        f"mass {report.mass_kg:.3f} kg, "
        f"mu {report.mu:g}; drift thresholds {s.drift_mm:g} mm, {s.drift_deg:g} deg",
        file=out,
    )
    if report.states:
        print(f"{'state':>5} {'cap kg':>6}  {'hold':<4} {'mm':>6} {'deg':>5}", file=out)
        for st in report.states:
            h = st.hold
            print(
                f"{st.index:>5} {st.capacity_kg:>6.3f}  {_fmt_test(h.ok, h.drift_mm, h.drift_deg)}",
                file=out,
            )
        print(
            f"states held: {sum(st.hold.ok for st in report.states)}/{len(report.states)}", file=out
        )
        return
    if not report.grasps:
        print("no reached grasp to simulate", file=out)
        return
    print(
        f"{'rank':>4} {'cap kg':>6}  {'hold':<4} {'mm':>6} {'deg':>5}   "
        "lifts: contact finger (promised *) cap kg -> result mm",
        file=out,
    )
    for g in report.grasps:
        lifts = "  ".join(
            f"P{c + 1} {f}{'*' if p else ''} {cap:.3f}->{'ok' if r.ok else 'FAIL'} {r.drift_mm:.1f}"
            for c, f, p, cap, r in g.lifts
        )
        print(
            f"{g.rank:>4} {g.capacity_kg:>6.3f}  "
            f"{_fmt_test(g.hold.ok, g.hold.drift_mm, g.hold.drift_deg)}   {lifts}",
            file=out,
        )
    held = sum(g.hold.ok for g in report.grasps)
    promised = [r for g in report.grasps for _c, _f, p, _cap, r in g.lifts if p]
    kept = sum(r.ok for r in promised)
    print(
        f"holds: {held}/{len(report.grasps)}; promised lifts kept: {kept}/{len(promised)}",
        file=out,
    )
    t = report.timings
    print("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in t.items()), file=out)


def render_sim_html(report: SimReport) -> str:
    """A self-contained HTML page with the simulation table."""
    return (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>handgrasp simulate</title>"
        "<style>body{font-family:sans-serif}td,th{border:1px solid #ccc;padding:4px}"
        ".ok{color:#060}.fail{color:#b00}</style></head><body>"
        + render_sim_table(report)
        + "</body></html>\n"
    )


def render_capacity_section(capacity: Mapping[str, Any]) -> str:
    """The plan report's load-capacity paragraph (the ranking table has the numbers)."""
    return (
        "<section id='capacity'><h2>Load capacity</h2>"
        f"<p>Object mass {float(capacity['mass_kg']):.3f} kg "
        f"({html.escape(str(capacity['mass_source']))}); ranked by "
        f"{html.escape(str(capacity['rank_by']))}. {html.escape(str(capacity['note']))}</p>"
        "<p>capacity_kg: the torque-limited load capacity of the four fingers (worst of the "
        "six gravity directions, a lower bound); capacity_lift<i>l</i>_kg: of the three "
        "fingers left when contact <i>l</i> lifts; gait_capacity_kg: the worst promised "
        "lift.</p></section>"
    )


def render_sim_table(report: SimReport) -> str:
    """The simulation results as an HTML section (heading, summary, table)."""
    doc = report.to_json()
    rows = []
    for g in doc["grasps"]:
        hold = g["hold"]
        cells = [
            str(g["rank"]),
            f"{g['capacity_kg']:.3f}",
            _cell(hold),
        ]
        for lift in g["lifts"]:
            mark = " (promised)" if lift["promised"] else ""
            cells.append(
                f"P{lift['contact'] + 1} {html.escape(lift['finger'])}{mark}<br>"
                f"{lift['capacity_kg']:.3f} kg: {_cell(lift)}"
            )
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    th = doc["thresholds"]
    return (
        "<section id='simulation'><h2>MuJoCo hold and lift tests</h2>"
        f"<p>{html.escape(doc['source'])}, mass "
        f"{doc['mass_kg']:.3f} kg, mu {doc['mu']:g}; drift thresholds {th['drift_mm']:g} mm, "
        f"{th['drift_deg']:g} deg. Capacities are the analytic torque-limited ones.</p>"
        "<table><tr><th>rank</th><th>capacity [kg]</th><th>hold</th>"
        "<th colspan='4'>lifts</th></tr>" + "".join(rows) + "</table></section>"
    )


def _cell(test: Mapping[str, Any]) -> str:
    cls = "ok" if test["ok"] else "fail"
    word = "holds" if test["ok"] else "fails"
    return (
        f"<span class='{cls}'>{word}</span> {test['drift_mm']:.1f} mm, {test['drift_deg']:.1f} deg"
    )
