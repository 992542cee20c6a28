"""Many objects: one :func:`~handgrasp.ranking.plan` per object, as Dask tasks.

:func:`run` plans every input object as one task on a Dask cluster (a
``LocalCluster`` of worker processes by default, or the cluster of the
caller's ``distributed.Client``) and writes into the output folder

- ``<object>.plan.json``: the ``handgrasp.plan/1`` document of the object,
  plus a ``batch`` block (the options, the object's seed, a fingerprint, the
  time and the worker);
- ``<object>.gait.json`` (with a gait goal, ``--gait cycle``): the object's
  ``handgrasp.gait/1`` document with the same ``batch`` block;
- ``summary.parquet``: one row per input (the columns are listed in :func:`run`);
- ``summary.html``: a self-contained overview page (the table and a plot of the
  grasps the hand reaches per object).

Seeds. Object ``name`` of a batch seeded ``seed`` is planned with
``numpy.random.default_rng(object_seed(seed, name))``, a SHA-256 of the two
(not Python's ``hash``, which changes between processes), so a result depends
neither on the scheduler, nor on the number of workers, nor on the order.

Resume. The fingerprint hashes the planning options (mu, hand, top, seed,
backend, and the gait goal when one is asked), the object's name and scale, and
the content of its mesh file. An object whose ``<object>.plan.json`` (and
``<object>.gait.json``, with a goal) holds the same fingerprint is not planned
again; its summary row is read back from that file. Every file is written to a
temporary file and renamed, by the client as each object completes, and no
more objects are submitted at a time than the cluster has worker threads, so
an interrupted batch loses at most those in flight. Objects that failed leave
no plan file and are planned again by the next run.

Faults. A mesh that does not load, an exception while planning, the per-object
time limit and a worker process that dies (``KilledWorker``, after Dask's
``allowed-failures`` retries on other workers) mark that object ``error`` with
its message; the other objects go on.

Workers must be able to import handgrasp and read the mesh paths (absolute
paths; on a cluster, a shared file system). The client writes every output.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import html
import json
import logging
import math
import os
import shlex
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from handgrasp._io import OutputFileError, atomic_write_text, check_output_path
from handgrasp.exceptions import HandGraspError, InvalidArgumentError
from handgrasp.polyhedron import MESH_SUFFIXES

if TYPE_CHECKING:
    import pyarrow as pa

    from handgrasp.hands import Hand
    from handgrasp.polyhedron import Polyhedron

__all__ = [
    "LIST_SUFFIXES",
    "OVERVIEW_FILE",
    "SUMMARY_FILE",
    "BatchInput",
    "BatchOptions",
    "ObjectTask",
    "TimeLimitExceeded",
    "collect_inputs",
    "fingerprint",
    "input_digest",
    "object_seed",
    "plan_object",
    "plan_stats",
    "read_summary",
    "render_overview_html",
    "run",
]

#: Suffixes of list files: one object per line, ``PATH [SCALE [NAME]]``.
LIST_SUFFIXES = (".txt", ".lst")
#: The summary table and the overview page, in the output folder.
SUMMARY_FILE = "summary.parquet"
OVERVIEW_FILE = "summary.html"
#: Suffix of each object's plan document.
PLAN_SUFFIX = ".plan.json"
#: Each object's gait document (``--gait``): ``<object>.gait.json``.
GAIT_SUFFIX = ".gait.json"
#: ``schema`` of the summary table (Parquet key-value metadata) and of the
#: ``batch`` block of each plan document.
SUMMARY_SCHEMA_NAME = "handgrasp.batch-summary/1"
BATCH_BLOCK_SCHEMA = "handgrasp.batch/1"
#: Friction coefficient of the other commands' default.
DEFAULT_MU = 0.36
#: Ranking length, as ``plan``'s default.
DEFAULT_TOP = 32
#: Version of the fingerprint recipe; bumping it replans every object.
FINGERPRINT_VERSION = 1

# --------------------------------------------------------------------------- #
# Inputs.
# --------------------------------------------------------------------------- #


class BatchInput(NamedTuple):
    """One object of a batch."""

    #: Object name: the stem of its output files, unique within a batch.
    name: str
    #: Absolute path of the mesh file, or the name of a built-in object.
    path: str
    #: Factor from the mesh file's units to metres.
    scale: float


def collect_inputs(
    specs: str | os.PathLike[str] | Sequence[str | os.PathLike[str]], scale: float = 1.0
) -> list[BatchInput]:
    """The objects named by mesh files, folders, list files or built-in names.

    Parameters
    ----------
    specs : path-like or sequence of path-like
        Each is a mesh file (any suffix of ``MESH_SUFFIXES``), a folder
        (searched recursively for mesh files; hidden files and folders are
        skipped; object names are the relative paths without suffix, ``/``
        replaced by ``__``), a list file (``.txt``/``.lst``: one object per
        line, ``PATH [SCALE [NAME]]``, ``#`` comments, paths relative to the
        list file; PATH may be a folder or a built-in object name) or the name
        of a built-in object.
    scale : float
        Mesh units to metres for every object without a scale of its own.

    Returns
    -------
    list of BatchInput
        In the order given (folders sorted by path).

    Raises
    ------
    InvalidArgumentError
        A path that does not exist (on the command line), a file of another
        type, a folder without mesh files, a malformed list line, an invalid
        scale, two objects with the same name, or no object at all.
    """
    if isinstance(specs, str | os.PathLike):
        specs = [specs]
    scale = _positive_scale("scale", scale)
    items: list[BatchInput] = []
    for spec in specs:
        items.extend(_expand(str(spec), scale))
    if not items:
        raise InvalidArgumentError(
            "INPUT", [str(s) for s in specs], "give mesh files, folders of them or a list file"
        )
    seen: dict[str, BatchInput] = {}
    for item in items:
        other = seen.get(item.name)
        if other is not None:
            raise InvalidArgumentError(
                "INPUT",
                item.name,
                f"two inputs give the object name {item.name!r} ({other.path}, scale "
                f"{other.scale:g}; {item.path}, scale {item.scale:g}); rename one, or give "
                "each a NAME in a list file ('PATH SCALE NAME')",
            )
        seen[item.name] = item
    return items


def _positive_scale(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if not math.isfinite(x) or x <= 0.0:
        raise InvalidArgumentError(name, value, "a positive finite number")
    return x


def _builtin_names() -> list[str]:
    from handgrasp import objects

    return list(objects.names())


def _expand(spec: str, scale: float) -> list[BatchInput]:
    p = Path(spec)
    if p.is_dir():
        return _folder_inputs(p, scale)
    if p.is_file():
        suffix = p.suffix.lower()
        if suffix in MESH_SUFFIXES:
            return [BatchInput(p.stem, str(p.resolve()), scale)]
        if suffix in LIST_SUFFIXES:
            return _list_inputs(p, scale)
        raise InvalidArgumentError(
            "INPUT",
            spec,
            f"not a mesh file ({', '.join(MESH_SUFFIXES)}), a list file "
            f"({', '.join(LIST_SUFFIXES)}) or a folder",
        )
    if spec in _builtin_names():
        return [BatchInput(spec, spec, scale)]
    raise InvalidArgumentError(
        "INPUT",
        spec,
        f"no such file or folder, and not a built-in object ({', '.join(_builtin_names())})",
    )


def _folder_inputs(folder: Path, scale: float) -> list[BatchInput]:
    files = sorted(
        f
        for f in folder.rglob("*")
        if f.suffix.lower() in MESH_SUFFIXES
        and not any(part.startswith(".") for part in f.relative_to(folder).parts)
        and f.is_file()
    )
    if not files:
        raise InvalidArgumentError(
            "INPUT",
            str(folder),
            f"the folder holds no mesh file ({', '.join(MESH_SUFFIXES)}), searched recursively",
        )
    return [
        BatchInput("__".join(f.relative_to(folder).with_suffix("").parts), str(f.resolve()), scale)
        for f in files
    ]


def _list_inputs(list_file: Path, default_scale: float) -> list[BatchInput]:
    try:
        text = list_file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidArgumentError(
            "INPUT", str(list_file), f"unreadable list file ({exc})"
        ) from None
    items: list[BatchInput] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        where = f"{list_file}:{lineno}"
        try:
            fields = shlex.split(line, comments=True)
        except ValueError as exc:
            raise InvalidArgumentError(where, line, f"unbalanced quotes ({exc})") from None
        if not fields:
            continue
        if len(fields) > 3:
            raise InvalidArgumentError(where, line, "expected 'PATH [SCALE [NAME]]'")
        scale = default_scale
        if len(fields) >= 2:
            scale = _positive_scale(f"{where} scale", fields[1])
        target = list_file.parent / fields[0]
        if target.is_dir():
            if len(fields) == 3:
                raise InvalidArgumentError(where, line, "a folder takes no NAME")
            items.extend(_folder_inputs(target, scale))
            continue
        if fields[0] in _builtin_names() and not target.exists():
            path, stem = fields[0], fields[0]
        else:
            # A missing file is that object's error, not the whole batch's.
            path, stem = str(target.resolve()), target.stem
        name = fields[2] if len(fields) == 3 else stem
        if not name or name.startswith(".") or any(c in name for c in "/\\\0"):
            raise InvalidArgumentError(
                where, name, "an object name must not be empty, start with '.' or hold '/' or '\\'"
            )
        items.append(BatchInput(name, path, scale))
    return items


# --------------------------------------------------------------------------- #
# Options, seeds and fingerprints.
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class BatchOptions:
    """The planning options of a batch (see :func:`run`)."""

    #: Coulomb friction coefficient.
    mu: float = DEFAULT_MU
    #: Hand name, or the absolute path of a ``hand.toml``.
    hand: str = "allegro_right"
    #: Ranking length per object.
    top: int = DEFAULT_TOP
    #: Batch seed; each object's own seed is :func:`object_seed` of it.
    seed: int = 0
    #: IK backend.
    backend: str = "pinocchio"
    #: Per-object time limit [s] (None: none); not part of the fingerprint.
    time_limit: float | None = None
    #: Also compute the load capacities and run the MuJoCo hold and lift tests
    #: (``handgrasp plan --simulate``): the plan document then carries
    #: ``capacity`` and ``simulation`` (a ``handgrasp.sim/1`` document).
    simulate: bool = False
    #: A gait goal (``cycle`` or ``cycle:K``, as :meth:`~handgrasp.gait.Goal.text`
    #: spells it) planned per object after its plan, into ``<object>.gait.json``;
    #: None: no gait.
    gait: str | None = None

    def fingerprinted(self) -> dict[str, Any]:
        """The options that decide a plan (all but ``time_limit``).

        ``simulate`` and ``gait`` enter only when set, so that plans made
        without them keep their fingerprints.
        """
        out: dict[str, Any] = {
            "mu": self.mu,
            "hand": self.hand,
            "top": self.top,
            "seed": self.seed,
            "backend": self.backend,
        }
        if self.simulate:
            out["simulate"] = True
        if self.gait is not None:
            out["gait"] = self.gait
        return out


def _validated_options(
    mu: Any,
    hand: Any,
    top: Any,
    seed: Any,
    backend: Any,
    time_limit: Any,
    simulate: Any = False,
    gait: Any = None,
) -> tuple[BatchOptions, Hand]:
    """Check every option once, on the client, before any task is submitted."""
    from handgrasp._validate import as_mu
    from handgrasp.hands import load_hand
    from handgrasp.ik.solve import BACKENDS

    mu = as_mu(mu)
    if isinstance(top, bool) or not isinstance(top, int) or top < 1:
        raise InvalidArgumentError("top", top, "a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InvalidArgumentError("seed", seed, "a non-negative integer")
    if backend not in BACKENDS:
        raise InvalidArgumentError("backend", backend, f"choose one of {list(BACKENDS)}")
    if time_limit is not None:
        time_limit = _positive_scale("time limit [s]", time_limit)
    if not isinstance(simulate, bool):
        raise InvalidArgumentError("simulate", simulate, "True or False")
    hand_spec = str(hand)
    model = load_hand(hand_spec)
    if Path(hand_spec).exists():
        # Workers may run elsewhere: give them an absolute path.
        hand_spec = str(Path(hand_spec).resolve())
    goal = None if gait is None else _batch_goal(gait, model)
    options = BatchOptions(mu, hand_spec, top, seed, str(backend), time_limit, simulate, goal)
    return options, model


def _batch_goal(gait: Any, hand: Hand) -> str:
    """A batch's gait goal, spelled as :meth:`~handgrasp.gait.Goal.text` spells it.

    Only ``cycle`` and ``cycle:K``: the other goals name a face index, which
    means a different face on every object.
    """
    from handgrasp.gait import Goal

    text = str(gait).strip()
    if text.split(":")[0] in ("free-face", "relocate"):
        raise InvalidArgumentError(
            "gait",
            gait,
            "a batch plans cycle or cycle:K; free-face and relocate name a face index, "
            "which is a different face on every object (use handgrasp gait per object)",
        )
    try:
        return Goal.parse(text, hand.roles, 1).text()
    except InvalidArgumentError as exc:
        raise InvalidArgumentError("gait", gait, "cycle or cycle:K (K in 1..24)") from exc


def object_seed(seed: int, name: str) -> int:
    """The seed of object ``name`` in a batch seeded ``seed``.

    The first 8 bytes (big-endian) of SHA-256 of ``"<seed>:<name>"`` in UTF-8:
    an unsigned 64-bit integer, the same in every process and on every machine.
    """
    digest = hashlib.sha256(f"{int(seed)}:{name}".encode()).digest()
    return int.from_bytes(digest[:8], "big")


def input_digest(item: BatchInput) -> str:
    """SHA-256 of the mesh file's bytes; ``builtin:<name>`` for a built-in object.

    A file that cannot be read gets ``unreadable``: it fails when planned, and
    failures are not kept.
    """
    if item.path in _builtin_names() and not Path(item.path).is_absolute():
        return f"builtin:{item.path}"
    h = hashlib.sha256()
    try:
        with open(item.path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError:
        return "unreadable"
    return h.hexdigest()


def fingerprint(item: BatchInput, options: BatchOptions, digest: str) -> str:
    """SHA-256 (hex) of what decides an object's plan: options, name, scale, content."""
    recipe = {
        "version": FINGERPRINT_VERSION,
        "name": item.name,
        "scale": item.scale,
        "input_sha256": digest,
        **options.fingerprinted(),
    }
    return hashlib.sha256(json.dumps(recipe, sort_keys=True).encode()).hexdigest()


