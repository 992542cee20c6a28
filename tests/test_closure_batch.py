"""proposition1_batch: the same answers as proposition1, grasp by grasp, and the LP reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import random_convex_polyhedron, sample_on_faces
from reference import reference_force_closure

from handgrasp import (
    DegenerateContactsError,
    InvalidFrictionError,
    NonFiniteInputError,
    ShapeError,
    objects,
    proposition1,
)
from handgrasp.closure import MARGIN_RESOLUTION, proposition1_batch

MUS = (0.2, 0.36, 0.6, 1.0)
PER_MU = 28  # 4 x 28 = 112 grasps


def _opposed_pairs(rng: np.random.Generator, count: int):
    """Two nearly antipodal pairs, on the x faces and on the z faces of a random box,
    with the pairs' lines close to one plane: many FC triples (gaiting grasps among
    them), so the lift sets are varied."""
    pts, nrm = [], []
    n = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1]])
    for _ in range(count):
        half = rng.uniform(0.015, 0.04, 3)
        y, z, x = rng.uniform(-0.5, 0.5, 3) * half
        p = np.array([[half[0], y, z], [-half[0], y, z], [x, y, half[2]], [x, y, -half[2]]])
        # In-plane offsets: (y, z) on the x faces, (x, y) on the z faces.
        p[:2, 1:] += rng.normal(0.0, 0.1, (2, 2)) * half[1:]
        p[2:, :2] += rng.normal(0.0, 0.1, (2, 2)) * half[:2]
        p = np.clip(p, -half, half)
        order = rng.permutation(4)
        pts.append(p[order])
        nrm.append(n[order])
    return np.array(pts), np.array(nrm)


def _grasps(seed: int, mu_index: int):
    """(n, 4, 3) points and normals: random convex polyhedra, built-in objects, boxes."""
    rng = np.random.default_rng(seed + 100 * mu_index)
    pts, nrm = [], []
    for _ in range(10):
        poly = random_convex_polyhedron(rng)
        p, _, n = sample_on_faces(poly, rng, 4)
        pts.append(p)
        nrm.append(n)
    names = objects.names()
    for k in range(10):
        poly = objects.get(names[k % len(names)])
        p, _, n = sample_on_faces(poly, rng, 4)
        pts.append(p)
        nrm.append(n)
    p, n = _opposed_pairs(rng, PER_MU - len(pts))
    return np.concatenate([np.array(pts), p]), np.concatenate([np.array(nrm), n])


def _same(a, b) -> None:
    assert a.subsets == b.subsets
    assert a.liftable == b.liftable
    assert a.fc_subsets == b.fc_subsets
    assert a.gaiting == b.gaiting
    for ra, rb in zip(a.subset_results, b.subset_results, strict=True):
        assert ra.is_force_closure == rb.is_force_closure
        # Normalising unnormalised normals moves them by an ulp, and the root
        # find then by up to its resolution (margins are exact to that only).
        assert ra.margin == pytest.approx(rb.margin, abs=MARGIN_RESOLUTION)
        assert ra.boundary == rb.boundary
        assert ra.method == rb.method
        if math.isinf(rb.min_mu):
            assert math.isinf(ra.min_mu)
        else:
            assert math.atan(ra.min_mu) == pytest.approx(
                math.atan(rb.min_mu), abs=MARGIN_RESOLUTION
            )


@pytest.mark.parametrize("mu_index", range(len(MUS)))
def test_batch_equals_single(mu_index):
    mu = MUS[mu_index]
    pts, nrm = _grasps(1, mu_index)
    batch = proposition1_batch(pts, nrm, mu)
    assert len(batch) == len(pts)
    lifts = set()
    for g, got in enumerate(batch):
        _same(got, proposition1(pts[g], nrm[g], mu))
        lifts.add(len(got.liftable))
    # The sample exercises several lift-set sizes, gaiting ones included.
    assert len(lifts) >= 3 and max(lifts) >= 3, lifts
    # Unnormalised normals are normalised like the single test does.
    scaled = nrm * np.random.default_rng(mu_index).uniform(0.5, 3.0, (len(nrm), 4, 1))
    for g, got in enumerate(proposition1_batch(pts, scaled, mu)):
        _same(got, proposition1(pts[g], nrm[g], mu))


def test_batch_result_does_not_depend_on_its_neighbours():
    pts, nrm = _grasps(2, 1)
    whole = proposition1_batch(pts, nrm, 0.36)
    order = np.random.default_rng(0).permutation(len(pts))
    shuffled = proposition1_batch(pts[order], nrm[order], 0.36)
    for k, g in enumerate(order):
        _same(shuffled[k], whole[g])
    for g in (0, 7, len(pts) - 1):
        _same(proposition1_batch(pts[g : g + 1], nrm[g : g + 1], 0.36)[0], whole[g])


def test_batch_agrees_with_wrench_lp_reference():
    counts = {"fc": 0, "not": 0, "undecided": 0}
    disagreements = []
    for mu_index, mu in enumerate(MUS):
        pts, nrm = _grasps(3, mu_index)
        for g, res in enumerate(proposition1_batch(pts, nrm, mu)):
            for subset, r in zip(res.subsets, res.subset_results, strict=True):
                if abs(r.margin) < 1e-6:
                    continue
                idx = list(subset)
                ref = reference_force_closure(pts[g, idx], nrm[g, idx], mu)
                counts[ref] += 1
                if ref != "undecided" and r.is_force_closure != (ref == "fc"):
                    disagreements.append((mu, g, subset, r.margin, ref))
    assert not disagreements, disagreements[:5]
    assert counts["fc"] >= 50 and counts["not"] >= 50, counts


def test_empty_batch():
    assert proposition1_batch(np.zeros((0, 4, 3)), np.zeros((0, 4, 3)), 0.36) == []


GOOD_P = np.array([[0.04, 0, 0.01], [-0.04, 0, 0.01], [0.0, 0, 0.025], [0.0, 0, -0.025]])
GOOD_N = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 1.0], [0, 0, -1.0]])


def test_known_answer():
    (r,) = proposition1_batch(GOOD_P[None], GOOD_N[None], 0.36)
    assert r.liftable == (0, 1, 2, 3) and r.gaiting


@pytest.mark.parametrize(
    ("points", "normals", "name"),
    [
        (GOOD_P, GOOD_N, "points4"),  # one grasp without the batch axis
        (GOOD_P[None, :3], GOOD_N[None, :3], "points4"),  # three contacts
        (GOOD_P[None, :, :2], GOOD_N[None, :, :2], "points4"),  # 2-D points
        (np.zeros((2, 4, 3, 1)), np.zeros((2, 4, 3, 1)), "points4"),
        (GOOD_P[None], GOOD_N, "normals4"),
        (np.stack([GOOD_P] * 2), GOOD_N[None], "normals4"),
        (GOOD_P[None], GOOD_N[None, :3], "normals4"),
    ],
)
def test_bad_shapes(points, normals, name):
    with pytest.raises(ShapeError, match=name):
        proposition1_batch(points, normals, 0.36)


def test_bad_values():
    bad = np.stack([GOOD_P, GOOD_P])
    bad[1, 2, 0] = np.nan
    with pytest.raises(NonFiniteInputError):
        proposition1_batch(bad, np.stack([GOOD_N] * 2), 0.36)
    for mu in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(InvalidFrictionError):
            proposition1_batch(GOOD_P[None], GOOD_N[None], mu)
    twice = np.stack([GOOD_P, GOOD_P])
    twice[1, 3] = twice[1, 0]
    with pytest.raises(DegenerateContactsError, match="coincide"):
        proposition1_batch(twice, np.stack([GOOD_N] * 2), 0.36)
    line = np.stack([GOOD_P, np.arange(12.0).reshape(4, 3)])
    with pytest.raises(DegenerateContactsError, match="collinear"):
        proposition1_batch(line, np.stack([GOOD_N] * 2), 0.36)
