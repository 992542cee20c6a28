"""Sampled fingertip workspaces: where one finger's pad can touch, palm held still.

For each finger of a hand, :class:`FingerTable` holds a grid over the
finger's joint limits (``steps`` values per joint, limits included) with, per
grid point, the fingertip sphere centre and the pad axis in the frame of the
palm (the URDF root link). The table is computed by a batched forward
kinematics of the finger's serial chain, read from the Pinocchio model (joint
placements, revolute axes, tip frame placement); the test suite checks it
against yourdfpy's forward kinematics of the same URDF.

:meth:`FingerTable.screen` answers, for many contacts at once, whether the
finger can touch a contact ``P`` with outward normal ``n`` with the palm
where it is: some grid point puts the sphere centre within ``radius`` of
``P + r n`` with the pad axis inside the friction cone about ``-n``. It is a
screen, not a verdict: the grid is coarse (about 1 cm between neighbouring
tip positions at 12 steps per joint) and collisions are not looked at; the
IK decides. The grid point it returns is a good start for that IK.

The screen is compiled with numba where it is installed
(:mod:`handgrasp.ik._finger_jit`, over the sphere centres binned once per
finger and radius); with ``HANDGRASP_JIT=0`` a k-d tree finds the
neighbours. The two give the same answers bit for bit.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from handgrasp._fc3 import compiled
from handgrasp.hands import Hand

__all__ = ["FingerTable"]

#: Grid values per joint.
DEFAULT_STEPS = 12
#: :meth:`FingerTable.screen` skips the k-nearest query of the contacts that have no
#: sphere centre within ``radius`` (:func:`_no_centre_within`; the same answer).
PRE_TEST = True


def _axis_of(joint: Any) -> np.ndarray:
    """Unit rotation axis of a revolute Pinocchio joint model."""
    name = joint.shortname()
    fixed = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0)}
    fixed["JointModelRZ"] = (0.0, 0.0, 1.0)
    if name in fixed:
        return np.array(fixed[name])
    if name == "JointModelRevoluteUnaligned":
        axis = np.array(joint.extract().axis, dtype=float)
        return axis / np.linalg.norm(axis)
    raise ValueError(f"finger joint of type {name} is not revolute")


#: Rows of one BLAS product in :func:`_times`: small enough that OpenBLAS runs each
#: product on one thread (its threads made one (3 n, 3) x (3, 3) product about 20x
#: slower on a busy 2-core machine; n = 20 736 rows per finger grid).
_BLAS_ROWS = 8192


#: Largest ``m n k`` of an (m, k) x (k, n) product that OpenBLAS runs on one thread
#: (its dgemm threshold, 65 536 x 4). Above it, on a busy 2-core machine, its threads
#: made an (80, 3) x (3, 3 072) product of :func:`_lowest_heights` about 20x slower
#: (48 ms against 2.6 ms) for the same values.
_BLAS_SINGLE = 262_144


def _times(rot: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """``rot[i] @ mat`` for a stack (n, 3, 3) and one (3, 3) matrix.

    BLAS products of the stacked rows, :data:`_BLAS_ROWS` at a time (each row's
    result is the same as in one product of all rows).
    """
    flat = rot.reshape(-1, 3)
    out = np.empty_like(flat)
    for a in range(0, len(flat), _BLAS_ROWS):
        np.matmul(flat[a : a + _BLAS_ROWS], mat, out=out[a : a + _BLAS_ROWS])
    return out.reshape(rot.shape)


def _cross_matrix(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cross-product matrix K of ``axis`` and K^2 (the Rodrigues terms of :func:`_turn`)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return k, k @ k


def _turn(
    rot: np.ndarray,
    axis: np.ndarray,
    theta: np.ndarray,
    cross: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """``rot[i] @ R(axis, theta[i])`` by Rodrigues: R = I + sin K + (1 - cos) K^2.

    ``cross``: :func:`_cross_matrix` of ``axis`` when the caller has it.
    """
    k, kk = _cross_matrix(axis) if cross is None else cross
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return rot + s * _times(rot, k) + (1.0 - c) * _times(rot, kk)


@dataclass(frozen=True)
class _Finger:
    joints: np.ndarray  # (n, 4) joint values, in the finger's chain order (palm first)
    q_index: np.ndarray  # (4,) index of each chain joint in q[7:]
    centres: np.ndarray  # (n, 3) sphere centres, palm frame
    axes: np.ndarray  # (n, 3) pad axes, palm frame
    skeleton: np.ndarray  # (n, s, 3) joint origins, tip centre and midpoints, palm frame
    tree: Any  # cKDTree on centres
    ball_centre: np.ndarray  # (3,) centre of a ball holding every grid centre
    ball_radius: float
    tip_node: int  # index of the tip centre among the skeleton points
    # Pre-test of :meth:`FingerTable.screen`: a grid of cubes of side CELL_M over the
    # bounding cube of the ball (plus CELL_MARGIN_M), with the distance from each cube's
    # centre to the nearest sphere centre, filled on first use (NaN until then).
    cell_origin: np.ndarray  # (3,) corner of the cube grid
    cell_shape: tuple[int, int, int]
    cell_gap: np.ndarray  # (cells,) nearest-centre distance of each cube's centre, or NaN
    # The compiled screen's bins of the sphere centres, per radius (:func:`_bins`),
    # made on first use.
    bins: dict[float, _Bins]
    # Largest |x| + |y| + |z| of a skeleton point [m] (bounds the plane heights' rounding).
    skeleton_l1: float


@dataclass(frozen=True)
class _Bins:
    """The sphere centres binned into cubes of side ``radius / CELLS_PER_RADIUS``
    (times :data:`BIN_SLACK`), their pad axes into :data:`PAD_BINS` direction bins,
    and the cube offsets a screen visits."""

    binned: np.ndarray  # (n, 3) sphere centres, in cube order
    binned_axes: np.ndarray  # (n, 3) their pad axes
    binned_bin: np.ndarray  # (n,) their pad-axis bins
    order: np.ndarray  # (n,) their grid indices
    cell_start: np.ndarray  # (cells + 1,) where each cube's run of ``binned`` begins
    cell_mask: np.ndarray  # (cells,) bit mask of the pad-axis bins in each cube
    near_mask: np.ndarray  # (cells,) the same of the cubes a screen visits from each cube
    bin_start: np.ndarray  # (cells, PAD_BINS + 1) where each bin's run begins in a cube's
    origin: np.ndarray  # (3,) corner of cube (0, 0, 0)
    inv_side: float
    side2: float  # squared side [m^2]
    dims: np.ndarray  # (3,) cubes per axis
    visit: np.ndarray  # (v, 3) offsets of the cubes within the radius of a cube
    visit_lb: np.ndarray  # (v,) least squared distance [side^2] between two such cubes
    present: np.ndarray  # (b,) the pad-axis bins that hold axes
    bin_centres: np.ndarray  # (PAD_BINS, 3) unit centre of each pad-axis bin
    rho: np.ndarray  # (PAD_BINS,) the angle within which a bin's axes lie about its centre
    axis_max: float  # largest pad-axis norm


#: The compiled screen's cubes per screen radius along an axis.
CELLS_PER_RADIUS = 1
#: Its cubes are this much larger, so that two points less than the radius apart
#: are at most ``CELLS_PER_RADIUS`` cubes apart along each axis despite rounding.
BIN_SLACK = 1.0001
#: Largest number of cubes along an axis of the grid's bounding box.
MAX_CUBES = 64
#: Radii whose bins a finger keeps (the plan screens at one or two).
BINS_KEPT = 4
#: Pad-axis bins per face of the cube map (the compiled screen's direction bins:
#: 6 faces of ``PAD_SPLIT`` x ``PAD_SPLIT``, at most 62 for an int64 mask).
PAD_SPLIT = 3
PAD_BINS = 6 * PAD_SPLIT * PAD_SPLIT


def _pad_bin(axes: np.ndarray) -> np.ndarray:
    """Cube-map bin (n,) of directions (n, 3): the face of the largest component, then a
    ``PAD_SPLIT`` x ``PAD_SPLIT`` grid of the other two over it."""
    big = np.argmax(np.abs(axes), axis=1)
    rows = np.arange(len(axes))
    top = axes[rows, big]
    face = 2 * big + (top < 0)
    other = np.stack([axes[rows, (big + 1) % 3], axes[rows, (big + 2) % 3]], axis=1)
    uv = other / np.abs(top)[:, None]
    cell = np.clip(np.floor((uv + 1.0) * 0.5 * PAD_SPLIT), 0, PAD_SPLIT - 1).astype(np.int64)
    return (face * PAD_SPLIT + cell[:, 0]) * PAD_SPLIT + cell[:, 1]


def _bins(centres: np.ndarray, axes: np.ndarray, radius: float) -> _Bins:
    """Bin ``centres`` (n, 3) into cubes of a fraction of ``radius`` [m], ``axes`` by direction."""
    # No finer than MAX_CUBES along the longest side (a tiny radius needs no more).
    extent = float((centres.max(axis=0) - centres.min(axis=0)).max())
    side = max(float(radius) * BIN_SLACK / CELLS_PER_RADIUS, extent / MAX_CUBES, 1e-12)
    inv_side = 1.0 / side
    origin = centres.min(axis=0) - side
    cell = np.floor((centres - origin) * inv_side).astype(np.int64)
    dims = cell.max(axis=0) + 2
    flat = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    pad = _pad_bin(axes)
    # By cube, then pad-axis bin within a cube (then grid index).
    order = np.lexsort((pad, flat))
    cells = int(np.prod(dims))
    start = np.searchsorted(flat[order], np.arange(cells + 1))
    key = flat[order] * (PAD_BINS + 1) + pad[order]
    bin_start = np.searchsorted(key, np.arange(cells * (PAD_BINS + 1) + 1))
    bin_start = bin_start[:-1].reshape(cells, PAD_BINS + 1)
    span = range(-CELLS_PER_RADIUS, CELLS_PER_RADIUS + 1)
    visit = np.array(list(itertools.product(span, span, span)), dtype=np.int64)
    lb = (np.maximum(np.abs(visit) - 1, 0) ** 2).sum(axis=1).astype(float)
    by = np.lexsort((np.abs(visit).sum(axis=1), lb))
    mask = np.zeros(cells, dtype=np.int64)
    np.bitwise_or.at(mask, flat, np.left_shift(1, pad))
    cube = mask.reshape(*dims)
    grown = np.zeros_like(cube)
    reach = CELLS_PER_RADIUS
    wide = np.pad(cube, reach)
    for ox, oy, oz in visit:
        grown |= wide[
            reach + ox : reach + ox + dims[0],
            reach + oy : reach + oy + dims[1],
            reach + oz : reach + oz + dims[2],
        ]
    # Each bin's centre: its axes' mean direction; its angle: the largest to one of them
    # (plus 1e-6 rad for rounding).
    unit = axes / np.linalg.norm(axes, axis=1)[:, None]
    mid = np.zeros((PAD_BINS, 3))
    np.add.at(mid, pad, unit)
    size = np.linalg.norm(mid, axis=1)
    mid = np.where(size[:, None] > 0, mid / np.where(size > 0, size, 1.0)[:, None], [1, 0, 0])
    rho = np.zeros(PAD_BINS)
    np.maximum.at(rho, pad, np.arccos(np.clip(np.sum(unit * mid[pad], axis=1), -1.0, 1.0)))
    rho = np.minimum(rho + 1e-6, math.pi)
    return _Bins(
        np.ascontiguousarray(centres[order]), np.ascontiguousarray(axes[order]),
        pad[order].astype(np.int64), order.astype(np.int64), start.astype(np.int64), mask,
        grown.reshape(-1), np.ascontiguousarray(bin_start.astype(np.int64)),
        origin, inv_side, side * side, dims.astype(np.int64),
        np.ascontiguousarray(visit[by]), lb[by], np.unique(pad).astype(np.int64),
        np.ascontiguousarray(mid), rho, float(np.linalg.norm(axes, axis=1).max()),
    )  # fmt: skip


#: Palm poses whose planes :meth:`FingerTable.screen` keeps in the palm frame.
_POSE_MEMO = 16
_EPS = float(np.finfo(float).eps)
_NO_POINTS = np.empty((0, 3))
_NO_NORMALS = np.empty((0, 1, 3))
_NO_OFFSETS = np.empty((0, 1))

#: Relative width [of the squared radius or clearance] within which the compiled
#: screen leaves a contact to the k-d tree (two candidates' squared distances, or
#: one and the bound, too close for the tree's order to be certain).
TIE_REL = 1e-9


#: Side [m] of the cubes of the screen's pre-test (:func:`_no_centre_within`).
CELL_M = 0.004
#: The pre-test's cubes cover the grid's bounding ball plus this [m] on every side.
CELL_MARGIN_M = 0.02


def _cells(mid: np.ndarray, reach: float) -> tuple[np.ndarray, tuple[int, int, int], np.ndarray]:
    """The pre-test's cube grid about a ball (centre ``mid``, radius ``reach``), unfilled."""
    half = reach + CELL_MARGIN_M
    n = math.ceil(2.0 * half / CELL_M)
    gap = np.full(n**3, np.nan)
    return np.asarray(mid, dtype=float) - half, (n, n, n), gap