# --------------------------------------------------------------------------- #
# The per-object task (runs on a worker).
# --------------------------------------------------------------------------- #


class ObjectTask(NamedTuple):
    """Everything a worker needs to plan one object."""

    #: The object.
    item: BatchInput
    #: The batch's options.
    options: BatchOptions
    #: :func:`object_seed` of the batch seed and the object's name.
    seed: int
    #: :func:`fingerprint` of the object and the options.
    fingerprint: str
    #: :func:`input_digest` of the object.
    input_sha256: str


class TimeLimitExceeded(BaseException):
    """Raised inside a task's thread when its time limit has passed.

    A ``BaseException``, like ``KeyboardInterrupt``, so that no ``except
    Exception`` in the planning code swallows it.
    """


_HANDS: dict[str, Hand] = {}


def _hand(spec: str) -> Hand:
    """The hand model, loaded once per worker process: one hand for the whole batch, even
    if its files change meanwhile (``planning.named_hand`` would reload it)."""
    from handgrasp.hands import load_hand

    if spec not in _HANDS:
        _HANDS[spec] = load_hand(spec)
    return _HANDS[spec]


def _load_object(item: BatchInput) -> Polyhedron:
    from handgrasp import objects
    from handgrasp.polyhedron import Polyhedron

    if item.path in objects.names() and not Path(item.path).is_absolute():
        base = objects.get(item.path)
        if item.scale == 1.0:
            return base
        return Polyhedron.from_trimesh(base.mesh, scale=item.scale, source=base.source)
    return Polyhedron.from_file(item.path, scale=item.scale)


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


