"""The compiled free-finger screen against the k-d tree screen, bit for bit.

``FingerTable.screen`` runs :mod:`handgrasp.ik._finger_jit` where numba is
installed and the k-d tree (scipy's cKDTree) path with ``HANDGRASP_JIT=0``. The
two must give the same three answers (ok, miss, joints) to the last bit on
every call: on random contacts with every option varied, on the screens a plan
makes, on contacts built to sit within rounding of a threshold (those the
kernel leaves to the k-d tree), and on bad input. The binning the kernel
reads is checked against its definition.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from helpers import random_rotation

from handgrasp._fc3 import JIT_ENV, compiled
from handgrasp.ik import finger_table as ft
from handgrasp.ik.finger_table import FingerTable
from tests.ik_fixtures import hand

ALPHA = math.atan(0.36)
HAVE_JIT = compiled("ik._finger_jit") is not None


def _table() -> FingerTable:
    return FingerTable.for_hand(hand("allegro_right"))


def _both(monkeypatch, table, *args, **kwargs):
    """The screen's answers on the compiled path and on the k-d tree path."""
    monkeypatch.setenv(JIT_ENV, "1")
    fast = table.screen(*args, **kwargs)
    monkeypatch.setenv(JIT_ENV, "0")
    slow = table.screen(*args, **kwargs)
    monkeypatch.delenv(JIT_ENV)
    return fast, slow


