"""The ``handgrasp ik`` subcommand: argument parsing and the feasibility report."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from handgrasp.cli_types import non_negative_int
from handgrasp.exceptions import HandGraspError, InvalidArgumentError

if TYPE_CHECKING:  # NumPy is imported when the command runs, not when the parser is built
    import numpy as np

__all__ = ["add_ik_arguments", "parse_vectors", "run_ik"]


def add_ik_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``handgrasp ik`` to ``parser``."""
    parser.add_argument("mesh", nargs="?", metavar="MESH", help="mesh file or built-in object")
    parser.add_argument("--scale", type=float, default=1.0, help="mesh units to metres")
    parser.add_argument(
        "--contacts", required=True, help='four points "x,y,z;x,y,z;x,y,z;x,y,z" [m]'
    )
    parser.add_argument("--normals", help="four outward unit normals (required without MESH)")
    parser.add_argument("--hand", default="allegro_right", help="hand name or hand.toml path")
    parser.add_argument("--backend", choices=["pinocchio", "mink"], default="pinocchio")
    parser.add_argument("--mu", type=float, default=0.36, help="friction coefficient")
    parser.add_argument(
        "--seed", type=non_negative_int("--seed"), default=0, help="seed of the IK starts (>= 0)"
    )
    parser.add_argument("--json", metavar="OUT", help="write the handgrasp.ik/1 JSON here")
    parser.add_argument(
        "--force", action="store_true", help="replace OUT even if handgrasp did not write it"
    )


def parse_vectors(text: str, name: str, count: int = 4) -> np.ndarray:
    """Parse ``"x,y,z;x,y,z;..."`` into an array of shape (count, 3).

    Raises
    ------
    InvalidArgumentError
        If the text is not ``count`` semicolon-separated triples of numbers.
    """
    import numpy as np

    try:
        rows = [[float(v) for v in part.split(",")] for part in text.split(";") if part.strip()]
        arr = np.array(rows, dtype=float)
    except ValueError as exc:
        raise InvalidArgumentError(name, text, f'expected {count} points "x,y,z;..."') from exc
    if arr.shape != (count, 3):
        raise InvalidArgumentError(name, text, f"expected {count} triples x,y,z separated by ';'")
    return arr


def run_ik(args: argparse.Namespace, polyhedron_loader: Callable[[str, float], Any]) -> int:
    """Run ``handgrasp ik``; return the exit code (0).

    Parameters
    ----------
    args : argparse.Namespace
        From a parser set up by :func:`add_ik_arguments`.
    polyhedron_loader : callable
        ``polyhedron_loader(mesh, scale)`` returns an object with ``.mesh`` (a
        watertight trimesh) and ``.snap(points)`` returning ``.points``,
        ``.faces`` and outward ``.normals``.

    Raises
    ------
    HandGraspError
        For bad input; the CLI turns it into one line and exit code 2.
    """
    import numpy as np

    from handgrasp._io import check_output_path, write_json
    from handgrasp._validate import as_mu
    from handgrasp.hands import load_hand
    from handgrasp.ik.solve import solve_grasp_ik_all

    # Check the output path and the scalars before any work is done.
    out = check_output_path(args.json, force=getattr(args, "force", False)) if args.json else None
    as_mu(args.mu)
    contacts = parse_vectors(args.contacts, "--contacts")
    obstacle = None
    source = None
    if args.mesh is not None:
        poly = polyhedron_loader(args.mesh, args.scale)
        snapped = poly.snap(contacts)
        contacts = np.asarray(snapped.points, dtype=float)
        normals = np.asarray(snapped.normals, dtype=float)
        if args.normals is not None:
            given = parse_vectors(args.normals, "--normals")
            given = given / np.linalg.norm(given, axis=1, keepdims=True)
            if np.min(np.einsum("ij,ij->i", given, normals)) < 0.999:
                raise InvalidArgumentError(
                    "--normals", args.normals, "must match the face normals of MESH (or omit it)"
                )
        obstacle = poly.mesh
        source = args.mesh
    elif args.normals is None:
        raise HandGraspError(
            "--normals is required when no MESH is given: the four contacts' outward unit "
            "normals, 'x,y,z;x,y,z;x,y,z;x,y,z'"
        )
    else:
        normals = parse_vectors(args.normals, "--normals")
    hand = load_hand(args.hand)
    results = solve_grasp_ik_all(
        hand,
        contacts,
        normals,
        args.mu,
        args.backend,
        obstacle=obstacle,
        rng=np.random.default_rng(args.seed),
    )
    if out is not None:
        doc = {
            "schema": "handgrasp.ik/1",
            "hand": {"name": hand.name, "urdf": str(hand.urdf), "tip_radius": hand.tip_radius},
            "contacts": contacts.tolist(),
            "normals": (normals / np.linalg.norm(normals, axis=1, keepdims=True)).tolist(),
            "results": [r.to_json() for r in results],
        }
        if source is not None:
            doc["object"] = {"source": source, "scale": float(args.scale)}
        # Files first: a closed stdout (``| head``) must not cost the user their outputs.
        write_json(out, doc)
    best = results[0]
    print(f"hand {hand.name}, backend {args.backend}, mu {args.mu:g}")
    if source is None:
        print("object: none (no hand-object collision check)")
    else:
        scaled = f" x{args.scale:g}" if args.scale != 1.0 else ""
        print(f"object: {source}{scaled}")
    print(
        f"best assignment: {dict(best.assignment)} -> "
        f"{'FEASIBLE' if best.feasible else 'infeasible'}"
    )
    print(f"{'finger':<8} {'contact':>7} {'tip err [mm]':>13} {'pad [deg]':>10}")
    for role, k in best.assignment.items():
        print(
            f"{role:<8} {k:>7d} {best.tip_error_mm[role]:>13.2f} {best.pad_angle_deg[role]:>10.1f}"
        )
    if obstacle is not None:
        print(f"min hand-object distance: {best.min_distance_mm:.2f} mm")
    print(f"joint-limit margin: {best.joint_margin_rad:.3f} rad")
    for reason in best.reasons:
        print(f"  - {reason}")
    n_feasible = sum(r.feasible for r in results)
    print(
        f"{n_feasible}/{len(results)} assignments feasible; "
        f"{sum(r.time_ms for r in results):.0f} ms"
    )
    if out is not None:
        print(f"wrote {out}")
    return 0