def _no_centre_within(f: _Finger, local_c: np.ndarray, radius: float) -> np.ndarray:
    """Mask of the points (m, 3) that certainly have no sphere centre within ``radius``.

    A point in a cube whose centre is ``gap`` from the nearest sphere centre is at
    least ``gap - CELL_M sqrt(3) / 2`` from every sphere centre (the triangle
    inequality); the points outside the cube grid are never in the mask. The
    cubes' distances are computed once per finger, for the cubes points fall in.
    """
    cell = np.floor((local_c - f.cell_origin) / CELL_M).astype(np.int64)
    inside = np.all((cell >= 0) & (cell < np.array(f.cell_shape)), axis=1)
    out = np.zeros(len(local_c), dtype=bool)
    if not inside.any():
        return out
    flat = np.ravel_multi_index(tuple(cell[inside].T), f.cell_shape)
    unknown = np.unique(flat[np.isnan(f.cell_gap[flat])])
    if len(unknown):
        centres = (
            f.cell_origin
            + (np.column_stack(np.unravel_index(unknown, f.cell_shape)) + 0.5) * CELL_M
        )
        f.cell_gap[unknown] = f.tree.query(centres, k=1)[0]
    # 1e-9 m of slack for rounding: a point passed on is screened as before.
    out[inside] = f.cell_gap[flat] - 0.5 * math.sqrt(3.0) * CELL_M > radius + 1e-9
    return out


