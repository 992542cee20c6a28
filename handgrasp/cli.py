"""The ``handgrasp`` command line.

Exit codes: 0 success, 2 bad input (one line on stderr, no traceback),
1 internal error. Heavy modules are imported inside the command that needs
them, so that ``handgrasp objects`` starts fast.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import traceback
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any

from handgrasp.cli_types import OneLineParser, non_negative_int, positive_float, positive_int
from handgrasp.exceptions import HandGraspError, InvalidArgumentError

if TYPE_CHECKING:
    import numpy as np

    from handgrasp.closure import ForceClosureResult
    from handgrasp.polyhedron import Polyhedron
    from handgrasp.regions import RegionSet
    from handgrasp.selection import Candidate

DEFAULT_MU = 0.36


# --------------------------------------------------------------------------- #
# Argument helpers.
# --------------------------------------------------------------------------- #


def parse_vectors(text: str, count: int | None, option: str) -> np.ndarray:
    """Parse ``"x,y,z;x,y,z;..."`` into an ``(n, 3)`` array.

    Raises:
        InvalidArgumentError: not ``count`` triples of numbers.
    """
    import numpy as np

    what = f"{count} points" if count else "points"
    valid = f"give {what} as 'x,y,z;x,y,z;...' in metres (semicolons between points)"
    rows = [r for r in text.replace("\n", ";").split(";") if r.strip()]
    try:
        values = [[float(v) for v in r.replace(" ", ",").split(",") if v.strip()] for r in rows]
    except ValueError:
        raise InvalidArgumentError(option, text, valid) from None
    if not values or any(len(v) != 3 for v in values):
        raise InvalidArgumentError(option, text, valid)
    if count is not None and len(values) != count:
        raise InvalidArgumentError(
            option, text, f"expected {count} points, got {len(values)}; {valid}"
        )
    arr = np.array(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InvalidArgumentError(option, text, "coordinates must be finite numbers")
    return arr


def load_object(spec: str, scale: float = 1.0, *, repair: bool = False) -> Polyhedron:
    """A built-in object by name, or a mesh file by path, scaled to metres.

    What loading did to the mesh (bodies merged, triangles dropped, repairs)
    and a warning for an implausible size are printed on stderr, one line each.
    """
    import warnings
    from pathlib import Path

    from handgrasp import objects
    from handgrasp.exceptions import UnknownObjectError
    from handgrasp.polyhedron import MeshScaleWarning, Polyhedron

    if spec not in objects.names() and not Path(spec).suffix and not Path(spec).exists():
        raise UnknownObjectError(spec, objects.names())
    _settle_heap()  # the modules imported so far (NumPy, trimesh, shapely) stay
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MeshScaleWarning)
        if spec in objects.names():
            base = objects.get(spec)
            if scale == 1.0:
                return base
            poly = Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)
        else:
            poly = Polyhedron.from_file(spec, scale=scale, repair=repair)
    _settle_heap()  # and so does the object, until the command ends
    for note in poly.notes:
        print(f"object: {note}", file=sys.stderr)
    for w in caught:
        if issubclass(w.category, MeshScaleWarning):
            print(f"warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return poly


def _loader(args: argparse.Namespace) -> Callable[[str, float], Polyhedron]:
    """``load_object`` with the command's ``--repair``, for the command modules."""
    repair = bool(getattr(args, "repair", False))

    def load(spec: str, scale: float = 1.0) -> Polyhedron:
        return load_object(spec, scale, repair=repair)

    return load


_mu = positive_float("mu", "mu must be a positive finite number")


def _add_mesh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "mesh", metavar="MESH", help="mesh file (STL, OBJ, PLY, OFF, GLB) or built-in object name"
    )
    p.add_argument(
        "--scale",
        type=positive_float("scale"),
        default=1.0,
        help="mesh units to metres (default 1)",
    )
    p.add_argument(
        "--repair",
        action="store_true",
        help="merge near-duplicate vertices, fill small holes, re-orient triangles",
    )