#: Once passed, the time limit is set again every this long [s] until the block is left
#: (and waits this long while the thread is importing).
_RETRY_S = 0.02


def _importing(thread_id: int) -> bool:
    """True while the thread runs the import machinery (or a module's top level)."""
    frame = sys._current_frames().get(thread_id)
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


@contextlib.contextmanager
def _time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`TimeLimitExceeded` in this thread after ``seconds``.

    The exception is set asynchronously on the thread
    (``PyThreadState_SetAsyncExc``) and raised at its next Python bytecode, so
    it stops the planning wherever it is, in any thread of a Dask worker
    (signals only reach the main thread); a long call into C (a convex
    decomposition) finishes first. It is held back while the thread imports a
    module: an import cut in the middle leaves a broken module behind for every
    later object of the worker process. It is set again every
    ``_RETRY_S`` until the block is left, as library code may catch and
    drop it. A lock makes sure it cannot fire after the block is left, and one
    set just before is taken back.
    """
    if seconds is None:
        yield
        return
    target = threading.get_ident()
    lock = threading.Lock()
    armed = [True]
    timers: list[threading.Timer] = []

    def start(delay: float) -> None:
        timer = threading.Timer(delay, fire)
        timer.daemon = True
        timers.append(timer)
        timer.start()

    def fire() -> None:
        with lock:
            if not armed[0]:
                return
            if not _importing(target):
                set_exc(ctypes.py_object(TimeLimitExceeded))
                if _importing(target):
                    set_exc(None)  # it entered an import meanwhile: take the exception back
            # Again until the block is left: code that catches BaseException
            # (trimesh's mesh loaders try one parser after another that way) can
            # swallow it, and the limit would then be lost.
            start(_RETRY_S)

    def set_exc(exc: Any) -> None:
        ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(target), exc)

    start(seconds)
    try:
        yield
    finally:
        while True:  # disarm; an exception set just before lands in here, or is taken back
            try:
                with lock:
                    armed[0] = False
                    set_exc(None)
                break
            except TimeLimitExceeded:
                continue
        for timer in timers:
            timer.cancel()


#: (hand, backend, mu) pairs this worker process has warmed up.
_WARMED: set[tuple[str, str, float]] = set()


def _warm_up(task: ObjectTask) -> None:
    """Pay the worker process's one-off set-up outside the time limit.

    Importing the planning stack and loading the hand is not all of it: the
    hand's kinematic model, its fingertip tables, the collision model and the
    compiled kernels are built on first use, about 1.5 s together, which the
    first object of every worker would otherwise be charged against its time
    limit. One plan of the built-in box (x1.5, top 1) per hand, backend and
    friction in the process builds them all; its result is dropped, and the
    plans that follow are the same as without it (every cache is a pure
    function of its inputs).
    """
    import numpy as np

    from handgrasp import objects
    from handgrasp.polyhedron import Polyhedron
    from handgrasp.ranking import plan

    opts = task.options
    hand = _hand(opts.hand)
    key = (opts.hand, opts.backend, float(opts.mu))
    if key in _WARMED:
        return
    box = objects.get("box")
    plan(
        Polyhedron.from_trimesh(box.mesh, scale=1.5, source="warm-up"),
        hand,
        opts.mu,
        top=1,
        rng=np.random.default_rng(0),
        backend=opts.backend,
        workers=1,
    )
    _WARMED.add(key)


def plan_object(task: ObjectTask) -> dict[str, Any]:
    """Plan one object: the Dask task of :func:`run` (a pure function of ``task``).

    Returns
    -------
    dict
        ``status`` (``"ok"`` or ``"error"``), ``error`` (message or None),
        ``n_faces`` (None if the mesh did not load), ``time_s``, ``worker``,
        and for ``ok`` the plan document as JSON text in ``text`` and its
        summary figures in ``stats``; with a gait goal also the gait document
        in ``gait_text`` (None without one). Faults of the object (a bad mesh,
        an exception, the time limit) are returned, never raised.
    """
    t0 = time.perf_counter()
    worker = _worker_name()
    info: dict[str, Any] = {"n_faces": None}
    error: str | None = None
    doc: dict[str, Any] | None = None
    gait: dict[str, Any] | None = None
    try:
        _warm_up(task)
        t0 = time.perf_counter()  # the object's own time, without the worker's set-up
        with _time_limit(task.options.time_limit):
            doc = _plan_doc(task, info)
            if task.options.gait is not None:
                gait = _gait_doc(task, info["polyhedron"])
    except TimeLimitExceeded:
        error = f"stopped at the time limit of {task.options.time_limit:g} s"
    except HandGraspError as exc:
        error = str(exc)
    except Exception as exc:  # an internal error on one object must not end the batch
        if _caused_by_time_limit(exc):
            error = f"stopped at the time limit of {task.options.time_limit:g} s"
        else:
            error = f"internal error: {type(exc).__name__}: {exc}"
    seconds = time.perf_counter() - t0
    text = stats = gait_text = None
    if doc is not None and (gait is not None or task.options.gait is None):
        block = _batch_block(task, seconds, worker)
        doc["batch"] = block
        try:
            text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
            stats = plan_stats(doc)
            if gait is not None:
                gait["batch"] = block
                gait_text = json.dumps(gait, indent=2, allow_nan=False) + "\n"
                stats.update(gait_stats(gait))
        except ValueError as exc:  # a NaN or infinity the documents should not hold
            text = gait_text = stats = None
            error = f"internal error: the plan or gait document is not valid JSON ({exc})"
    return {
        "name": task.item.name,
        "status": "error" if text is None else "ok",
        "error": error,
        "n_faces": info["n_faces"],
        "time_s": seconds,
        "worker": worker,
        "text": text,
        "gait_text": gait_text,
        "stats": stats,
    }


def _caused_by_time_limit(exc: BaseException) -> bool:
    """Whether ``exc`` came from the time limit landing inside C code.

    An asynchronous exception raised while C code calls back into Python (a
    compiled kernel's dispatcher, say) can come out as another exception, e.g.
    ``SystemError: ... returned a result with an exception set``, with the
    :class:`TimeLimitExceeded` as its cause or context.
    """
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, TimeLimitExceeded):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def _plan_doc(task: ObjectTask, info: dict[str, Any]) -> dict[str, Any]:
    import numpy as np

    from handgrasp.ranking import plan

    poly = _load_object(task.item)
    info["n_faces"] = poly.n_faces
    info["polyhedron"] = poly
    opts = task.options
    result = plan(
        poly,
        _hand(opts.hand),
        opts.mu,
        top=opts.top,
        rng=np.random.default_rng(task.seed),
        backend=opts.backend,
        workers=1,  # the batch's parallelism is one object per Dask worker
    )
    if not opts.simulate:
        return result.to_json()
    import argparse

    from handgrasp.plan_command import capacity_and_simulation

    # The same capacity annotation and simulation as ``handgrasp plan --simulate``.
    result, extra, _ = capacity_and_simulation(
        result, argparse.Namespace(mass=None, rank_by="quality", simulate=True)
    )
    doc = result.to_json()
    doc.update(extra)
    return doc


def _gait_doc(task: ObjectTask, poly: Polyhedron) -> dict[str, Any]:
    """The object's gait document (``handgrasp.gait/1``), with the batch's goal.

    The same call as ``handgrasp gait MESH --auto --goal GOAL --seed``: the
    planner finds its own start (a reached goal or not, both are results).
    """
    import numpy as np

    from handgrasp.gait import plan_gait

    opts = task.options
    gait = plan_gait(
        poly,
        _hand(opts.hand),
        opts.mu,
        goal=str(opts.gait),
        rng=np.random.default_rng(task.seed),
    )
    return gait.to_json()


def gait_stats(doc: Mapping[str, Any]) -> dict[str, Any]:
    """Summary figures of a ``handgrasp.gait/1`` document: ``gait_reached``, ``gait_moves``."""
    return {"gait_reached": bool(doc.get("reached")), "gait_moves": len(doc.get("moves") or [])}


def _batch_block(task: ObjectTask, seconds: float, worker: str) -> dict[str, Any]:
    from handgrasp import __version__

    return {
        "schema": BATCH_BLOCK_SCHEMA,
        "object": task.item.name,
        "path": task.item.path,
        "scale": task.item.scale,
        "options": task.options.fingerprinted(),
        "seed": str(task.seed),  # a uint64 does not survive every JSON reader
        "input_sha256": task.input_sha256,
        "fingerprint": task.fingerprint,
        "time_s": seconds,
        "worker": worker,
        "handgrasp": __version__,
    }


def plan_stats(doc: Mapping[str, Any]) -> dict[str, Any]:
    """Summary figures of a ``handgrasp.plan/1`` document.

    ``n_regions`` (regions), ``n_feasible`` (ranked grasps the hand reaches),
    ``n_ranked``, ``best_quality`` and ``epsilon`` (the ``quality`` and
    ``epsilon`` entries of the best ranked grasp the hand reaches; None when
    there is none, or when the plan's quality has no ``epsilon`` entry).
    """
    ranking = list(doc.get("ranking") or [])
    feasible = [g for g in ranking if g.get("feasible")]
    best = feasible[0]["quality"] if feasible else {}
    return {
        "n_regions": len(doc.get("regions") or []),
        "n_feasible": len(feasible),
        "n_ranked": len(ranking),
        "best_quality": best.get("quality"),
        "epsilon": best.get("epsilon"),
    }


# --------------------------------------------------------------------------- #
# The summary table.
# --------------------------------------------------------------------------- #


def _summary_schema() -> pa.Schema:
    import pyarrow as pa

    return pa.schema(
        [
            ("object", pa.string()),
            ("path", pa.string()),
            ("scale", pa.float64()),
            ("n_faces", pa.int64()),
            ("status", pa.string()),
            ("error", pa.string()),
            ("n_regions", pa.int64()),
            ("n_feasible", pa.int64()),
            ("n_ranked", pa.int64()),
            ("best_quality", pa.float64()),
            ("epsilon", pa.float64()),
            ("time_s", pa.float64()),
            ("worker", pa.string()),
            ("resumed", pa.bool_()),
            ("seed", pa.uint64()),
            ("gait_reached", pa.bool_()),
            ("gait_moves", pa.int64()),
        ],
        metadata={"schema": SUMMARY_SCHEMA_NAME},
    )


def _row(task: ObjectTask, result: Mapping[str, Any], *, resumed: bool) -> dict[str, Any]:
    stats = result.get("stats") or {}
    return {
        "object": task.item.name,
        "path": task.item.path,
        "scale": task.item.scale,
        "n_faces": result.get("n_faces"),
        "status": result["status"],
        "error": result.get("error"),
        "n_regions": stats.get("n_regions"),
        "n_feasible": stats.get("n_feasible"),
        "n_ranked": stats.get("n_ranked"),
        "best_quality": stats.get("best_quality"),
        "epsilon": stats.get("epsilon"),
        "time_s": result.get("time_s"),
        "worker": result.get("worker"),
        "resumed": resumed,
        "seed": task.seed,
        "gait_reached": stats.get("gait_reached"),
        "gait_moves": stats.get("gait_moves"),
    }


def _kept_doc(path: Path, task: ObjectTask) -> dict[str, Any] | None:
    """An existing output document with the task's fingerprint, else None."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    block = doc.get("batch") if isinstance(doc, dict) else None
    if not isinstance(block, dict) or block.get("fingerprint") != task.fingerprint:
        return None
    return doc


def _kept_result(path: Path, task: ObjectTask) -> dict[str, Any] | None:
    """The result stored in an existing plan file with the task's fingerprint, else None.

    With a gait goal, the object's gait file must be there with the same
    fingerprint too (a run stopped between the two files plans the object again).
    """
    doc = _kept_doc(path, task)
    if doc is None:
        return None
    block = doc["batch"]
    stats = plan_stats(doc)
    if task.options.gait is not None:
        gait = _kept_doc(path.with_name(f"{task.item.name}{GAIT_SUFFIX}"), task)
        if gait is None:
            return None
        stats.update(gait_stats(gait))
    return {
        "status": "ok",
        "error": None,
        "n_faces": (doc.get("object") or {}).get("n_faces"),
        "time_s": block.get("time_s"),
        "worker": block.get("worker"),
        "stats": stats,
    }


def read_summary(path: str | os.PathLike[str]) -> pa.Table:
    """Read a ``summary.parquet`` written by :func:`run`.

    Raises:
        InvalidArgumentError: the file is not a handgrasp batch summary.
    """
    import pyarrow.parquet as pq

    if not _is_our_summary(Path(path)):
        raise InvalidArgumentError("summary", str(path), "not a handgrasp batch summary.parquet")
    return pq.read_table(str(path))


def _is_our_summary(path: Path) -> bool:
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(str(path)).metadata or {}
    except Exception:  # pyarrow raises several types for a file that is not Parquet
        return False
    return meta.get(b"schema", b"").startswith(b"handgrasp.")


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it into place."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _write_summary(path: Path, table: pa.Table) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    _atomic_write_bytes(path, sink.getvalue().to_pybytes())


# --------------------------------------------------------------------------- #
# The overview page.
# --------------------------------------------------------------------------- #


def render_overview_html(table: pa.Table, title: str = "handgrasp batch") -> str:
    """A self-contained HTML page of a batch summary (plotly.js inlined, no network).

    The page holds a bar chart of the grasps the hand reaches per object (the
    ranking length as a lighter bar behind; failed objects marked in red) and
    the summary table with a link to each object's plan document.
    """
    import plotly.graph_objects as go
    import plotly.offline

    from handgrasp._report_assets import PAGE_CSS, PAGE_SCRIPT, figure_json
    from handgrasp.report import REPORT_MARKER

    rows = table.to_pylist()
    names = [r["object"] for r in rows]
    ok = [r["status"] == "ok" for r in rows]
    fig = go.Figure()
    fig.add_bar(
        x=names,
        y=[r["n_ranked"] or 0 for r in rows],
        name="ranked grasps",
        marker_color="#c9ced6",
    )
    fig.add_bar(
        x=names,
        y=[r["n_feasible"] or 0 for r in rows],
        name="reached by the hand",
        marker_color=["#17803d" if good else "#b3261e" for good in ok],
        customdata=[r["error"] or "" for r in rows],
        hovertemplate="%{x}: %{y} reached<br>%{customdata}<extra></extra>",
    )
    fig.update_layout(
        barmode="overlay",
        xaxis_title="object",
        yaxis_title="grasps",
        margin={"l": 60, "r": 20, "t": 30, "b": 120},
        legend={"orientation": "h"},
    )
    n_ok = sum(ok)
    n_kept = sum(bool(r["resumed"]) for r in rows)
    header = (
        f"<h1>{html.escape(title)}</h1>\n<p class='meta'>{len(rows)} objects · {n_ok} ok · "
        f"{len(rows) - n_ok} failed · {n_kept} kept from an earlier run</p>"
    )
    figure = (
        '<div id="reached" class="figure plot"></div>\n'
        '<script type="application/json" class="hg-figure" data-target="reached">'
        f"{figure_json(fig)}</script>"
    )
    return (
        "<!DOCTYPE html>\n"
        f"{REPORT_MARKER}\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{PAGE_CSS}</style>\n"
        f'<script type="text/javascript">{plotly.offline.get_plotlyjs()}</script>\n'
        f"</head>\n<body>\n{header}\n<h2>Grasps per object</h2>\n{figure}\n"
        f"<h2>Objects</h2>\n{_overview_table(rows)}\n<script>{PAGE_SCRIPT}</script>\n"
        "</body>\n</html>\n"
    )


def _overview_table(rows: list[dict[str, Any]]) -> str:
    def num(value: Any, digits: int) -> str:
        return "" if value is None else f"{value:.{digits}f}"

    gaits = any(r.get("gait_reached") is not None for r in rows)
    head = (
        "<tr><th>object</th><th>status</th><th>faces</th><th>regions</th>"
        "<th>reached / ranked</th><th>best quality</th><th>epsilon</th>"
        + ("<th>gait</th>" if gaits else "")
        + "<th>time [s]</th><th>worker</th><th>error</th></tr>"
    )
    body = []
    for r in rows:
        gait = ""
        if gaits:
            if r.get("gait_reached") is None:
                gait = "<td></td>"
            else:
                what = "reached" if r["gait_reached"] else "not reached"
                gait = (
                    f'<td><a href="{html.escape(r["object"] + GAIT_SUFFIX)}">{what}</a>, '
                    f"{r['gait_moves']} moves</td>"
                )
        name = html.escape(r["object"])
        link = (
            f'<a href="{html.escape(r["object"] + PLAN_SUFFIX)}">{name}</a>'
            if r["status"] == "ok"
            else name
        )
        cls = "feasible" if r["status"] == "ok" else "infeasible"
        reached = "" if r["n_ranked"] is None else f"{r['n_feasible']} / {r['n_ranked']}"
        status = r["status"] + (" (kept)" if r["resumed"] else "")
        body.append(
            f'<tr class="{cls}"><td>{link}</td><td class="verdict">{html.escape(status)}</td>'
            f'<td class="num">{"" if r["n_faces"] is None else r["n_faces"]}</td>'
            f'<td class="num">{"" if r["n_regions"] is None else r["n_regions"]}</td>'
            f'<td class="num">{reached}</td><td class="num">{num(r["best_quality"], 3)}</td>'
            f'<td class="num">{num(r["epsilon"], 4)}</td>{gait}'
            f'<td class="num">{num(r["time_s"], 2)}</td>'
            f"<td>{html.escape(r['worker'] or '')}</td>"
            f'<td class="reasons">{html.escape(r["error"] or "")}</td></tr>'
        )
    return f"<table>\n{head}\n" + "\n".join(body) + "\n</table>"


# --------------------------------------------------------------------------- #
# The batch.
# --------------------------------------------------------------------------- #

#: ``progress(row, done, total)``: called on the client after each object.
Progress = Callable[[Mapping[str, Any], int, int], None]


def run(
    inputs: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    client: Any = None,
    *,
    scale: float = 1.0,
    mu: float = DEFAULT_MU,
    hand: str | os.PathLike[str] = "allegro_right",
    top: int = DEFAULT_TOP,
    seed: int = 0,
    backend: str = "pinocchio",
    time_limit: float | None = None,
    simulate: bool = False,
    gait: str | None = None,
    workers: int | None = None,
    allowed_failures: int | None = None,
    force: bool = False,
    progress: Progress | None = None,
    on_client: Callable[[Any], None] | None = None,
) -> pa.Table:
    """Plan every input object as a Dask task; write the outputs; return the summary.

    Parameters
    ----------
    inputs : path-like or sequence of path-like
        Mesh files, folders, list files or built-in names (:func:`collect_inputs`).
    out : path-like
        Output folder (created if missing).
    client : distributed.Client, optional
        The cluster to use. Default: a ``LocalCluster`` of ``workers``
        processes with one thread each, on 127.0.0.1, closed at the end.
    scale : float
        Mesh units to metres, for objects without a scale of their own.
    mu, hand, top, backend
        As for :func:`~handgrasp.ranking.plan` (``hand``: a name or a
        ``hand.toml`` path). Each object's IK runs in its task's process.
    seed : int
        Batch seed (>= 0); object ``name`` uses :func:`object_seed` of it.
    time_limit : float, optional
        Per-object limit [s]; an object still planning then is ``error``.
    simulate : bool
        Also annotate load capacities (default mass: 500 kg/m^3 x the mesh
        volume) and run the MuJoCo hold and lift tests of the reached grasps;
        the plan documents then carry ``capacity`` and ``simulation``.
    gait : str, optional
        A gait goal, ``cycle`` or ``cycle:K``: each object's gait
        (:func:`~handgrasp.gait.plan_gait` from its own start, the object's
        seed) is written to ``<object>.gait.json`` and summarised in the
        ``gait_reached`` and ``gait_moves`` columns (null without a goal).
    workers : int, optional
        Worker processes of the ``LocalCluster`` (default ``os.cpu_count()``);
        only without ``client``.
    allowed_failures : int, optional
        Worker deaths an object may cause before it is ``error``
        (``distributed.scheduler.allowed-failures``; Dask's default 3); only
        without ``client`` (a running scheduler keeps its own setting).
    force : bool
        Replace output files handgrasp did not write.
    progress : callable, optional
        ``progress(row, done, total)`` after each object, kept ones included.
    on_client : callable, optional
        Called with the client before the tasks are submitted (the CLI prints
        the dashboard address).

    Returns
    -------
    pyarrow.Table
        One row per input, in input order; the columns of ``summary.parquet``:
        object, path, scale, n_faces, status (``ok``/``error``), error,
        n_regions, n_feasible, n_ranked, best_quality, epsilon, time_s, worker,
        resumed (kept from an earlier run), seed, gait_reached, gait_moves.

    Raises
    ------
    InvalidArgumentError, HandModelError, OutputFileError
        Bad inputs or options, or an output file that must not be replaced;
        raised before any task is submitted.
    """
    items = collect_inputs(inputs, scale)
    options, _ = _validated_options(mu, hand, top, seed, backend, time_limit, simulate, gait)
    if client is not None and (workers is not None or allowed_failures is not None):
        which = "workers" if workers is not None else "allowed_failures"
        raise InvalidArgumentError(
            which,
            workers if workers is not None else allowed_failures,
            "only for the LocalCluster run() starts; a given client's cluster keeps its own",
        )
    if workers is not None and not _is_int(workers, 1):
        raise InvalidArgumentError("workers", workers, "a positive integer")
    if allowed_failures is not None and not _is_int(allowed_failures, 0):
        raise InvalidArgumentError("allowed_failures", allowed_failures, "an integer >= 0")
    out_dir = Path(out)
    summary_path = out_dir / SUMMARY_FILE
    overview_path = out_dir / OVERVIEW_FILE
    tasks: list[ObjectTask] = []
    for item in items:
        digest = input_digest(item)
        tasks.append(
            ObjectTask(
                item,
                options,
                object_seed(options.seed, item.name),
                fingerprint(item, options, digest),
                digest,
            )
        )
    if _check_output_folder(out_dir):
        # Files already there are replaced only if handgrasp wrote them (or with force).
        if summary_path.exists() and not force and not _is_our_summary(summary_path):
            raise InvalidArgumentError(
                "out",
                str(summary_path),
                "the file exists and is not a handgrasp batch summary; choose another folder "
                "or pass --force to replace it",
            )
        check_output_path(overview_path, force=force)
        for task in tasks:
            check_output_path(out_dir / f"{task.item.name}{PLAN_SUFFIX}", force=force)
            if options.gait is not None:
                check_output_path(out_dir / f"{task.item.name}{GAIT_SUFFIX}", force=force)
    else:
        try:
            out_dir.mkdir(parents=True)
        except OSError as exc:
            raise InvalidArgumentError("out", str(out_dir), f"cannot create it ({exc})") from None

    rows: dict[str, dict[str, Any]] = {}
    pending: list[ObjectTask] = []
    for task in tasks:
        _remove_stale_temporaries(out_dir, task.item.name)
        kept = _kept_result(out_dir / f"{task.item.name}{PLAN_SUFFIX}", task)
        if kept is None:
            pending.append(task)
            continue
        rows[task.item.name] = _row(task, kept, resumed=True)
        if progress is not None:
            progress(rows[task.item.name], len(rows), len(tasks))
    if pending:
        _run_tasks(
            pending,
            out_dir,
            client,
            (workers, allowed_failures),
            rows,
            len(tasks),
            progress,
            on_client,
        )

    import pyarrow as pa

    table = pa.Table.from_pylist([rows[t.item.name] for t in tasks], schema=_summary_schema())
    try:
        _write_summary(summary_path, table)
    except OSError as exc:
        raise OutputFileError(str(summary_path), str(exc)) from None
    _write_text(overview_path, render_overview_html(table))
    return table


def _write_text(path: Path, text: str) -> None:
    try:
        atomic_write_text(path, text)
    except OSError as exc:  # a full disk, a folder made read-only meanwhile, ...
        raise OutputFileError(str(path), str(exc)) from None


def _is_int(value: Any, least: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= least


def _check_output_folder(out_dir: Path) -> bool:
    """True if the output folder exists (and is a writable folder), False if not yet.

    Raises:
        InvalidArgumentError: the path is a file, or a folder handgrasp cannot write to.
    """
    if not out_dir.exists():
        return False
    if not out_dir.is_dir():
        raise InvalidArgumentError("out", str(out_dir), "exists and is not a folder")
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise InvalidArgumentError("out", str(out_dir), "the folder is not writable")
    return True


def _remove_stale_temporaries(out_dir: Path, name: str) -> None:
    """Temporary files a killed run left for this object (never read, just clutter)."""
    for suffix in (PLAN_SUFFIX, GAIT_SUFFIX):
        for tmp in out_dir.glob(f".{name}{suffix}.*.tmp"):
            with contextlib.suppress(OSError):
                tmp.unlink()


def _task_key(task: ObjectTask) -> str:
    return f"handgrasp-plan-{task.item.name}-{task.fingerprint[:16]}"


def _run_tasks(
    pending: list[ObjectTask],
    out_dir: Path,
    client: Any,
    cluster_options: tuple[int | None, int | None],
    rows: dict[str, dict[str, Any]],
    total: int,
    progress: Progress | None,
    on_client: Callable[[Any], None] | None,
) -> None:
    from distributed import as_completed

    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(_local_client(*cluster_options))
        if on_client is not None:
            on_client(client)
        window = _Window(client)
        queue = list(reversed(pending))
        running: dict[Any, ObjectTask] = {}
        done = as_completed()

        def refill() -> None:
            while queue and len(running) < window.size():
                task = queue.pop()
                fut = client.submit(plan_object, task, key=_task_key(task))
                running[fut] = task
                done.add(fut)

        try:
            refill()
            for fut in done:
                task = running.pop(fut)
                result = _future_result(fut, task)
                if result["text"] is not None:
                    _write_text(out_dir / f"{task.item.name}{PLAN_SUFFIX}", result["text"])
                if result.get("gait_text") is not None:
                    _write_text(out_dir / f"{task.item.name}{GAIT_SUFFIX}", result["gait_text"])
                rows[task.item.name] = _row(task, result, resumed=False)
                if progress is not None:
                    progress(rows[task.item.name], len(rows), total)
                fut.release()
                refill()
        finally:
            # Interrupted (Ctrl-C, a failed write): objects in flight are lost, nothing else.
            if running:
                client.cancel(list(running))


class _Window:
    """How many objects to have submitted at once: the cluster's worker threads.

    One object per thread keeps the scheduler from assigning a second object
    to a busy worker (where a worker death would fail it too, and where it
    would wait while another worker idles), and bounds what an interrupted
    batch loses. The count follows the cluster as workers come and go; it is
    asked of the scheduler at most once per :attr:`REFRESH_S`.
    """

    REFRESH_S = 1.0

    def __init__(self, client: Any) -> None:
        self.client = client
        self.value = 1
        self.when = -math.inf

    def size(self) -> int:
        now = time.monotonic()
        if now - self.when >= self.REFRESH_S:
            self.value = max(1, sum(self.client.nthreads().values()))
            self.when = now
        return self.value


def _future_result(fut: Any, task: ObjectTask) -> dict[str, Any]:
    """The task's result, or an ``error`` result for what Dask itself reports."""
    from distributed import KilledWorker

    try:
        return dict(fut.result())
    except KilledWorker as exc:
        last = getattr(exc.last_worker, "address", exc.last_worker)
        error = (
            f"the worker process died while planning it (last on {last}; Dask gave up after "
            f"{exc.allowed_failures + 1} worker deaths)"
        )
        worker = str(last)
    except Exception as exc:  # cancelled, lost scheduler, unpicklable result, ...
        error = f"Dask could not run the task: {type(exc).__name__}: {exc}"
        worker = None
    return {
        "name": task.item.name,
        "status": "error",
        "error": error,
        "n_faces": None,
        "time_s": None,
        "worker": worker,
        "text": None,
        "stats": None,
    }


@contextlib.contextmanager
def _local_client(workers: int | None, allowed_failures: int | None) -> Iterator[Any]:
    """A ``LocalCluster`` of single-threaded worker processes on 127.0.0.1, and its client."""
    import dask
    from distributed import Client, LocalCluster

    n = int(workers) if workers is not None else max(1, os.cpu_count() or 1)
    config: dict[str, Any] = {}
    if allowed_failures is not None:
        config["distributed.scheduler.allowed-failures"] = int(allowed_failures)
    with dask.config.set(config):
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
        )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()