def _assert_same(fast, slow):
    for a, b in zip(fast, slow, strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype
        assert a.tobytes() == b.tobytes(), np.flatnonzero(
            (a != b) & ~(np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f" else a != b
        )


def _contacts(table, role, rot, pos, rng, m, noise, tilt):
    """Contacts (m, 3) and unit normals near grid samples of ``role``: the sample's
    own contact moved by ``noise`` [m] and its normal tilted by ``tilt``."""
    joints, centres, axes = table.samples(role)
    r = table.radii[table.roles.index(role)]
    rows = rng.choice(len(joints), m)
    normal = -(axes[rows] @ rot.T)
    points = centres[rows] @ rot.T + pos - r * normal
    points = points + rng.normal(0.0, noise, points.shape)
    bent = normal + rng.normal(0.0, tilt, normal.shape)
    return points, bent / np.linalg.norm(bent, axis=1, keepdims=True)


def _pieces(rng, centre, count):
    """``count`` random boxes (as face planes) about ``centre``, object frame."""
    out = []
    for _ in range(count):
        turn = random_rotation(rng)
        normals = np.vstack([turn, -turn])
        mid = centre + rng.normal(0.0, 0.03, 3)
        half = rng.uniform(0.005, 0.02, 3)
        offsets = np.concatenate([turn @ mid + half, -(turn @ mid) + half])
        out.append((normals, offsets))
    return out


pytestmark = pytest.mark.skipif(not HAVE_JIT, reason="numba is not installed: one path only")


@pytest.mark.parametrize("seed", range(10))
def test_compiled_screen_equals_the_kd_tree_screen_on_random_contacts(monkeypatch, seed):
    """Every option varied: radius, neighbour count, cone angle, avoid points and
    clearance, body planes (one piece or several), contacts near and far."""
    table = _table()
    rng = np.random.default_rng(300 + seed)
    role = table.roles[seed % 4]
    joints, _centres, _axes = table.samples(role)
    rot, pos = random_rotation(rng), rng.uniform(-0.2, 0.2, 3)
    near = _contacts(table, role, rot, pos, rng, 500, 0.01, 0.25)
    far = _contacts(table, role, rot, pos, rng, 100, 0.08, 1.0)
    points, normals = np.vstack([near[0], far[0]]), np.vstack([near[1], far[1]])
    radius = (0.016, 0.008, 0.03, 0.004)[seed % 4]
    neighbours = (24, 5, 1, 64, 24)[seed % 5]
    alpha = (ALPHA, 0.6, 1.2)[seed % 3]
    kwargs: dict = {"radius": radius, "neighbours": neighbours}
    if seed % 2 == 0:
        other = table.roles[(seed + 1) % 4]
        oj = table.samples(other)[0]
        kwargs["avoid"] = table.skeleton(other, oj[rng.integers(len(oj))])
        kwargs["clearance"] = (0.032, 0.01)[seed % 4 // 2]
    if seed % 3 != 2:
        centre = near[0].mean(axis=0) - 0.03 * near[1].mean(axis=0)
        kwargs["planes"] = _pieces(rng, centre, 1 if seed % 3 == 0 else 6)
        kwargs["body_clearance"] = 0.01
    fast, slow = _both(monkeypatch, table, role, rot, pos, points, normals, alpha, **kwargs)
    _assert_same(fast, slow)
    assert 0 < fast[0].sum() < len(points)  # both verdicts occur
    assert np.all(np.isin(fast[2][fast[0]], joints))


@pytest.mark.parametrize("alpha", [0.2, ALPHA, 1.5, math.pi / 2, 2.0])
def test_compiled_screen_equals_the_kd_tree_screen_on_any_cone_and_normal_length(
    monkeypatch, alpha
):
    """The pad-axis bins are skipped by a bound on ``a . n``; the screen does not
    normalise ``n``: normals of length 0.3 to 3 (and one zero), cones up to past pi/2."""
    table = _table()
    rng = np.random.default_rng(int(alpha * 1000))
    rot, pos = random_rotation(rng), rng.uniform(-0.2, 0.2, 3)
    points, normals = _contacts(table, "thumb", rot, pos, rng, 400, 0.008, 0.5)
    normals = normals * rng.uniform(0.3, 3.0, (len(normals), 1))
    normals[0] = 0.0
    fast, slow = _both(monkeypatch, table, "thumb", rot, pos, points, normals, alpha)
    _assert_same(fast, slow)
    assert 0 < fast[0].sum() < len(points)


def test_compiled_screen_equals_the_kd_tree_screen_on_screens_a_plan_makes(monkeypatch):
    """Every screen of two plans (a convex and a non-convex object, seed 0), replayed
    on both paths: the same answers as each other and as during the plan."""
    from handgrasp import objects
    from handgrasp.polyhedron import Polyhedron
    from handgrasp.ranking import plan

    calls = []
    original = FingerTable.screen

    def recording(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        calls.append((self, args, kwargs, out))
        return out

    monkeypatch.setattr(FingerTable, "screen", recording)
    for name, scale in (("frame", 1.5), ("l_block", 2.0)):
        poly = Polyhedron.from_trimesh(objects.get(name).mesh, scale=scale, source=name)
        plan(poly, hand("allegro_right"), 0.36, top=8, rng=np.random.default_rng(0), workers=1)
    monkeypatch.setattr(FingerTable, "screen", original)
    assert len(calls) >= 4
    accepted = 0
    for table, args, kwargs, out in calls:
        fast, slow = _both(monkeypatch, table, *args, **kwargs)
        _assert_same(fast, slow)
        _assert_same(fast, out)
        accepted += int(fast[0].sum())
    assert 0 < accepted < sum(len(args[3]) for _t, args, _k, _o in calls)


def _spy(monkeypatch):
    """Count the contacts the compiled path hands to the k-d tree path."""
    handed = []
    original = FingerTable._screen_numpy

    def spy(f, local_c, *rest):
        if os.environ.get(JIT_ENV) == "1":
            handed.append(len(local_c))
        return original(f, local_c, *rest)

    monkeypatch.setattr(FingerTable, "_screen_numpy", staticmethod(spy))
    return handed


def test_contacts_within_rounding_of_a_threshold_go_to_the_kd_tree(monkeypatch):
    """Contacts built so that a squared distance, a pad cosine, a clearance to an
    avoid point or a height above a body plane lands on its threshold: the kernel
    leaves them undecided, and the answers are still the k-d tree's."""
    table = _table()
    role = "index"
    joints, centres, axes = table.samples(role)
    r = table.radii[table.roles.index(role)]
    f = table._finger(role)
    rng = np.random.default_rng(8)
    rot, pos = random_rotation(rng), rng.uniform(-0.1, 0.1, 3)
    rows = rng.choice(len(joints), 20, replace=False)
    normal = -(axes[rows] @ rot.T)
    # A little off the samples: a contact on a grid point has neighbours at equal
    # distances (+-1 step of a joint), a tie it would be handed over for anyway.
    nudge = rng.normal(0.0, 2e-4, (len(rows), 3))

    def at(local, nrm):  # object-frame contacts whose sphere-centre targets are ``local``
        return local @ rot.T + pos - r * nrm

    cases = []
    # 1. Exactly the radius from a grid centre, along x: d^2 within rounding of r^2
    #    (every neighbour counted, so that this one is among them).
    radius = 0.016
    every = {"radius": radius, "neighbours": len(joints)}
    cases.append(((at(centres[rows] + [radius, 0.0, 0.0], normal), normal, ALPHA), every))
    # 2. On the sample, with the cone's half-angle at the pad's own angle to -n.
    tilt = normal + rng.normal(0.0, 0.3, normal.shape)
    tilt /= np.linalg.norm(tilt, axis=1, keepdims=True)
    k = 0
    cos_k = float(axes[rows[k]] @ (-(tilt[k] @ rot)))
    pts = (centres[rows] + nudge) @ rot.T + pos - r * tilt
    cases.append(((pts[k : k + 1], tilt[k : k + 1], math.acos(cos_k)), {}))
    # 3. An avoid point at exactly the clearance beyond the sample's tip centre, along
    #    its last segment (the skeleton's other points are farther from it).
    skel = table.skeleton(role, joints[rows[0]])
    tip, before = skel[f.tip_node], skel[f.tip_node - 1]
    clearance = 0.02
    avoid = (tip + clearance * (tip - before) / np.linalg.norm(tip - before))[None]
    assert np.argmin(np.linalg.norm(skel - avoid, axis=1)) == f.tip_node
    near = {"avoid": avoid, "clearance": clearance}
    cases.append(((at(centres[rows[:1]] + nudge[:1], normal[:1]), normal[:1], ALPHA), near))
    # 4. A body plane at exactly body_clearance below the sample's lowest body point.
    body = np.delete(skel, f.tip_node, axis=0) @ rot.T + pos
    lowest = float(body[:, 2].min())
    plane = [(np.array([[0.0, 0.0, 1.0]]), np.array([lowest - 0.01]))]
    below = {"planes": plane, "body_clearance": 0.01}
    cases.append(((at(centres[rows[:1]] + nudge[:1], normal[:1]), normal[:1], ALPHA), below))
    for n, (args, kwargs) in enumerate(cases):
        handed = _spy(monkeypatch)
        fast, slow = _both(monkeypatch, table, role, rot, pos, *args, **kwargs)
        _assert_same(fast, slow)
        assert sum(handed) > 0, n  # the compiled call handed contacts over
        monkeypatch.undo()


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_bad_contacts_give_the_kd_tree_answers(monkeypatch):
    table = _table()
    rng = np.random.default_rng(4)
    rot, pos = random_rotation(rng), np.zeros(3)
    points, normals = _contacts(table, "ring", rot, pos, rng, 40, 0.005, 0.1)
    points[3] = np.nan
    normals[5] = np.nan
    normals[7] = 0.0
    points[9] = np.inf
    fast, slow = _both(monkeypatch, table, "ring", rot, pos, points, normals, ALPHA)
    _assert_same(fast, slow)
    assert not fast[0][[3, 5, 7, 9]].any()
    empty = _both(monkeypatch, table, "ring", rot, pos, np.empty((0, 3)), np.empty((0, 3)), ALPHA)
    _assert_same(*empty)


@pytest.mark.parametrize("radius", [0.016, 0.008, 1e-6])
def test_bins_hold_every_centre_in_its_cube_and_bin(radius):
    table = _table()
    f = table._finger("thumb")
    b = ft._bins(f.centres, f.axes, radius)
    assert sorted(b.order) == list(range(len(f.centres)))
    np.testing.assert_array_equal(b.binned, f.centres[b.order])
    np.testing.assert_array_equal(b.binned_axes, f.axes[b.order])
    side = math.sqrt(b.side2)
    assert side * ft.CELLS_PER_RADIUS >= radius  # neighbours within the radius are visited
    dims = tuple(int(v) for v in b.dims)
    for cell in np.random.default_rng(0).choice(np.flatnonzero(np.diff(b.cell_start)), 50):
        ix, iy, iz = np.unravel_index(cell, dims)
        run = slice(b.cell_start[cell], b.cell_start[cell + 1])
        pts = b.binned[run]
        lo = b.origin + side * np.array([ix, iy, iz])
        assert np.all(pts >= lo - 1e-12) and np.all(pts <= lo + side + 1e-12)
        bins = ft._pad_bin(b.binned_axes[run])
        np.testing.assert_array_equal(bins, b.binned_bin[run])
        assert b.cell_mask[cell] == np.bitwise_or.reduce(np.left_shift(1, bins))
        for k in np.unique(bins):  # the bin's run within the cube
            sub = slice(b.bin_start[cell, k], b.bin_start[cell, k + 1])
            assert np.all(b.binned_bin[sub] == k) and (b.binned_bin[run] == k).sum() == len(
                b.binned_bin[sub]
            )
        # The near mask covers every cube the screen visits from this one.
        for o in b.visit:
            j = np.array([ix, iy, iz]) + o
            if np.all(j >= 0) and np.all(j < b.dims):
                other = np.ravel_multi_index(tuple(j), dims)
                assert b.cell_mask[other] & ~b.near_mask[cell] == 0
    # Every pad axis is within its bin's angle of the bin's centre.
    unit = f.axes / np.linalg.norm(f.axes, axis=1, keepdims=True)
    bin_of = ft._pad_bin(f.axes)
    angle = np.arccos(np.clip(np.sum(unit * b.bin_centres[bin_of], axis=1), -1.0, 1.0))
    assert np.all(angle <= b.rho[bin_of])
    assert np.all(np.diff(b.visit_lb) >= 0)  # visited nearest first


def test_pad_bins_follow_the_cube_map():
    # The six face centres, and a direction near each corner of the +x face.
    faces = np.vstack([np.eye(3), -np.eye(3)])
    got = ft._pad_bin(faces)
    split = ft.PAD_SPLIT
    middle = split // 2
    face = np.array([0, 2, 4, 1, 3, 5])
    np.testing.assert_array_equal(got, (face * split + middle) * split + middle)
    corner = np.array([[1.0, 0.9, 0.9], [1.0, -0.9, -0.9]])
    np.testing.assert_array_equal(ft._pad_bin(corner), [split * split - 1, 0])