def _add_mu(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mu", type=_mu, default=DEFAULT_MU, help=f"friction coefficient (default {DEFAULT_MU})"
    )


def _add_output(p: argparse.ArgumentParser, *, html: bool = False) -> None:
    p.add_argument("--json", metavar="OUT", help="write the JSON report to OUT")
    if html:
        p.add_argument("--html", metavar="OUT", help="write the HTML report to OUT")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace output files even if handgrasp did not write them",
    )


# --------------------------------------------------------------------------- #
# Commands.
# --------------------------------------------------------------------------- #


def cmd_objects(args: argparse.Namespace) -> int:
    from handgrasp import objects

    width = max(len(n) for n in objects.names())
    for name in objects.names():
        print(f"{name:<{width}}  {objects.face_count(name):3d} faces  {objects.describe(name)}")
    return 0


def cmd_hands(args: argparse.Namespace) -> int:
    from handgrasp.hands import hand_names, load_hand

    names = hand_names()
    width = max(len(n) for n in names)
    for name in names:
        hand = load_hand(name)
        roles = ", ".join(f.role for f in hand.fingers)
        joints = len(hand.joint_names)
        print(f"{name:<{width}}  {joints:2d} joints  fingers: {roles}  {hand.description}")
    return 0


def cmd_ik(args: argparse.Namespace) -> int:
    from handgrasp.ik.command import run_ik

    return run_ik(args, _loader(args))


def initial_contacts(args: argparse.Namespace, poly: Polyhedron) -> Any:
    """The initial three contacts: ``--contacts`` (points, snapped later), or the
    best grasp ``--auto`` finds (an ``InitialGrasp``: its contacts keep their faces).

    Raises:
        InvalidArgumentError: neither or both given, or ``--contacts`` malformed.
        HandGraspError: ``--auto`` found no force-closure grasp.
    """
    import numpy as np

    from handgrasp.initial import find_initial_grasps

    if args.contacts is not None:
        return parse_vectors(args.contacts, 3, "--contacts")
    grasps = find_initial_grasps(poly, args.mu, np.random.default_rng(args.seed), count=1)
    if not grasps:
        raise HandGraspError(
            f"--auto found no three-contact force-closure grasp on {poly.source} with "
            f"mu = {args.mu:g}; give --contacts or a larger --mu"
        )
    return grasps[0]


def cmd_regions(args: argparse.Namespace) -> int:
    import numpy as np

    from handgrasp._io import check_output_paths, json_text, write_all
    from handgrasp.regions import contact_regions
    from handgrasp.selection import select_candidates

    outs = check_output_paths({"--json": args.json, "--html": args.html}, force=args.force)
    bar = None
    isatty = getattr(sys.stderr, "isatty", None)
    if isatty is not None and isatty():  # plan_command (the bar) only on a terminal
        from handgrasp.plan_command import ProgressBar

        bar = ProgressBar(sys.stderr, "regions")
    done = 0

    def stages(name: str) -> None:
        nonlocal done
        if bar is not None:
            bar.stage(name, done, 5)  # five stages, from loading to writing
        done += 1

    stages("loading the mesh")
    poly = load_object(args.mesh, args.scale, repair=args.repair)
    stages("initial grasp" if args.contacts is None else "initial contacts")
    contacts = initial_contacts(args, poly)
    stages("regions")
    found = getattr(contacts, "regions", None)
    if found is not None and args.tolerance is None and not args.paper_only:
        regions = found  # --auto computed them to choose its grasp
    else:
        regions = contact_regions(
            poly, contacts, args.mu, tolerance=args.tolerance, completion=not args.paper_only
        )
    stages("fourth-contact candidates")
    cands = (
        select_candidates(regions, args.candidates, rng=np.random.default_rng(args.seed))
        if regions.regions
        else []
    )
    stages("writing")
    texts = []
    doc = regions.to_json(cands) if outs else {}
    if "--json" in outs:
        texts.append((outs["--json"], json_text(doc)))
    if "--html" in outs:
        from handgrasp.report import render_regions_html

        texts.append((outs["--html"], render_regions_html(doc, poly)))
    # Files first: a closed stdout (``| head``) must not cost the user their outputs.
    write_all(texts)
    if bar is not None:
        bar.close()
    _print_regions(poly, regions, cands, args.mu, per_face=args.per_face)
    _print_wrote(path for path, _ in texts)
    return 0


