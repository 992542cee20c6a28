"""The ``handgrasp batch`` subcommand: many objects as Dask tasks.

Kept out of :mod:`handgrasp.cli` so that the parser stays light: Dask and the
planning stack are imported only when a batch runs. Exit codes: 0 when every
object is ok, 3 when some failed, 2 for bad arguments (before any task runs).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from typing import Any, TextIO

from handgrasp.cli_types import non_negative_int, positive_float, positive_int
from handgrasp.exceptions import InvalidArgumentError

__all__ = ["EXIT_SOME_FAILED", "add_batch_arguments", "cmd_batch"]

#: Exit code when at least one object failed (the others are written).
EXIT_SOME_FAILED = 3
#: Seconds to wait for the scheduler given by --scheduler.
CONNECT_TIMEOUT_S = 10


def add_batch_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``handgrasp batch``."""
    p.add_argument(
        "inputs",
        metavar="INPUT",
        nargs="+",
        help="mesh file, folder (searched recursively), list file (.txt: 'PATH [SCALE [NAME]]' "
        "per line) or built-in object name",
    )
    p.add_argument("--out", metavar="DIR", required=True, help="output folder (created)")
    p.add_argument(
        "--scale",
        type=positive_float("scale"),
        default=1.0,
        help="mesh units to metres for objects without their own scale (default 1)",
    )
    p.add_argument(
        "--mu",
        type=positive_float("mu", "mu must be a positive finite number"),
        default=0.36,
        help="friction coefficient (default 0.36)",
    )
    p.add_argument("--hand", default="allegro_right", help="hand name or hand.toml path")
    p.add_argument(
        "--top",
        type=positive_int("--top"),
        default=32,
        help="grasps in each object's ranking (default 32)",
    )
    p.add_argument(
        "--seed",
        type=non_negative_int("--seed"),
        default=0,
        help="batch seed; each object's seed derives from it and the object's name (default 0)",
    )
    p.add_argument("--backend", choices=["pinocchio", "mink"], default="pinocchio")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler (tcp://host:port); default: a local cluster",
    )
    p.add_argument(
        "--workers",
        type=positive_int("--workers"),
        default=None,
        help="worker processes of the local cluster (default: the CPU count)",
    )
    p.add_argument(
        "--time-limit",
        metavar="S",
        type=positive_float("--time-limit"),
        default=None,
        help="per-object limit [s]; an object still planning then is an error",
    )
    p.add_argument(
        "--allowed-failures",
        metavar="N",
        type=non_negative_int("--allowed-failures"),
        default=None,
        help="worker deaths an object may cause before it is an error (local cluster; "
        "Dask's default 3)",
    )
    p.add_argument(
        "--simulate",
        action="store_true",
        help="also load capacities and MuJoCo hold and lift tests (in each plan document)",
    )
    p.add_argument(
        "--gait",
        metavar="GOAL",
        default=None,
        help="also plan a finger gait per object (cycle or cycle:K) into <object>.gait.json",
    )
    p.add_argument(
        "--force", action="store_true", help="replace output files handgrasp did not write"
    )
    p.add_argument("--quiet", action="store_true", help="no per-object progress lines")


def cmd_batch(args: argparse.Namespace) -> int:
    """Run ``handgrasp batch``; the exit code (0 all ok, 3 some failed; bad input raises)."""
    from handgrasp import batch

    if args.scheduler is not None and args.workers is not None:
        raise InvalidArgumentError(
            "--workers",
            args.workers,
            "sizes the local cluster; with --scheduler the cluster's own workers are used",
        )
    if args.scheduler is not None and args.allowed_failures is not None:
        raise InvalidArgumentError(
            "--allowed-failures",
            args.allowed_failures,
            "applies to the local cluster; a running scheduler keeps its own "
            "(distributed.scheduler.allowed-failures)",
        )
    # Bad inputs end the command before a cluster is started or reached.
    batch.collect_inputs(args.inputs, args.scale)
    options: dict[str, Any] = {
        "scale": args.scale,
        "mu": args.mu,
        "hand": args.hand,
        "top": args.top,
        "seed": args.seed,
        "backend": args.backend,
        "time_limit": args.time_limit,
        "simulate": args.simulate,
        "gait": args.gait,
        "force": args.force,
        "progress": None if args.quiet else _ProgressLines(sys.stderr),
        "on_client": lambda client: _describe_cluster(client, sys.stderr),
    }
    if args.scheduler is None:
        table = batch.run(
            args.inputs,
            args.out,
            workers=args.workers,
            allowed_failures=args.allowed_failures,
            **options,
        )
    else:
        client = _connect(args.scheduler)
        try:
            table = batch.run(args.inputs, args.out, client, **options)
        finally:
            client.close()
    return _report(table.to_pylist(), args.out, sys.stdout)


def _connect(address: str) -> Any:
    from distributed import Client

    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except Exception as exc:  # OSError, TimeoutError, ValueError for a bad address, ...
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InvalidArgumentError(
            "--scheduler",
            address,
            f"no Dask scheduler answered within {CONNECT_TIMEOUT_S} s ({first}); start one "
            "with 'dask scheduler' and give its address, e.g. tcp://host:8786",
        ) from None


def _describe_cluster(client: Any, out: TextIO) -> None:
    info = client.scheduler_info()
    n = len(info.get("workers", {}))
    where = info.get("address", "?")
    if "dashboard" in info.get("services", {}):
        dash = f"dashboard {client.dashboard_link}"
    else:
        dash = "no dashboard (it needs the bokeh package on the scheduler)"
    workers = "worker" if n == 1 else "workers"
    print(f"dask: scheduler {where}, {n} {workers}, {dash}", file=out, flush=True)


class _ProgressLines:
    """One line per finished object: ``[done/total] name: outcome``."""

    def __init__(self, out: TextIO) -> None:
        self.out = out

    def __call__(self, row: Mapping[str, Any], done: int, total: int) -> None:
        width = len(str(total))
        if row["status"] != "ok":
            what = f"error: {row['error']}"
        else:
            reached = f"{row['n_feasible']}/{row['n_ranked']} grasps reached"
            if row.get("gait_reached") is not None:
                gait = "reached" if row["gait_reached"] else "not reached"
                reached += f", gait {gait} ({row['gait_moves']} moves)"
            if row["resumed"]:
                what = f"kept from an earlier run ({reached})"
            else:
                what = f"ok, {reached}, {row['time_s']:.1f} s on {row['worker']}"
        print(f"[{done:>{width}}/{total}] {row['object']}: {what}", file=self.out, flush=True)


def _report(rows: list[dict[str, Any]], out_dir: str, out: TextIO) -> int:
    from pathlib import Path

    from handgrasp.batch import OVERVIEW_FILE, SUMMARY_FILE

    failed = [r for r in rows if r["status"] != "ok"]
    kept = sum(bool(r["resumed"]) for r in rows)
    print(
        f"{len(rows)} objects: {len(rows) - len(failed)} ok ({kept} kept from an earlier run), "
        f"{len(failed)} failed",
        file=out,
    )
    for r in failed:
        print(f"  failed: {r['object']}: {r['error']}", file=out)
    folder = Path(out_dir)
    print(f"wrote {folder / SUMMARY_FILE}, {folder / OVERVIEW_FILE}", file=out)
    return EXIT_SOME_FAILED if failed else 0
