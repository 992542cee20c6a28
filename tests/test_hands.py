"""Tests of the hand models (hand.toml parsing, bundled Allegro hands)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from handgrasp.exceptions import HandModelError
from handgrasp.hands import FINGER_ROLES, HandFileError, UnknownHandError, hand_names, load_hand


def test_bundled_hands_listed():
    assert {"allegro_left", "allegro_right"} <= set(hand_names())


@pytest.mark.parametrize("name", ["allegro_right", "allegro_left"])
def test_bundled_hand_loads(name):
    h = load_hand(name)
    assert h.name == name
    assert h.urdf.is_file()
    assert "example-robot-data" in str(h.urdf)
    assert h.roles == FINGER_ROLES
    assert len(h.joint_names) == 16
    assert all(f.tip_radius == pytest.approx(0.012) for f in h.fingers)
    assert {"pinch", "wide", "curled"} <= set(h.postures)
    for pname in h.postures:
        posture = h.posture(pname)
        for joint, (lo, hi) in h.joint_limits.items():
            assert lo <= posture[joint] <= hi


@pytest.mark.parametrize("name", ["allegro_right", "allegro_left"])
def test_pad_axis_is_the_closing_direction(name):
    """Flexing the distal joint moves the tip along the pad axis of the tip frame,
    and flexing the joint before it moves the tip towards the pad: the pad is the
    side that closes on an object."""
    h = load_hand(name)
    model = pin.buildModelFromUrdf(str(h.urdf))
    data = model.createData()
    q0 = pin.neutral(model)
    for j, (lo, hi) in h.joint_limits.items():
        q0[model.joints[model.getJointId(j)].idx_q] = 0.5 * (lo + hi)
    for finger in h.fingers:
        fid = model.getFrameId(finger.tip_frame)
        for joint, bound in zip(finger.joints[-2:], (0.3, 0.99), strict=True):
            iq = model.joints[model.getJointId(joint)].idx_q
            q = q0.copy()
            pin.framesForwardKinematics(model, data, q)
            before = data.oMf[fid].copy()
            q[iq] += 1e-5
            pin.framesForwardKinematics(model, data, q)
            motion = before.rotation.T @ (data.oMf[fid].translation - before.translation)
            motion /= np.linalg.norm(motion)
            assert motion @ finger.pad_axis > bound, (finger.role, joint, motion)


def test_tip_frame_is_sphere_centre():
    h = load_hand("allegro_right")
    geom_model = pin.buildGeomFromUrdf(
        pin.buildModelFromUrdf(str(h.urdf)),
        str(h.urdf),
        pin.GeometryType.COLLISION,
        package_dirs=[str(p) for p in h.package_dirs],
    )
    model = pin.buildModelFromUrdf(str(h.urdf))
    for f in h.fingers:
        spheres = [
            g for g in geom_model.geometryObjects if model.frames[g.parentFrame].name == f.tip_frame
        ]
        assert len(spheres) == 1
        assert spheres[0].geometry.radius == pytest.approx(f.tip_radius)
        frame = model.frames[model.getFrameId(f.tip_frame)].placement
        assert np.allclose(spheres[0].placement.translation, frame.translation)


def test_unknown_hand_lists_choices():
    with pytest.raises(UnknownHandError, match="allegro_right"):
        load_hand("shadow_hand")


def test_user_hand_relative_urdf(tmp_path: Path):
    h = load_hand("allegro_right")
    (tmp_path / "robot.urdf").write_text(h.urdf.read_text())
    text = (
        (h.source)
        .read_text()
        .replace(
            h.source.read_text().splitlines()[
                [ln.startswith("urdf =") for ln in h.source.read_text().splitlines()].index(True)
            ],
            'urdf = "robot.urdf"',
        )
        .replace('name = "allegro_right"', 'name = "mine"')
    )
    (tmp_path / "hand.toml").write_text(text)
    mine = load_hand(tmp_path / "hand.toml")
    assert mine.name == "mine"
    assert mine.urdf == (tmp_path / "robot.urdf").resolve()
    assert load_hand(tmp_path).name == "mine"


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda t: t.replace('root_link = "palm_link"\n', ""), "root_link"),
        (
            lambda t: t.replace('tip_frame = "link_3.0_tip"', 'tip_frame = "nope"'),
            "fingers[0].tip_frame",
        ),
        (lambda t: t.replace("tip_radius = 0.012", "tip_radius = -1", 1), "fingers[0].tip_radius"),
        (lambda t: t.replace('role = "ring"', 'role = "index"'), "fingers[2].role"),
        (
            lambda t: t.replace("pad_axis = [1.0, 0.0, 0.0]", "pad_axis = [0, 0]", 1),
            "fingers[0].pad_axis",
        ),
        (
            lambda t: t.replace('"joint_0.0" = 0.0', '"joint_99" = 0.0', 1),
            "postures.pinch.joint_99",
        ),
        (lambda t: t.replace("allegro_right_hand.urdf", "missing.urdf"), "urdf"),
    ],
)
def test_bad_toml_names_field_and_file(tmp_path: Path, edit, field):
    text = load_hand("allegro_right").source.read_text()
    path = tmp_path / "hand.toml"
    path.write_text(edit(text))
    with pytest.raises(HandFileError) as info:
        load_hand(path)
    assert info.value.field == field
    assert str(path) in str(info.value)
    assert isinstance(info.value, HandModelError)


def test_invalid_toml_syntax(tmp_path: Path):
    path = tmp_path / "hand.toml"
    path.write_text("name = [unclosed\n")
    with pytest.raises(HandFileError, match="not valid TOML"):
        load_hand(path)


def test_unknown_posture_lists_choices():
    with pytest.raises(HandModelError, match="pinch"):
        load_hand("allegro_right").posture("fist")