#: Patches listed in the summary (the rest are counted).
_PATCH_ROWS = 20


def _print_wrote(paths: Iterable[object]) -> None:
    for path in paths:
        print(f"wrote {path}")


def _print_regions(
    poly: Polyhedron,
    regions: RegionSet,
    cands: Sequence[Candidate],
    mu: float,
    *,
    per_face: bool = False,
) -> None:
    from handgrasp.closure import force_closure

    c = regions.contacts
    print(
        f"object: {poly.source}, {poly.n_faces} faces, size {poly.size * 100:.1f} cm; mu = {mu:g}"
    )
    print("initial grasp:")
    _print_closure(c.points, c.faces, force_closure(c.points, c.normals, mu), mu)
    if not regions.regions:
        print(
            "no region: no face admits a fourth contact that keeps at least three "
            "three-finger force-closure grasps for this initial grasp"
        )
        return
    patches = regions.patches()
    print(
        f"\n{len(regions.regions)} regions on {len({r.face for r in regions.regions})} faces, "
        f"{len(patches)} patches ({regions.seconds * 1e3:.0f} ms, boundaries within "
        f"{regions.tolerance * 1e3:.3f} mm):"
    )
    if per_face:
        print(f"  {'face':>4}  {'lift':<9} {'source':<10} {'case':<4} {'area [cm^2]':>11}")
        for r in regions.regions:
            lift = ",".join(f"P{i + 1}" for i in r.lift)
            print(
                f"  {r.face:4d}  {lift:<9} {r.source:<10} {r.case or '-':<4} {r.area * 1e4:11.3f}"
            )
    else:
        shown = patches[:_PATCH_ROWS]
        print(
            f"  {'patch':>5}  {'lift':<9} {'faces':>6}  {'first face':>10}  {'source':<17} "
            f"{'area [cm^2]':>11}"
        )
        for pt in shown:
            lift = ",".join(f"P{i + 1}" for i in pt.lift)
            print(
                f"  {pt.id:5d}  {lift:<9} {len(pt.faces):6d}  {pt.faces[0]:10d}  "
                f"{'+'.join(pt.sources):<17} {pt.area * 1e4:11.3f}"
            )
        if len(patches) > len(shown):
            rest = sum(p.area for p in patches[len(shown) :])
            print(
                f"  ... {len(patches) - len(shown)} smaller patches ({rest * 1e4:.3f} cm^2); "
                "--per-face lists every region"
            )
    if cands:
        print("\nbest fourth contacts (score: paper §II-C, 1 = coplanar and symmetric):")
        print(f"  {'#':>2}  {'P4 [m]':<28} {'face':>4}  {'lift':<9} {'score':>6}")
        for k, cand in enumerate(cands):
            p = cand.point
            lift = ",".join(f"P{i + 1}" for i in cand.lift)
            print(
                f"  {k:2d}  ({p[0]: .4f}, {p[1]: .4f}, {p[2]: .4f})  {cand.face:4d}  "
                f"{lift:<9} {cand.score:6.3f}"
            )


def cmd_closure(args: argparse.Namespace) -> int:
    from handgrasp._io import check_output_path, write_json
    from handgrasp.closure import force_closure

    out = check_output_path(args.json, force=args.force) if args.json else None
    poly = load_object(args.mesh, args.scale, repair=args.repair)
    pts = parse_vectors(args.contacts, None, "--contacts")
    contacts = poly.snap(pts)
    result = force_closure(contacts.points, contacts.normals, args.mu)
    if out is not None:
        write_json(
            out,
            {
                "schema": "handgrasp.closure/1",
                "object": poly.describe(),
                "mu": args.mu,
                "contacts": _contacts_json(contacts.points, contacts.faces, contacts.normals),
                "force_closure": result.is_force_closure,
                "margin_rad": result.margin,
                "min_mu": None if math.isinf(result.min_mu) else result.min_mu,
                "boundary": result.boundary,
                "method": result.method,
            },
        )
    _print_closure(contacts.points, contacts.faces, result, args.mu)
    _print_wrote([out] if out is not None else [])
    return 0