def _grid_test(
    f: _Finger, safe: np.ndarray, good: np.ndarray, test: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """``test`` of the skeletons of the grid points still ``good``, as a mask like ``safe``.

    ``test`` takes skeletons (u, s, 3) and returns a bool per grid point (u,);
    each grid point is tested once however many contacts it serves.
    """
    used = np.unique(safe[good])
    passed = np.zeros(len(f.centres), dtype=bool)
    if len(used):
        passed[used] = test(f.skeleton[used])
    return passed[safe]


def _lowest_heights(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Per point (n, 3), the least over pieces of the largest ``n_f . x - d_f`` over its planes.

    ``normals`` (k, f, 3) and ``offsets`` (k, f) as from :meth:`FingerTable._stacked`;
    the points go through in blocks whose product stays on one OpenBLAS thread
    (:data:`_BLAS_SINGLE`; each height is the same as in one product of all points).
    """
    flat_n, flat_off = normals.reshape(-1, 3).T, offsets.reshape(-1)
    block = max(1, _BLAS_SINGLE // (3 * max(1, flat_off.size)))
    low = np.empty(len(points))
    for a in range(0, len(points), block):
        h = (points[a : a + block] @ flat_n - flat_off).reshape(-1, *offsets.shape)
        low[a : a + block] = h.max(axis=2).min(axis=1)
    return low


class FingerTable:
    """Per-finger grids of sphere centres and pad axes in the palm frame."""

    def __init__(self, pm: Any, steps: int = DEFAULT_STEPS) -> None:
        self.roles = tuple(pm.roles)
        self.radii = np.asarray(pm.radii, dtype=float)
        self.steps = int(steps)
        self._pm = pm
        # Built on first use, per finger (a finger's grid takes about 40 ms).
        self._fingers: dict[str, _Finger] = {}
        #: The last ``planes`` given to :meth:`screen` and their stacked arrays.
        self._planes_memo: tuple[object, np.ndarray, np.ndarray] | None = None
        #: (id(planes), palm pose) -> (planes, its planes in the palm frame, their scales).
        self._pose_memo: dict[tuple[int, bytes, bytes], tuple[object, Any, Any]] = {}
        #: Finger index -> its chain's constants (:meth:`_links`).
        self._link_memo: dict[int, tuple[list[tuple[Any, ...]], np.ndarray, np.ndarray]] = {}

    def _finger(self, role: str) -> _Finger:
        if role not in self._fingers:
            self._fingers[role] = self._build(self.roles.index(role))
        return self._fingers[role]

    def _chain(self, i: int) -> list[int]:
        model = self._pm.model
        chain = []
        joint = int(model.frames[self._pm.tip_frames[i]].parentJoint)
        while joint > 1:
            chain.append(joint)
            joint = int(model.parents[joint])
        return chain[::-1]

    def _links(self, i: int) -> tuple[list[tuple[Any, ...]], np.ndarray, np.ndarray]:
        """Finger ``i``'s chain as read from the model, once per finger: per joint its
        placement's translation and rotation, its axis and :func:`_cross_matrix`; the
        tip frame's translation and its pad axis in the last joint's frame.

        :meth:`skeleton` runs :meth:`_fk` on one configuration per call, where
        reading these off the Pinocchio model cost more than the arithmetic.
        """
        hit = self._link_memo.get(i)
        if hit is not None:
            return hit
        model = self._pm.model
        links: list[tuple[Any, ...]] = []
        for j in self._chain(i):
            place = model.jointPlacements[j]
            axis = _axis_of(model.joints[j])
            links.append(
                (
                    np.array(place.translation, dtype=float),
                    np.array(place.rotation, dtype=float),
                    axis,
                    _cross_matrix(axis),
                )
            )
        tip = model.frames[self._pm.tip_frames[i]].placement
        tip_axis = np.asarray(tip.rotation) @ np.asarray(self._pm.pad_axes[i], dtype=float)
        hit = self._link_memo[i] = (links, np.array(tip.translation, dtype=float), tip_axis)
        return hit

    def _fk(self, i: int, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sphere centres (n, 3), pad axes (n, 3) and skeleton points (n, s, 3), palm frame.

        The skeleton is the finger's joint origins after the first, the tip
        centre, and three points evenly inside each segment between them.
        """
        links, tip_translation, tip_axis = self._links(i)
        n = len(values)
        rot = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        pos = np.zeros((n, 3))
        origins = []
        for k, (translation, rotation, axis, cross) in enumerate(links):
            pos = pos + rot @ translation
            if k > 0:
                origins.append(pos)
            rot = _times(rot, rotation)
            rot = _turn(rot, axis, values[:, k], cross)
        centres = pos + rot @ tip_translation
        axes = rot @ tip_axis
        nodes = [*origins, centres]
        between = [u + t * (v - u) for u, v in itertools.pairwise(nodes) for t in (0.25, 0.5, 0.75)]
        return centres, axes, np.stack(nodes + between, axis=1)

    def _build(self, i: int) -> _Finger:
        model = self._pm.model
        q_index = np.array([model.joints[j].idx_q - 7 for j in self._chain(i)])
        lo = np.asarray(model.lowerPositionLimit)[q_index + 7]
        hi = np.asarray(model.upperPositionLimit)[q_index + 7]
        grids = [np.linspace(a, b, self.steps) for a, b in zip(lo, hi, strict=True)]
        values = np.stack(np.meshgrid(*grids, indexing="ij"), axis=-1).reshape(-1, len(q_index))
        centres, axes, skeleton = self._fk(i, values)
        mid = 0.5 * (centres.min(axis=0) + centres.max(axis=0))
        reach = float(np.linalg.norm(centres - mid, axis=1).max())
        tip_node = len(q_index) - 1  # joint origins after the first, then the tip centre
        origin, shape, gap = _cells(mid, reach)
        l1 = float(np.abs(skeleton).sum(axis=2).max())
        return _Finger(
            values, q_index, centres, axes, skeleton, cKDTree(centres), mid, reach, tip_node,
            origin, shape, gap, {}, l1,
        )  # fmt: skip

    def skeleton(self, role: str, joints: np.ndarray) -> np.ndarray:
        """Skeleton points (s, 3) of finger ``role`` at chain joints ``joints``, palm frame."""
        return self._fk(self.roles.index(role), np.asarray(joints, dtype=float)[None])[2][0]

    @staticmethod
    def for_hand(hand: Hand) -> FingerTable:
        """The cached table of ``hand``."""

        def build() -> FingerTable:
            from handgrasp.ik.pinocchio_backend import PinocchioHandModel

            return FingerTable(PinocchioHandModel.for_hand(hand))

        return hand.cached("finger-table", build)

    def samples(self, role: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid joint values (n, 4) in chain order, sphere centres and pad axes (n, 3)."""
        f = self._finger(role)
        return f.joints, f.centres, f.axes

    def screen(
        self,
        role: str,
        palm_rotation: np.ndarray,
        palm_position: np.ndarray,
        points: np.ndarray,
        normals: np.ndarray,
        alpha: float,
        *,
        radius: float = 0.016,
        neighbours: int = 24,
        avoid: np.ndarray | None = None,
        clearance: float = 0.032,
        planes: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
        body_clearance: float = 0.01,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Which contacts finger ``role`` can touch with the palm fixed.

        Parameters
        ----------
        role : str
            The finger.
        palm_rotation, palm_position : np.ndarray, shapes (3, 3) and (3,)
            The palm pose in the object frame.
        points, normals : np.ndarray, shape (m, 3)
            Contacts [m] and outward unit normals, object frame.
        alpha : float
            Friction-cone half-angle [rad]; the pad axis must be within it of ``-n``.
        radius : float
            Largest sphere-centre miss [m] of a grid point that counts.
        neighbours : int
            Grid points looked at per contact (nearest first).
        avoid : np.ndarray, shape (k, 3), optional
            Points of the other fingers [m], palm frame (see :meth:`skeleton`);
            grid points whose skeleton comes closer than ``clearance`` to one
            of them do not count (a proxy for finger-finger collisions).
        planes : sequence of (normals (f, 3), offsets (f,)), optional
            The object as convex pieces, each given by its face planes in the
            object frame (``n . x = d`` on a face, ``n`` outward): the faces of
            a convex object, or the pieces of a convex decomposition. The
            height of a point is ``min over pieces of max_f n_f . x - d_f``
            (minus the depth inside the object, a lower bound of the distance
            outside it). Grid points with a skeleton point other than the tip
            centre lower than ``body_clearance`` do not count: the finger's
            links would enter the object (the Allegro's links are 19.6 mm
            thick).

        Returns
        -------
        ok : np.ndarray of bool, shape (m,)
        miss : np.ndarray, shape (m,)
            Sphere-centre distance [m] of the best qualifying grid point (inf if none).
        joints : np.ndarray, shape (m, 4)
            Its joint values in chain order (NaN where none qualifies).
        """
        f = self._finger(role)
        r = self.radii[self.roles.index(role)]
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        nrm = np.asarray(normals, dtype=float).reshape(-1, 3)
        rot_t = np.asarray(palm_rotation, dtype=float).T
        local_c = (pts + r * nrm - palm_position) @ rot_t.T
        local_d = -nrm @ rot_t.T
        local_planes, scale = None, (0.0, 0.0)
        if planes is not None:
            local_planes, scale = self._palm_planes(planes, rot_t, palm_position)
        k = min(int(neighbours), len(f.centres))
        args = (alpha, radius, k, avoid, clearance, local_planes, body_clearance)
        kernels = compiled("ik._finger_jit")
        if kernels is None or not len(pts) or k < 1:
            return self._screen_numpy(f, local_c, local_d, *args)
        return self._screen_compiled(kernels, f, local_c, local_d, *args, scale)

    def _palm_planes(
        self,
        planes: Sequence[tuple[np.ndarray, np.ndarray]],
        rot_t: np.ndarray,
        palm_position: np.ndarray,
    ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[float, float]]:
        """The stacked planes in the palm frame, and their largest |normal component| and
        |offset| (for the compiled screen's rounding margin).

        Kept for the last :data:`_POSE_MEMO` palm poses of the same ``planes`` object
        (a palm pose is screened many times; the same arrays, computed once).
        """
        pos = np.asarray(palm_position, dtype=float)
        key = (id(planes), rot_t.tobytes(), pos.tobytes())
        hit = self._pose_memo.get(key)
        if hit is not None and hit[0] is planes:
            return hit[1], hit[2]
        pn, off = self._stacked(planes)
        flat = pn.reshape(-1, 3)
        shift = off - (flat @ pos).reshape(off.shape)
        local = ((flat @ rot_t.T).reshape(pn.shape), shift)
        scale = (float(np.abs(local[0]).max()), float(np.abs(shift).max()))
        if len(self._pose_memo) >= _POSE_MEMO:
            self._pose_memo.pop(next(iter(self._pose_memo)))
        self._pose_memo[key] = (planes, local, scale)
        return local, scale

    @staticmethod
    def _screen_numpy(
        f: _Finger,
        local_c: np.ndarray,
        local_d: np.ndarray,
        alpha: float,
        radius: float,
        k: int,
        avoid: np.ndarray | None,
        clearance: float,
        planes: tuple[np.ndarray, np.ndarray] | None,
        body_clearance: float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`screen` of contacts already in the palm frame, with the k-d tree."""
        ok = np.zeros(len(local_c), dtype=bool)
        miss = np.full(len(local_c), np.inf)
        joints = np.full((len(local_c), f.joints.shape[1]), np.nan)
        # Contacts outside the grid's bounding ball (plus radius) cannot qualify, nor
        # those with no sphere centre within radius (the cube pre-test).
        live = np.flatnonzero(
            np.linalg.norm(local_c - f.ball_centre, axis=1) <= f.ball_radius + radius
        )
        if PRE_TEST and len(live):
            live = live[~_no_centre_within(f, local_c[live], radius)]
        if not len(live):
            return ok, miss, joints
        sub_ok, sub_miss, sub_joints = FingerTable._query(
            f, local_c[live], local_d[live], alpha, radius, k, avoid, clearance, planes,
            body_clearance,
        )  # fmt: skip
        ok[live], miss[live], joints[live] = sub_ok, sub_miss, sub_joints
        return ok, miss, joints

    @staticmethod
    def _screen_compiled(
        kernels: Any,
        f: _Finger,
        local_c: np.ndarray,
        local_d: np.ndarray,
        alpha: float,
        radius: float,
        k: int,
        avoid: np.ndarray | None,
        clearance: float,
        planes: tuple[np.ndarray, np.ndarray] | None,
        body_clearance: float,
        scale: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`screen` of contacts in the palm frame, compiled (:mod:`._finger_jit`).

        The same answers as :meth:`_screen_numpy`; the contacts the kernel leaves
        undecided (a comparison within rounding of its threshold) are screened by it.
        """
        key = float(radius)
        bins = f.bins.get(key)
        if bins is None:
            if len(f.bins) >= BINS_KEPT:
                f.bins.pop(next(iter(f.bins)))
            bins = f.bins[key] = _bins(f.centres, f.axes, key)
        m = len(local_c)
        far = _NO_POINTS
        if avoid is not None and len(avoid):
            far = np.ascontiguousarray(avoid, dtype=float).reshape(-1, 3)
        normals, offsets, margin = _NO_NORMALS, _NO_OFFSETS, 0.0
        if planes is not None:
            normals, offsets = np.ascontiguousarray(planes[0]), np.ascontiguousarray(planes[1])
            # Heights n . x - d summed in another order (BLAS, FMA) differ by less.
            margin = 64.0 * _EPS * (f.skeleton_l1 * scale[0] + scale[1])
        ok = np.empty(m, dtype=bool)
        miss = np.empty(m)
        best = np.empty(m, dtype=np.int64)
        undecided = np.empty(m, dtype=bool)
        c = float(clearance)
        kernels.screen(
            np.ascontiguousarray(local_c), np.ascontiguousarray(local_d),
            math.cos(alpha), key * key, k, f.ball_centre, f.ball_radius + radius,
            bins.binned, bins.binned_axes, bins.binned_bin, bins.order, bins.cell_start,
            bins.cell_mask, bins.near_mask, bins.bin_start, bins.origin, bins.inv_side,
            bins.side2, bins.dims, bins.visit, bins.visit_lb, bins.present, bins.bin_centres,
            bins.rho, bins.axis_max,
            f.axes, f.skeleton, f.tip_node, far, c * c, normals, offsets,
            float(body_clearance), margin, TIE_REL, ok, miss, best, undecided,
        )  # fmt: skip
        joints = np.full((m, f.joints.shape[1]), np.nan)
        joints[ok] = f.joints[best[ok]]
        todo = np.flatnonzero(undecided)
        if len(todo):
            sub = FingerTable._screen_numpy(
                f, local_c[todo], local_d[todo], alpha, radius, k, avoid, clearance, planes,
                body_clearance,
            )  # fmt: skip
            ok[todo], miss[todo], joints[todo] = sub
        return ok, miss, joints

    def _stacked(
        self, planes: Sequence[tuple[np.ndarray, np.ndarray]]
    ) -> tuple[np.ndarray, np.ndarray]:
        """The pieces' planes as normals (k, f, 3) and offsets (k, f), padded to one size.

        A piece with fewer planes repeats its first one (its maximum height
        is unchanged). Kept for the last ``planes`` object (its identity): the
        screens of one object pass the same list every time.
        """
        memo = self._planes_memo
        if memo is not None and memo[0] is planes:
            return memo[1], memo[2]
        pieces = [
            (np.asarray(n, dtype=float).reshape(-1, 3), np.asarray(d, dtype=float).reshape(-1))
            for n, d in planes
        ]
        if not pieces or any(len(n) == 0 or len(n) != len(d) for n, d in pieces):
            raise ValueError("planes: each piece needs as many offsets as normals, at least one")
        size = max(len(n) for n, _ in pieces)
        normals = np.empty((len(pieces), size, 3))
        offsets = np.empty((len(pieces), size))
        for k, (n, d) in enumerate(pieces):
            normals[k, : len(n)], offsets[k, : len(d)] = n, d
            normals[k, len(n) :], offsets[k, len(d) :] = n[0], d[0]
        self._planes_memo = (planes, normals, offsets)
        return normals, offsets

    @staticmethod
    def _query(
        f: _Finger,
        local_c: np.ndarray,
        local_d: np.ndarray,
        alpha: float,
        radius: float,
        k: int,
        avoid: np.ndarray | None,
        clearance: float,
        planes: tuple[np.ndarray, np.ndarray] | None,
        body_clearance: float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        dist, idx = f.tree.query(local_c, k=k, distance_upper_bound=radius)
        dist, idx = dist.reshape(len(local_c), k), idx.reshape(len(local_c), k)
        valid = idx < len(f.centres)
        safe = np.where(valid, idx, 0)
        # The pad axes' cosines only for the neighbours found (about 40 % of the k),
        # gathered by flat index with take (about half the time of the 2-D fancy index).
        at = np.flatnonzero(valid)
        good = np.zeros(valid.shape, dtype=bool)
        axes = f.axes.take(idx.reshape(-1)[at], axis=0)
        cos = np.einsum("nd,nd->n", axes, local_d.take(at // k, axis=0))
        good.reshape(-1)[at] = cos > math.cos(alpha)
        if avoid is not None and len(avoid):
            tree = cKDTree(np.asarray(avoid, dtype=float))

            def clear_of_fingers(skel: np.ndarray) -> np.ndarray:
                near, _ = tree.query(skel.reshape(-1, 3), distance_upper_bound=clearance)
                return ~np.isfinite(near).reshape(len(skel), -1).any(axis=1)

            good &= _grid_test(f, safe, good, clear_of_fingers)
        if planes is not None:
            pn, off = planes

            def outside_object(skel: np.ndarray) -> np.ndarray:
                body = np.delete(skel, f.tip_node, axis=1)
                low = _lowest_heights(body.reshape(-1, 3), pn, off)
                return low.reshape(body.shape[:2]).min(axis=1) >= body_clearance

            good &= _grid_test(f, safe, good, outside_object)
        score = np.where(good, dist, np.inf)
        best = np.argmin(score, axis=1)
        rows = np.arange(len(local_c))
        miss = score[rows, best]
        ok = np.isfinite(miss)
        joints = np.full((len(local_c), f.joints.shape[1]), np.nan)
        joints[ok] = f.joints[safe[rows, best]][ok]
        return ok, miss, joints

    def q_index(self, role: str) -> np.ndarray:
        """Indices into ``q[7:]`` of the finger's chain joints (palm first)."""
        return self._finger(role).q_index
