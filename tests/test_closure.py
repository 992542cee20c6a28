"""Force closure: against an independent LP reference, and geometric properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import (
    random_convex_polyhedron,
    random_nonconvex_polyhedron,
    random_rotation,
    sample_on_faces,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import reference_force_closure

from handgrasp import (
    DegenerateContactsError,
    InvalidFrictionError,
    NonFiniteInputError,
    ShapeError,
    force_closure,
    force_closure_triples,
    proposition1,
)
from handgrasp.closure import BOUNDARY_TOL

MU = 0.36


def _random_grasps(seed: int, n_objects: int, per_object: int, k: int):
    rng = np.random.default_rng(seed)
    for j in range(n_objects):
        poly = random_nonconvex_polyhedron(rng) if j % 5 == 4 else random_convex_polyhedron(rng)
        for _ in range(per_object):
            pts, _, nrm = sample_on_faces(poly, rng, k)
            mu = float(rng.choice([0.2, 0.36, 0.6, 1.0]))
            yield pts, nrm, mu


def _compare(grasps, min_each: int) -> None:
    counts = {"fc": 0, "not": 0, "undecided": 0}
    disagreements = []
    for pts, nrm, mu in grasps:
        ref = reference_force_closure(pts, nrm, mu)
        counts[ref] += 1
        if ref == "undecided":
            continue
        got = force_closure(pts, nrm, mu)
        if got.boundary:
            continue
        if got.is_force_closure != (ref == "fc"):
            disagreements.append((pts.tolist(), nrm.tolist(), mu, got))
    assert not disagreements, f"{len(disagreements)} disagreements, first: {disagreements[0]}"
    # The sample must exercise both verdicts.
    assert counts["fc"] >= min_each and counts["not"] >= min_each, counts


def test_three_contacts_agree_with_wrench_lp_reference():
    _compare(_random_grasps(seed=11, n_objects=50, per_object=40, k=3), min_each=200)


def test_four_contacts_agree_with_wrench_lp_reference():
    _compare(_random_grasps(seed=12, n_objects=20, per_object=10, k=4), min_each=30)


def test_batched_matches_single():
    rng = np.random.default_rng(3)
    poly = random_convex_polyhedron(rng)
    pts, _, nrm = sample_on_faces(poly, rng, 3 * 200)
    pts, nrm = pts.reshape(200, 3, 3), nrm.reshape(200, 3, 3)
    batch = force_closure_triples(pts, nrm, MU)
    for i in range(200):
        single = force_closure(pts[i], nrm[i], MU)
        assert single.is_force_closure == bool(batch.is_force_closure[i])
        assert single.margin == pytest.approx(float(batch.margin[i]), abs=1e-9)
    fast = force_closure_triples(pts, nrm, MU, margin=False)
    np.testing.assert_array_equal(fast.is_force_closure, batch.is_force_closure)


def test_margin_is_the_friction_threshold():
    # FC exactly when mu exceeds min_mu: check just above and just below.
    rng = np.random.default_rng(4)
    poly = random_convex_polyhedron(rng)
    checked = 0
    for _ in range(300):
        pts, _, nrm = sample_on_faces(poly, rng, 3)
        r = force_closure(pts, nrm, MU)
        if not math.isfinite(r.min_mu) or r.min_mu < 1e-3:
            continue
        assert force_closure(pts, nrm, r.min_mu * 1.001).is_force_closure
        assert not force_closure(pts, nrm, r.min_mu * 0.999).is_force_closure
        assert (r.margin > 0) == r.is_force_closure
        checked += 1
    assert checked >= 50


# --------------------------------------------------------------------------- #
# Known answers.
# --------------------------------------------------------------------------- #


def test_box_antipodal_pair_with_third_contact():
    pts = np.array([[0.04, 0.0, 0.0], [-0.04, 0.0, 0.0], [0.0, 0.03, 0.0]])
    nrm = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]])
    r = force_closure(pts, nrm, MU)
    assert r.is_force_closure
    assert r.margin == pytest.approx(math.atan(MU), abs=1e-9)  # FC for any mu > 0
    # Offset pair: the pair direction leaves each normal by atan(0.01/0.04).
    pts[1] = [-0.04, -0.02, 0.0]
    assert force_closure(pts, nrm, MU).min_mu == pytest.approx(0.25, rel=1e-7)


def test_three_contacts_on_one_face_are_not_force_closure():
    pts = np.array([[0, 0, 0.0], [0.01, 0, 0], [0, 0.01, 0]])
    nrm = np.tile([0, 0, 1.0], (3, 1))
    r = force_closure(pts, nrm, 5.0)
    assert not r.is_force_closure and math.isinf(r.min_mu)


def test_two_contacts_never_force_closure():
    r = force_closure([[1, 0, 0], [-1, 0, 0]], [[1, 0, 0], [-1, 0, 0]], 10.0)
    assert not r.is_force_closure and r.method == "rank-deficient"


def test_proposition1_on_a_box():
    # Two antipodal pairs in the x-z plane: every triple is FC.
    pts = np.array([[0.04, 0, 0.01], [-0.04, 0, 0.01], [0.0, 0, 0.025], [0.0, 0, -0.025]])
    nrm = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 1.0], [0, 0, -1.0]])
    r = proposition1(pts, nrm, MU)
    assert r.liftable == (0, 1, 2, 3) and r.gaiting
    # Move contact 3 onto the top face: only triples with the x pair stay FC.
    pts[3] = [0.01, 0.0, 0.025]
    nrm[3] = [0, 0, 1.0]
    r = proposition1(pts, nrm, MU)
    assert r.liftable == (2, 3) and not r.gaiting
    assert r.fc_subsets == ((0, 1, 3), (0, 1, 2))


# --------------------------------------------------------------------------- #
# Properties.
# --------------------------------------------------------------------------- #

_seeds = st.integers(min_value=0, max_value=2**32 - 1)


@settings(max_examples=150, deadline=None)
@given(seed=_seeds, k=st.sampled_from([3, 3, 4]), scale=st.floats(1e-2, 1e2))
def test_invariant_under_rigid_motion_and_scaling(seed, k, scale):
    rng = np.random.default_rng(seed)
    poly = random_convex_polyhedron(rng)
    pts, _, nrm = sample_on_faces(poly, rng, k)
    rot = random_rotation(rng)
    shift = rng.normal(size=3)
    base = force_closure(pts, nrm, MU)
    moved = force_closure(scale * pts @ rot.T + shift, nrm @ rot.T, MU)
    if abs(base.margin) > 1e-6:
        assert moved.is_force_closure == base.is_force_closure
    tol = 1e-7 if k == 3 else 5e-3  # four contacts: margin from the pyramid bracket
    assert moved.margin == pytest.approx(base.margin, abs=tol)


def _cone_axes_in_half_space(rng, h, k, alpha, slack):
    """Inward normals within pi/2 - alpha - slack of h: every cone force has f.h > 0."""
    out = []
    while len(out) < k:
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        if math.acos(np.clip(u @ h, -1, 1)) < 0.5 * math.pi - alpha - slack:
            out.append(u)
    return np.array(out)


@settings(max_examples=150, deadline=None)
@given(seed=_seeds, k=st.sampled_from([3, 4]), mu=st.floats(0.05, 2.0))
def test_cones_in_one_half_space_are_never_force_closure(seed, k, mu):
    rng = np.random.default_rng(seed)
    h = rng.normal(size=3)
    h /= np.linalg.norm(h)
    u = _cone_axes_in_half_space(rng, h, k, math.atan(mu), slack=1e-3)
    pts = rng.normal(size=(k, 3))
    assert not force_closure(pts, -u, mu).is_force_closure


@settings(max_examples=100, deadline=None)
@given(seed=_seeds, tilt=st.floats(0.05, 0.8))
def test_normals_in_one_half_space_can_be_force_closure(seed, tilt):
    # Both pair normals and the third lean the same way (all outward normals
    # have a positive z), yet friction closes the grasp: the pair is
    # antipodal within the cones and the third cone meets the pair's line.
    mu = MU
    s = tilt * mu
    pts = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
    u = np.array([[1.0, 0, -s], [-1.0, 0, -s], [0, -1.0, -s]])
    nrm = -u / np.linalg.norm(u, axis=1, keepdims=True)
    assert np.all(nrm[:, 2] > 0)
    rng = np.random.default_rng(seed)
    rot, shift = random_rotation(rng), rng.normal(size=3)
    assert force_closure(pts @ rot.T + shift, nrm @ rot.T, mu).is_force_closure


@settings(max_examples=100, deadline=None)
@given(seed=_seeds, t=st.floats(-3.0, 3.0), mu=st.floats(0.1, 1.0))
def test_figure2_concurrent_case(seed, t, mu):
    # An antipodal pair P1, P2 inside the cones, and a third contact whose
    # cone axis hits the pair's line L_12 at any point y(t): the three forces
    # can be coplanar and concurrent (Fig. 2, case 1), so the grasp is FC.
    rng = np.random.default_rng(seed)
    p1, p2 = np.array([-1.0, 0, 0]), np.array([1.0, 0, 0])
    n1, n2 = np.array([-1.0, 0, 0]), np.array([1.0, 0, 0])
    p3 = np.array([rng.uniform(-2, 2), rng.uniform(0.5, 2), 0.0])
    y = np.array([t, 0.0, 0.0])
    n3 = (p3 - y) / np.linalg.norm(p3 - y)  # inward axis points at y
    rot = random_rotation(rng)
    pts, nrm = np.array([p1, p2, p3]) @ rot.T, np.array([n1, n2, n3]) @ rot.T
    assert force_closure(pts, nrm, mu).is_force_closure


@settings(max_examples=100, deadline=None)
@given(seed=_seeds, a=st.floats(0.2, 2.0), b=st.floats(0.2, 2.0), mu=st.floats(0.02, 1.0))
def test_figure2_parallel_case(seed, a, b, mu):
    # Three parallel normal forces, the middle one of opposite sense
    # (Fig. 2, case 2): FC for any friction. With the opposite force outside,
    # the moments cannot balance unless friction is large.
    rng = np.random.default_rng(seed)
    rot = random_rotation(rng)
    h = 0.5
    pts = np.array([[-a, 0, -h], [0.0, 0, h], [b, 0, -h]])
    nrm = np.array([[0, 0, -1.0], [0, 0, 1.0], [0, 0, -1.0]])
    assert force_closure(pts @ rot.T, nrm @ rot.T, mu).is_force_closure
    outside = np.array([[-a, 0, -h], [b, 0, -h], [b + 1.0, 0, h]])
    nrm_out = np.array([[0, 0, -1.0], [0, 0, -1.0], [0, 0, 1.0]])
    r = force_closure(outside @ rot.T, nrm_out @ rot.T, mu)
    # The only planar internal forces tilt the outer forces by at least this.
    assert r.min_mu > 0.0
    assert r.boundary or r.is_force_closure == (mu > r.min_mu)


# --------------------------------------------------------------------------- #
# Bad input.
# --------------------------------------------------------------------------- #

GOOD_P = [[0.04, 0, 0], [-0.04, 0, 0], [0, 0.03, 0]]
GOOD_N = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]]


@pytest.mark.parametrize("mu", [0.0, -0.3, float("nan"), float("inf"), "abc", None, True])
def test_bad_mu(mu):
    with pytest.raises(InvalidFrictionError, match="positive finite"):
        force_closure(GOOD_P, GOOD_N, mu)


def test_nan_and_inf_inputs():
    bad = [row[:] for row in GOOD_P]
    bad[1][2] = float("nan")
    with pytest.raises(
        NonFiniteInputError, match=r"points must be finite, found nan at index \(1, 2\)"
    ):
        force_closure(bad, GOOD_N, MU)
    badn = [row[:] for row in GOOD_N]
    badn[0][0] = float("inf")
    with pytest.raises(NonFiniteInputError, match="normals"):
        force_closure(GOOD_P, badn, MU)


@pytest.mark.parametrize(
    ("points", "normals", "match"),
    [
        ([[0, 0, 0, 1]], [[1, 0, 0]], r"points has shape \(1, 4\), expected \(n, 3\)"),
        (GOOD_P, GOOD_N[:2], r"normals has shape \(2, 3\)"),
        ([1, 2, 3], GOOD_N, r"points has shape \(3,\)"),
    ],
)
def test_wrong_shapes(points, normals, match):
    with pytest.raises(ShapeError, match=match):
        force_closure(points, normals, MU)


def test_coincident_and_collinear_contacts():
    with pytest.raises(DegenerateContactsError, match="contacts 0 and 2 coincide"):
        force_closure([[0, 0, 0], [1, 0, 0], [0, 0, 0]], GOOD_N, MU)
    with pytest.raises(DegenerateContactsError, match="collinear"):
        force_closure([[0, 0, 0], [1, 0, 0], [2, 0, 0]], GOOD_N, MU)
    with pytest.raises(DegenerateContactsError, match="collinear"):
        proposition1([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]], [*GOOD_N, [0, 0, 1.0]], MU)


def test_batched_rejects_bad_shapes():
    with pytest.raises(ShapeError, match=r"\(n, 3, 3\)"):
        force_closure_triples(np.zeros((4, 2, 3)), np.zeros((4, 2, 3)), MU)


def test_boundary_tolerance_is_tiny():
    assert 0 < BOUNDARY_TOL <= 1e-8