def _contacts_json(
    points: np.ndarray, faces: np.ndarray, normals: np.ndarray
) -> list[dict[str, object]]:
    return [
        {"point": p.tolist(), "face": int(f), "normal": n.tolist()}
        for p, f, n in zip(points, faces, normals, strict=True)
    ]


def _print_closure(
    points: np.ndarray, faces: np.ndarray, result: ForceClosureResult, mu: float
) -> None:
    for i, (p, f) in enumerate(zip(points, faces, strict=True)):
        print(f"  P{i + 1} = ({p[0]: .4f}, {p[1]: .4f}, {p[2]: .4f}) m   face {int(f)}")
    verdict = "FORCE CLOSURE" if result.is_force_closure else "not force closure"
    need = "no mu suffices" if math.isinf(result.min_mu) else f"min mu {result.min_mu:.4f}"
    print(
        f"  {verdict}  (mu = {mu:g}, friction-angle margin {math.degrees(result.margin):+.2f} deg, "
        f"{need}{', boundary case' if result.boundary else ''})"
    )


def cmd_plan(args: argparse.Namespace) -> int:
    from handgrasp.plan_command import run_plan

    return run_plan(args, _loader(args), parse_vectors)


def cmd_gait(args: argparse.Namespace) -> int:
    from handgrasp.gait_command import run_gait

    return run_gait(args, _loader(args), parse_vectors)


def cmd_simulate(args: argparse.Namespace) -> int:
    from handgrasp.sim_command import run_simulate

    return run_simulate(args, load_object)


def cmd_demo(args: argparse.Namespace) -> int:
    from handgrasp.plan_command import run_demo

    return run_demo(args, load_object, parse_vectors)


