"""In-place views of Pinocchio's placement vectors, against the bindings' per-element reads.

:func:`handgrasp.ik._placements.placement_rows` reads ``data.oMf`` and
``gdata.oMg`` as one array; references: ``vector[k].homogeneous`` read after
each update, for random configurations (fixed seeds), and the tip poses read
frame by frame.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from handgrasp.ik._placements import placement_rows
from handgrasp.ik.collision import CollisionChecker
from handgrasp.ik.pinocchio_backend import PinocchioHandModel
from tests.ik_fixtures import box_mesh, hand


def _random_q(pm: PinocchioHandModel, rng: np.random.Generator) -> np.ndarray:
    q = pin.neutral(pm.model)
    q[:3] = rng.normal(scale=0.05, size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(pm.lower, pm.upper)
    return q


def test_frame_rows_follow_every_update() -> None:
    pm = PinocchioHandModel.for_hand(hand())
    rows = pm.frame_rows
    assert rows is not None
    assert rows.shape == (pm.model.nframes, 3, 4)
    assert not rows.flags.writeable
    rng = np.random.default_rng(5)
    for _ in range(10):
        pin.framesForwardKinematics(pm.model, pm.data, _random_q(pm, rng))
        ref = np.array([pm.data.oMf[k].homogeneous[:3] for k in range(pm.model.nframes)])
        assert np.array_equal(rows, ref)


def test_geometry_rows_follow_every_update() -> None:
    pm = PinocchioHandModel.for_hand(hand())
    checker = CollisionChecker.for_hand(hand(), pm.model, box_mesh())
    gdata = checker.create_data()
    rng = np.random.default_rng(6)
    for _ in range(10):
        pin.framesForwardKinematics(pm.model, pm.data, _random_q(pm, rng))
        checker.update(pm.model, pm.data, gdata)
        ref = np.array([gdata.oMg[k].homogeneous for k in range(checker.n_hand)])
        frames = checker.hand_frames(gdata)
        assert np.array_equal(frames, ref)
        assert frames.flags.c_contiguous and not frames.flags.writeable


def test_tip_poses_equal_per_frame_reads() -> None:
    pm = PinocchioHandModel.for_hand(hand())
    rng = np.random.default_rng(7)
    other = pm.model.createData()  # a data of its own is read frame by frame
    for _ in range(10):
        q = _random_q(pm, rng)
        pos, axes = pm.tip_poses(pm.data, q)
        pos_other, axes_other = pm.tip_poses(other, q)
        pin.framesForwardKinematics(pm.model, pm.data, q)
        ref_pos = np.array([pm.data.oMf[f].translation for f in pm.tip_frames])
        ref_axes = np.array(
            [pm.data.oMf[f].rotation @ a for f, a in zip(pm.tip_frames, pm.pad_axes, strict=True)]
        )
        assert np.array_equal(pos, ref_pos) and np.array_equal(axes, ref_axes)
        assert np.array_equal(pos_other, ref_pos) and np.array_equal(axes_other, ref_axes)


def test_elements_off_one_stride_give_none() -> None:
    pm = PinocchioHandModel.for_hand(hand())
    oMf = pm.data.oMf
    assert placement_rows([oMf[0], oMf[0], oMf[0]], 3, pm.data) is None  # one element thrice
    assert placement_rows([oMf[3], oMf[2], oMf[1]], 3, pm.data) is None  # descending
    assert placement_rows([oMf[0], oMf[1], oMf[3]], 3, pm.data) is None  # a gap
    assert placement_rows(oMf, 0, pm.data) is None
    rows = placement_rows([oMf[2], oMf[3], oMf[4]], 3, pm.data)  # a run of the vector
    assert rows is not None and np.array_equal(rows, pm.frame_rows[2:5])
