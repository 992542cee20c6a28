"""FingerTable: the sampled fingertip workspaces, checked without Pinocchio.

The grids are compared with yourdfpy's forward kinematics of the same URDF;
``screen`` is checked on contacts built from the table's own samples, against
a brute-force search over the whole grid, under rigid motions, and with
``avoid`` points on a sample's own skeleton.
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np
import pytest
import yourdfpy
from helpers import random_rotation

from handgrasp.ik.finger_table import FingerTable
from tests.ik_fixtures import hand

MU = 0.36
ALPHA = math.atan(MU)
HANDS = ["allegro_right", "allegro_left"]
N_FK = 30
SEEDS = {"thumb": 1, "index": 2, "middle": 3, "ring": 4}


@functools.lru_cache(maxsize=4)
def _urdf(name: str) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(
        str(hand(name).urdf),
        load_meshes=False,
        build_collision_scene_graph=False,
        load_collision_meshes=False,
    )


def _chain(robot: yourdfpy.URDF, tip_link: str) -> list[str]:
    """Names of the movable joints from the root link to ``tip_link`` (root first),
    found by walking the URDF tree (independent of Pinocchio)."""
    by_child = {j.child: j for j in robot.joint_map.values()}
    out = []
    link = tip_link
    while link != robot.base_link:
        joint = by_child[link]
        if joint.type != "fixed":
            out.append(joint.name)
        link = joint.parent
    return out[::-1]


def _fk(robot: yourdfpy.URDF, cfg: dict[str, float], link: str) -> np.ndarray:
    robot.update_cfg(cfg)
    return robot.get_transform(frame_to=link, frame_from=robot.base_link)


def _table(name: str = "allegro_right") -> FingerTable:
    return FingerTable.for_hand(hand(name))


def _palm_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return random_rotation(rng), rng.uniform(-0.2, 0.2, 3)


def _contact_from_sample(rot, pos, centre, axis, radius):
    """The contacts (P, outward n), (m, 3) each, that grid points (centres, pad axes in
    the palm frame, (m, 3) or (3,)) touch exactly with the palm at (rot, pos).

    The sphere-centre target is P + r n and the pad must face -n, so n is minus
    the world pad axis and P = c - r n = c + r a.
    """
    c_w = np.atleast_2d(centre) @ rot.T + pos
    a_w = np.atleast_2d(axis) @ rot.T
    normal = -a_w
    return c_w - radius * normal, normal


def _brute_force(table, role, rot, pos, points, normals, radius):
    """Reference screen: every grid point, no neighbour limit, no avoid points."""
    _joints, centres, axes = table.samples(role)
    r = table.radii[table.roles.index(role)]
    local_c = (points + r * normals - pos) @ rot
    local_d = -normals @ rot
    dist = np.linalg.norm(centres[None] - local_c[:, None], axis=2)
    cos = local_d @ axes.T
    good = (dist < radius) & (cos > math.cos(ALPHA))
    score = np.where(good, dist, np.inf)
    best = np.argmin(score, axis=1)
    miss = score[np.arange(len(points)), best]
    return np.isfinite(miss), miss, best


# --------------------------------------------------------------------------- #
# The grid against yourdfpy.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("name", HANDS)
def test_grid_centres_and_pad_axes_match_yourdfpy(name):
    h = hand(name)
    table = _table(name)
    robot = _urdf(name)
    rng = np.random.default_rng(2024)
    zeros = dict.fromkeys(robot.actuated_joint_names, 0.0)
    worst_c = worst_a = 0.0
    for f in h.fingers:
        chain = _chain(robot, f.tip_frame)
        assert len(chain) == 4
        joints, centres, axes = table.samples(f.role)
        # q_index names the same joints, in the same (root-first) order.
        pm_names = np.array(table._pm.joint_names)[table.q_index(f.role)]
        assert list(pm_names) == chain
        for row in rng.choice(len(joints), N_FK, replace=False):
            cfg = dict(zeros)
            cfg.update(zip(chain, (float(v) for v in joints[row]), strict=True))
            T = _fk(robot, cfg, f.tip_frame)
            axis = T[:3, :3] @ np.asarray(f.pad_axis, dtype=float)
            worst_c = max(worst_c, float(np.linalg.norm(T[:3, 3] - centres[row])))
            worst_a = max(worst_a, float(np.linalg.norm(axis - axes[row])))
    assert worst_c <= 1e-9, worst_c
    assert worst_a <= 1e-9, worst_a


@pytest.mark.parametrize("name", HANDS)
def test_skeleton_matches_yourdfpy(name):
    """Joint origins after the first, the tip centre, and 3 interior points per segment."""
    h = hand(name)
    table = _table(name)
    robot = _urdf(name)
    rng = np.random.default_rng(5)
    zeros = dict.fromkeys(robot.actuated_joint_names, 0.0)
    for f in h.fingers:
        chain = _chain(robot, f.tip_frame)
        joints, centres, _ = table.samples(f.role)
        for row in rng.choice(len(joints), 5, replace=False):
            cfg = dict(zeros)
            cfg.update(zip(chain, (float(v) for v in joints[row]), strict=True))
            robot.update_cfg(cfg)
            nodes = [
                robot.get_transform(frame_to=robot.joint_map[j].child, frame_from=robot.base_link)[
                    :3, 3
                ]
                for j in chain[1:]
            ]
            nodes.append(
                robot.get_transform(frame_to=f.tip_frame, frame_from=robot.base_link)[:3, 3]
            )
            expected = list(nodes)
            for u, v in itertools.pairwise(nodes):
                expected += [u + t * (v - u) for t in (0.25, 0.5, 0.75)]
            expected = np.array(expected)
            got = table.skeleton(f.role, joints[row])
            assert got.shape == expected.shape
            d = np.linalg.norm(expected[:, None] - got[None], axis=2)
            assert np.all(d.min(axis=1) <= 1e-9), d.min(axis=1)
            assert np.all(d.min(axis=0) <= 1e-9), d.min(axis=0)
            # The tip centre is a skeleton point.
            assert np.min(np.linalg.norm(got - centres[row], axis=1)) <= 1e-12


@pytest.mark.parametrize("name", HANDS)
def test_grid_spans_the_joint_limits(name):
    h = hand(name)
    table = _table(name)
    robot = _urdf(name)
    steps = table.steps
    assert steps == 12
    for f in h.fingers:
        chain = _chain(robot, f.tip_frame)
        joints, centres, axes = table.samples(f.role)
        assert joints.shape == (steps**4, 4)
        assert centres.shape == axes.shape == (steps**4, 3)
        assert np.all(np.isfinite(centres)) and np.all(np.isfinite(axes))
        np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0, atol=1e-12)
        # Every combination once.
        assert len(np.unique(joints, axis=0)) == steps**4
        for k, name_k in enumerate(chain):
            limit = robot.joint_map[name_k].limit
            lo, hi = float(limit.lower), float(limit.upper)
            assert (lo, hi) == h.joint_limits[name_k]
            col = joints[:, k]
            assert np.all(col >= lo) and np.all(col <= hi)
            values = np.unique(col)
            assert len(values) == steps
            np.testing.assert_allclose(values, np.linspace(lo, hi, steps), rtol=0, atol=1e-15)
            assert values[0] == lo and values[-1] == hi


# --------------------------------------------------------------------------- #
# screen.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("role", ["thumb", "index", "middle", "ring"])
def test_screen_accepts_a_samples_own_contact_and_rejects_it_flipped(role):
    table = _table()
    joints, centres, axes = table.samples(role)
    r = table.radii[table.roles.index(role)]
    rng = np.random.default_rng(SEEDS[role])
    rot, pos = _palm_pose(rng)
    rows = rng.choice(len(joints), 40, replace=False)
    pts, nrm = _contact_from_sample(rot, pos, centres[rows], axes[rows], r)
    ok, miss, got = table.screen(role, rot, pos, pts, nrm, ALPHA)
    assert ok.all(), np.flatnonzero(~ok)
    assert np.all(miss <= 1e-12), miss.max()
    np.testing.assert_array_equal(got, joints[rows])
    # The returned joints put the tip on the target with the pad along -n.
    for k, q in enumerate(got):
        idx = np.flatnonzero(np.all(joints == q, axis=1))
        assert len(idx) == 1
        c_w = rot @ centres[idx[0]] + pos
        assert np.linalg.norm(c_w - (pts[k] + r * nrm[k])) <= 1e-12
        assert (rot @ axes[idx[0]]) @ -nrm[k] > math.cos(ALPHA)
    # Same sphere centres, but the pad would have to face the other way.
    flipped = -nrm
    ok_f, miss_f, got_f = table.screen(role, rot, pos, pts + 2 * r * nrm, flipped, ALPHA)
    assert not ok_f.any(), np.flatnonzero(ok_f)
    assert np.all(np.isinf(miss_f)) and np.all(np.isnan(got_f))


@pytest.mark.parametrize("role", ["thumb", "index", "middle", "ring"])
def test_screen_with_every_neighbour_equals_brute_force(role):
    """Perturbed contacts near the workspace: with no neighbour limit the screen is
    the exhaustive search; with the default limit it accepts a subset of those."""
    table = _table()
    joints, centres, axes = table.samples(role)
    r = table.radii[table.roles.index(role)]
    rng = np.random.default_rng(99)
    rot, pos = _palm_pose(rng)
    rows = rng.choice(len(joints), 60, replace=False)
    pts, nrm = _contact_from_sample(rot, pos, centres[rows], axes[rows], r)
    pts = pts + rng.normal(0.0, 0.012, (60, 3))
    tilt = nrm + rng.normal(0.0, 0.35, (60, 3))
    nrm = tilt / np.linalg.norm(tilt, axis=1, keepdims=True)
    radius = 0.012
    ok_ref, miss_ref, best_ref = _brute_force(table, role, rot, pos, pts, nrm, radius)
    assert 5 <= ok_ref.sum() <= 55, ok_ref.sum()  # both verdicts are exercised
    ok, miss, got = table.screen(
        role, rot, pos, pts, nrm, ALPHA, radius=radius, neighbours=len(joints)
    )
    np.testing.assert_array_equal(ok, ok_ref)
    np.testing.assert_allclose(miss[ok], miss_ref[ok], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got[ok], joints[best_ref[ok]])
    assert np.all(np.isnan(got[~ok]))
    ok_d, miss_d, _ = table.screen(role, rot, pos, pts, nrm, ALPHA, radius=radius)
    assert not np.any(ok_d & ~ok_ref)
    assert np.all(miss_d[ok_d] >= miss_ref[ok_d] - 1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_screen_invariant_under_rigid_motion(seed):
    table = _table()
    role = table.roles[seed % 4]
    joints, centres, axes = table.samples(role)
    r = table.radii[table.roles.index(role)]
    rng = np.random.default_rng(1000 + seed)
    rot, pos = _palm_pose(rng)
    rows = rng.choice(len(joints), 50, replace=False)
    pts, nrm = _contact_from_sample(rot, pos, centres[rows], axes[rows], r)
    pts = pts + rng.normal(0.0, 0.01, (50, 3))
    tilt = nrm + rng.normal(0.0, 0.3, (50, 3))
    nrm = tilt / np.linalg.norm(tilt, axis=1, keepdims=True)
    base = table.screen(role, rot, pos, pts, nrm, ALPHA)
    assert 0 < base[0].sum() < 50
    motion, shift = random_rotation(rng), rng.normal(0.0, 0.5, 3)
    moved = table.screen(
        role, motion @ rot, motion @ pos + shift, pts @ motion.T + shift, nrm @ motion.T, ALPHA
    )
    np.testing.assert_array_equal(moved[0], base[0])
    np.testing.assert_allclose(moved[1][base[0]], base[1][base[0]], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(moved[2][base[0]], base[2][base[0]])
    # Moving only the contacts does change the answer.
    only = table.screen(role, rot, pos, pts @ motion.T + shift, nrm @ motion.T, ALPHA)
    assert not np.array_equal(only[0], base[0]) or not np.allclose(only[1], base[1])


@pytest.mark.parametrize("role", ["thumb", "index", "middle", "ring"])
def test_screen_avoid_points_on_own_skeleton_reject_the_sample(role):
    table = _table()
    joints, centres, axes = table.samples(role)
    r = table.radii[table.roles.index(role)]
    rng = np.random.default_rng(77 + SEEDS[role])
    rot, pos = _palm_pose(rng)
    clearance = 0.01
    for row in rng.choice(len(joints), 12, replace=False):
        p, n = _contact_from_sample(rot, pos, centres[row], axes[row], r)
        skeleton = table.skeleton(role, joints[row])
        ok, miss, _ = table.screen(role, rot, pos, p, n, ALPHA)
        assert ok[0] and miss[0] <= 1e-12
        # Far avoid points change nothing.
        far = table.screen(role, rot, pos, p, n, ALPHA, avoid=skeleton + 1.0)
        assert far[0][0] and far[1][0] == miss[0]
        # The tip centre itself: every grid point within the 16 mm radius has its
        # tip (a skeleton point) within 16 mm < 32 mm (the clearance) of it.
        ok_t, miss_t, got_t = table.screen(
            role, rot, pos, p, n, ALPHA, radius=0.016, avoid=centres[row][None], clearance=0.032
        )
        assert not ok_t[0] and np.isinf(miss_t[0]) and np.isnan(got_t[0]).all()
        # Any one skeleton point: the sample itself is out; whatever is returned
        # instead keeps its skeleton clear of it (avoid is in the palm frame).
        for point in skeleton[rng.choice(len(skeleton), 3, replace=False)]:
            ok_s, miss_s, got_s = table.screen(
                role, rot, pos, p, n, ALPHA, avoid=point[None], clearance=clearance
            )
            if ok_s[0]:
                assert not np.array_equal(got_s[0], joints[row])
                assert miss_s[0] > 0.0
                other = table.skeleton(role, got_s[0])
                assert np.min(np.linalg.norm(other - point, axis=1)) >= clearance
            else:
                assert np.isinf(miss_s[0])


@pytest.mark.parametrize("role", ["index", "thumb"])
def test_screen_planes_keep_links_out_of_the_object(role):
    """With the object as convex pieces, a grid point counts only when every skeleton
    point but the tip centre is at least ``body_clearance`` outside all pieces."""
    table = _table()
    joints, centres, axes = table.samples(role)
    r = table.radii[table.roles.index(role)]
    rng = np.random.default_rng(7)
    rot, pos = _palm_pose(rng)
    rows = rng.choice(len(joints), 60, replace=False)
    pts, nrm = _contact_from_sample(rot, pos, centres[rows], axes[rows], r)
    tip = len(table.q_index(role)) - 1
    far_piece = (np.eye(3), np.full(3, -5.0))  # the octant x, y, z < -5 m: far away
    accepted, expected = [], []
    for k, row in enumerate(rows):
        # the object: the half-space below the contact's tangent plane, plus a far piece
        half = (nrm[k][None], np.array([nrm[k] @ pts[k]]))
        ok, _miss, _j = table.screen(
            role,
            rot,
            pos,
            pts[k][None],
            nrm[k][None],
            ALPHA,
            radius=1e-9,
            planes=[half, far_piece],
            body_clearance=0.01,
        )
        skel = np.delete(table.skeleton(role, joints[row]), tip, axis=0) @ rot.T + pos
        expected.append(bool(((skel @ nrm[k]) - nrm[k] @ pts[k]).min() >= 0.01))
        accepted.append(bool(ok[0]))
    assert accepted == expected
    assert any(expected) and not all(expected)  # both outcomes occur in the sample
    # A piece holding the whole workspace rejects everything.
    box = (np.vstack([np.eye(3), -np.eye(3)]), np.full(6, 10.0))
    ok, _miss, _j = table.screen(role, rot, pos, pts, nrm, ALPHA, planes=[box])
    assert not ok.any()


def test_stacked_plane_heights_match_a_loop_over_pieces_and_faces():
    # The screen's heights come from the pieces' planes stacked and padded to one
    # size, in blocks; the oracle loops over pieces and their faces one by one.
    from handgrasp.ik.finger_table import _lowest_heights

    table = _table()
    rng = np.random.default_rng(21)
    planes = []
    for _ in range(9):
        count = int(rng.integers(1, 12))  # ragged: 1 to 11 faces
        normals = rng.normal(size=(count, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        planes.append((normals, rng.uniform(-0.05, 0.05, count)))
    pn, off = table._stacked(planes)
    assert table._stacked(planes)[0] is pn  # kept for the same list
    points = rng.uniform(-0.1, 0.1, (3000, 3))
    want = np.array(
        [
            min(max(float(n @ x - d) for n, d in zip(*piece, strict=True)) for piece in planes)
            for x in points
        ]
    )
    np.testing.assert_allclose(_lowest_heights(points, pn, off), want, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="planes"):
        table._stacked([(np.zeros((2, 3)), np.zeros(3))])


@pytest.mark.parametrize("role", ["thumb", "index", "middle", "ring"])
def test_cube_pre_test_marks_only_points_with_no_centre_within_radius(role):
    """_no_centre_within against the brute-force nearest centre, on points spread
    over and beyond the workspace: every point it marks has none within the radius
    (and it marks most of the points farther than radius plus a cube diagonal)."""
    from handgrasp.ik import finger_table as ft

    table = _table()
    f = table._finger(role)
    rng = np.random.default_rng(5 + SEEDS[role])
    pts = f.ball_centre + rng.uniform(-1.0, 1.0, (600, 3)) * (f.ball_radius + 0.03)
    nearest = np.concatenate(
        [np.sqrt(((p[:, None] - f.centres[None]) ** 2).sum(axis=2)).min(axis=1)
         for p in np.array_split(pts, 12)]
    )  # fmt: skip
    for radius in (0.004, 0.016):
        marked = ft._no_centre_within(f, pts, radius)
        assert not np.any(marked & (nearest <= radius))
        clear = nearest > radius + math.sqrt(3.0) * ft.CELL_M
        inside = np.all(np.abs(pts - f.ball_centre) < f.ball_radius + ft.CELL_MARGIN_M, axis=1)
        assert np.all(marked[clear & inside])
        assert 0 < marked.sum() < len(pts)


def test_screen_answers_the_same_with_and_without_the_cube_pre_test(monkeypatch):
    """Many contacts near and far from the workspaces, with avoid points and body
    planes: the screen's three outputs are equal bit for bit with PRE_TEST off."""
    from handgrasp.ik import finger_table as ft

    table = _table()
    rng = np.random.default_rng(21)
    box = (np.vstack([np.eye(3), -np.eye(3)]), np.full(6, 0.02))
    planes = [box, (box[0], box[1] + np.tile([0.03, 0.0, 0.0], 2) * np.r_[1, 1, 1, -1, -1, -1])]
    dropped = 0
    for role in table.roles:
        joints, centres, axes = table.samples(role)
        r = table.radii[table.roles.index(role)]
        rot, pos = _palm_pose(rng)
        rows = rng.choice(len(joints), 400)
        pts, nrm = _contact_from_sample(rot, pos, centres[rows], axes[rows], r)
        pts = pts + rng.normal(0.0, 0.015, pts.shape)
        tilt = nrm + rng.normal(0.0, 0.2, nrm.shape)
        nrm = tilt / np.linalg.norm(tilt, axis=1, keepdims=True)
        avoid = table.skeleton(role, joints[rows[0]]) + 0.02
        args = (role, rot, pos, pts, nrm, ALPHA)
        monkeypatch.setattr(ft, "PRE_TEST", True)
        got = table.screen(*args, avoid=avoid, planes=planes)
        monkeypatch.setattr(ft, "PRE_TEST", False)
        want = table.screen(*args, avoid=avoid, planes=planes)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
        assert 0 < got[0].sum() < len(pts)
        local = (pts + r * nrm - pos) @ rot
        dropped += int(ft._no_centre_within(table._finger(role), local, 0.016).sum())
    assert dropped > 0  # the pre-test did skip contacts