# --------------------------------------------------------------------------- #
# Parser and entry point.
# --------------------------------------------------------------------------- #


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser of the ``handgrasp`` command.

    With ``command`` (the subcommand about to run), the options of the
    subcommands whose modules would have to be imported for them (``ik``,
    ``plan``, ``gait``, ``batch``, ``simulate``) are added for that one only --
    the others keep their names and help -- so that a command does not import
    the others' modules. None builds every subcommand in full.
    """

    def wanted(name: str) -> bool:
        return command is None or command == name

    from handgrasp import __version__

    parser = OneLineParser(
        prog="handgrasp",
        description="Four-finger gaiting grasps on polyhedra: force closure, fourth-finger "
        "regions, hand inverse kinematics.",
    )
    parser.add_argument("--version", action="version", version=f"handgrasp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("objects", help="list the built-in objects")
    p.set_defaults(func=cmd_objects)

    p = sub.add_parser("hands", help="list the bundled hand models")
    p.set_defaults(func=cmd_hands)

    p = sub.add_parser("ik", help="precision-grasp IK feasibility of four contacts")
    if wanted("ik"):
        from handgrasp.ik.command import add_ik_arguments

        add_ik_arguments(p)
    p.set_defaults(func=cmd_ik)

    p = sub.add_parser("regions", help="regions where a fourth finger keeps three FC grasps")
    _add_mesh_args(p)
    _add_mu(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--contacts", help="the initial three contacts 'x,y,z;x,y,z;x,y,z' [m]")
    g.add_argument("--auto", action="store_true", help="find an initial force-closure grasp")
    p.add_argument(
        "--seed",
        type=non_negative_int("--seed"),
        default=0,
        help="seed for --auto and candidates (an integer >= 0)",
    )
    p.add_argument(
        "--candidates",
        type=positive_int("--candidates"),
        default=8,
        help="fourth contacts to propose",
    )
    p.add_argument(
        "--tolerance",
        type=positive_float("tolerance"),
        default=None,
        help="boundary approximation bound [m] (default 0.1%% of the object size)",
    )
    p.add_argument("--paper-only", action="store_true", help="leave out the completion regions")
    p.add_argument(
        "--per-face",
        action="store_true",
        help="list every region (one row per face) instead of the patches",
    )
    _add_output(p, html=True)
    p.set_defaults(func=cmd_regions)

    p = sub.add_parser("closure", help="force-closure test of contacts on an object")
    _add_mesh_args(p)
    _add_mu(p)
    p.add_argument("--contacts", required=True, help="contact points 'x,y,z;x,y,z;...' [m]")
    _add_output(p)
    p.set_defaults(func=cmd_closure)

    p = sub.add_parser("plan", help="ranked four-finger gaiting grasps a hand reaches")
    if wanted("plan"):
        from handgrasp.plan_command import add_plan_arguments

        _add_mesh_args(p)
        _add_mu(p)
        add_plan_arguments(p)
        _add_output(p, html=True)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("gait", help="a finger gait: one finger moved at a time, palm fixed")
    if wanted("gait"):
        from handgrasp.gait_command import add_gait_arguments

        _add_mesh_args(p)
        _add_mu(p)
        add_gait_arguments(p)
        _add_output(p, html=True)
    p.set_defaults(func=cmd_gait)

    p = sub.add_parser("batch", help="plan many objects as Dask tasks, with a summary table")
    if wanted("batch"):
        from handgrasp.batch_command import add_batch_arguments, cmd_batch

        add_batch_arguments(p)
        p.set_defaults(func=cmd_batch)

    p = sub.add_parser("simulate", help="MuJoCo hold and lift tests of a plan's grasps")
    if wanted("simulate"):
        from handgrasp.sim_command import add_sim_arguments

        add_sim_arguments(p)
        _add_output(p, html=True)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("demo", help="plan on a bundled object with the Allegro hand")
    p.add_argument("--html", metavar="OUT", default="demo_report.html", help="report file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true", help="replace OUT even if not ours")
    p.set_defaults(func=cmd_demo)
    return parser


#: Options whose values are point lists, which often start with a minus sign.
_VECTOR_OPTIONS = ("--contacts", "--normals")


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    """Turn ``--contacts -0.01,0,0;...`` into ``--contacts=-0.01,0,0;...``.

    argparse would otherwise read a value starting with '-' as an option.
    """
    out: list[str] = []
    k = 0
    while k < len(argv):
        arg = argv[k]
        nxt = argv[k + 1] if k + 1 < len(argv) else ""
        if (
            arg in _VECTOR_OPTIONS
            and len(nxt) > 1
            and nxt[0] == "-"
            and (nxt[1].isdigit() or nxt[1] == ".")
        ):
            out.append(f"{arg}={nxt}")
            k += 2
            continue
        out.append(arg)
        k += 1
    return out


#: Commands that import neither numpy nor scipy (see :mod:`handgrasp._startup`).
_LIGHT_COMMANDS = frozenset({"objects", "hands", None})

#: The environment switch of the compiled kernels (``handgrasp._fc3.JIT_ENV``).
JIT_ENV = "HANDGRASP_JIT"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    program = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    # The subcommand, when it comes first (options before it are only --help/--version).
    command = argv[0] if argv and not argv[0].startswith("-") else None
    parser = build_parser(command)
    args = parser.parse_args(_join_negative_values(argv))
    restore = _interrupts_after_imports() if program else None
    switched = False
    try:
        if program and args.command not in _LIGHT_COMMANDS:
            # A command that loads an object, started as a program: modules that its
            # imports pull in but no command uses load only if something reads them.
            from handgrasp._startup import prepare

            prepare()
        switched = args.command != "batch" and JIT_ENV not in os.environ
        if switched:
            # One object per process: importing numba and loading its cached kernels
            # costs more (about 0.4 s) than they save, so the NumPy paths run unless the
            # user sets HANDGRASP_JIT=1. Batches run many objects per worker and keep the
            # default. Set for this command only: a caller of main() in a longer process
            # keeps its own.
            os.environ[JIT_ENV] = "0"
        return _run(args)
    except KeyboardInterrupt:  # before the command ran (its own are caught in _run_command)
        print("handgrasp: interrupted", file=sys.stderr)
        return 130
    finally:
        if restore is not None:
            restore()
        if switched:
            os.environ.pop(JIT_ENV, None)


#: Seconds between the checks whether an import that held back a Ctrl-C has ended.
_INTERRUPT_RETRY_S = 0.05


def _in_import(frame: Any) -> bool:
    """True if ``frame`` or a caller of it runs the import system (a module loads)."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _interrupts_after_imports() -> Callable[[], None] | None:
    """Hold back a Ctrl-C that arrives while a module is being imported.

    trimesh (and modules it imports) guard their optional imports with ``except
    BaseException``: a ``KeyboardInterrupt`` raised there was swallowed, and the
    command then ran to its end and wrote its outputs. Here SIGINT raises
    ``KeyboardInterrupt`` as usual outside imports; inside one it is re-sent every
    :data:`_INTERRUPT_RETRY_S` seconds until the import has ended, and then
    raised where the command runs (exit 130, no outputs). Either way it sets
    ``_io.INTERRUPTED``, so that no output file is written afterwards even where a
    library swallows the exception. Returns the function that puts the previous
    handler back, or None when this is not the main thread (where handlers
    cannot be set) or when the process was started with SIGINT ignored.
    """
    import signal
    import threading

    from handgrasp import _io

    if threading.current_thread() is not threading.main_thread():
        return None
    previous = signal.getsignal(signal.SIGINT)
    if previous is signal.SIG_IGN:
        return None  # started with Ctrl-C ignored (nohup, a background job): keep it so

    def on_interrupt(signum: int, frame: Any) -> None:
        _io.INTERRUPTED = True  # no output is written after this, even if it is swallowed
        if _in_import(frame):
            retry = threading.Timer(_INTERRUPT_RETRY_S, os.kill, (os.getpid(), signal.SIGINT))
            retry.daemon = True
            retry.start()
            return
        raise KeyboardInterrupt

    def restore() -> None:
        signal.signal(signal.SIGINT, previous)
        _io.INTERRUPTED = False

    signal.signal(signal.SIGINT, on_interrupt)
    return restore


#: True while ``main`` runs a command and may freeze the collector's long-lived heap
#: (see :func:`_settle_heap`).
_FREEZE_HEAP = False


def _settle_heap() -> None:
    """Exempt everything allocated so far from the cyclic garbage collector's scans.

    Within a command of :func:`main` the imported modules and the loaded object
    live until the command ends, yet every full collection walks them again (on a
    20 480-face mesh about 0.1 s of collections that free nothing). ``gc.freeze``
    moves them to the permanent generation; reference counting still frees them,
    and :func:`_run` unfreezes them when the command ends, so that a caller of
    ``main()`` in a longer process gets its collector back as it was. Outside
    ``main`` (or when the caller froze objects itself) this does nothing.
    """
    if _FREEZE_HEAP:
        import gc

        gc.freeze()


def _run(args: argparse.Namespace) -> int:
    import gc

    global _FREEZE_HEAP
    # Only when the caller has frozen nothing, so that unfreezing restores its state.
    _FREEZE_HEAP = gc.isenabled() and gc.get_freeze_count() == 0
    try:
        return _run_command(args)
    finally:
        if _FREEZE_HEAP:
            _FREEZE_HEAP = False
            gc.unfreeze()


def _run_command(args: argparse.Namespace) -> int:
    try:
        code = int(args.func(args))
        sys.stdout.flush()  # a closed stdout shows up here, not at interpreter exit
        return code
    except HandGraspError as exc:
        print(f"handgrasp {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("handgrasp: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (``handgrasp plan ... | head``): stop quietly,
        # and keep Python from complaining again when it flushes stdout at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except Exception:
        traceback.print_exc()
        print(
            f"handgrasp {args.command}: internal error (a bug; please report it with the "
            "command line above)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
