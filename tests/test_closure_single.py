"""``force_closure`` of one triple: the compiled single-call path against the batched one."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import random_convex_polyhedron, sample_on_faces
from reference import reference_force_closure

from handgrasp import closure, force_closure, force_closure_triples
from handgrasp.exceptions import HandGraspError

HAVE_JIT = closure._jit_kernel() is not None
MUS = (0.05, 0.36, 1.0, 3.0)


def _triples(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Half on random convex polyhedra, half random points and normals (not unit length)."""
    rng = np.random.default_rng(seed)
    pts, nrm = [], []
    while len(pts) < n // 2:
        poly = random_convex_polyhedron(rng)
        p, _, q = sample_on_faces(poly, rng, 3 * 10)
        pts.extend(p.reshape(10, 3, 3))
        nrm.extend(q.reshape(10, 3, 3))
    p = rng.normal(size=(n - n // 2, 3, 3))
    q = rng.normal(size=(n - n // 2, 3, 3)) * rng.uniform(0.1, 10.0, size=(n - n // 2, 3, 1))
    points = np.concatenate([np.array(pts[: n // 2]), p])
    return points, np.concatenate([np.array(nrm[: n // 2]), q])


@pytest.fixture
def fast_calls(monkeypatch):
    """Records what the single-triple path returned (None: it left the call to the full path)."""
    seen: list[object] = []
    original = closure._single_triple

    def spy(points, normals, alpha):
        out = original(points, normals, alpha)
        seen.append(out)
        return out

    monkeypatch.setattr(closure, "_single_triple", spy)
    return seen


@pytest.mark.parametrize("mu", MUS)
def test_single_triple_equals_the_batched_path(mu, fast_calls):
    pts, nrm = _triples(11, 300)
    batch = force_closure_triples(pts, nrm, mu)
    for k in range(len(pts)):
        r = force_closure(pts[k], nrm[k], mu)
        assert r.is_force_closure == bool(batch.is_force_closure[k])
        assert r.margin == float(batch.margin[k])  # the same arithmetic: exactly equal
        assert r.method == "planar-exact"
    if HAVE_JIT:
        assert all(out is not None for out in fast_calls)  # every call took the fast path
    else:
        assert all(out is None for out in fast_calls)


@pytest.mark.parametrize("mu", (0.2, 0.5))
def test_single_triple_equals_the_numpy_path(mu, monkeypatch):
    pts, nrm = _triples(12, 60)
    fast = [force_closure(p, n, mu) for p, n in zip(pts, nrm, strict=True)]
    monkeypatch.setenv(closure.JIT_ENV, "0")
    for r, p, n in zip(fast, pts, nrm, strict=True):
        ref = force_closure(p, n, mu)
        assert r.is_force_closure == ref.is_force_closure
        assert abs(r.margin - ref.margin) <= closure.MARGIN_RESOLUTION
        assert r.boundary == ref.boundary


def test_single_triple_verdicts_agree_with_the_lp():
    pts, nrm = _triples(13, 80)
    decided = 0
    for mu in (0.2, 0.6):
        for p, n in zip(pts, nrm, strict=True):
            want = reference_force_closure(p, n / np.linalg.norm(n, axis=1, keepdims=True), mu)
            if want == "undecided":
                continue
            decided += 1
            assert force_closure(p, n, mu).is_force_closure == (want == "fc")
    assert decided > 100


def test_inputs_are_not_modified_and_any_array_like_works():
    pts, nrm = _triples(14, 2)
    p, n = pts[0].copy(), nrm[0] * 3.0
    n_before = n.copy()
    r = force_closure(p, n, 0.4)
    np.testing.assert_array_equal(n, n_before)  # normalised in a copy
    p_ro, n_ro = p.copy(), n.copy()
    p_ro.setflags(write=False)
    n_ro.setflags(write=False)
    for args in ((p.tolist(), n.tolist()), (p_ro, n_ro), (p.T.copy().T, n.T.copy().T)):
        other = force_closure(*args, 0.4)
        assert (other.is_force_closure, other.margin) == (r.is_force_closure, r.margin)
    axes = [[1, 0, 0], [-1, 0, 0], [0, 1, 0]]
    ints = force_closure(axes, axes, 1.0)
    floats = force_closure(
        [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]], [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]], 1.0
    )
    assert (ints.is_force_closure, ints.margin) == (floats.is_force_closure, floats.margin)


def _outcome(points, normals, mu):
    try:
        r = force_closure(points, normals, mu)
    except HandGraspError as exc:
        return type(exc).__name__, str(exc)
    return r.is_force_closure, r.margin, r.min_mu, r.boundary, r.method


_GOOD_P = [[0.04, 0.0, 0.0], [-0.04, 0.0, 0.0], [0.0, 0.03, 0.0]]
_GOOD_N = [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]


@pytest.mark.parametrize(
    ("points", "normals"),
    [
        (_GOOD_P, _GOOD_N),
        ([[np.nan, 0, 0], *_GOOD_P[1:]], _GOOD_N),
        (_GOOD_P, [[np.inf, 0, 0], *_GOOD_N[1:]]),
        (_GOOD_P, [[0.0, 0.0, 0.0], *_GOOD_N[1:]]),
        (_GOOD_P, [[1e-12, 0.0, 0.0], *_GOOD_N[1:]]),  # between the two zero-normal limits
        ([_GOOD_P[0], _GOOD_P[0], _GOOD_P[2]], _GOOD_N),  # coincident
        ([[0.0, 0, 0], [0.01, 0, 0], [0.03, 0, 0]], _GOOD_N),  # collinear
        # Nearly collinear: above the test's threshold, below the kernel's (twice as large).
        ([[0.0, 0, 0], [0.05, 0, 0], [0.1, 2e-10, 0]], _GOOD_N),
        ([[0.0, 0, 0], [0.05, 0, 0], [0.1, 1e-6, 0]], _GOOD_N),
        (_GOOD_P[:2], _GOOD_N[:2]),  # two contacts
        (_GOOD_P, _GOOD_N[:2]),  # shapes differ
        ([["a", "b", "c"]] * 3, _GOOD_N),
        ([[1e308, 1e308, 1e308], [-1e308, 0, 0], [0, 1e308, 0]], _GOOD_N),  # sums overflow
    ],
)
def test_bad_and_borderline_inputs_match_the_full_path(points, normals, monkeypatch):
    got = _outcome(points, normals, 0.5)
    monkeypatch.setenv(closure.JIT_ENV, "0")
    want = _outcome(points, normals, 0.5)
    if isinstance(want[0], str):
        assert got == want
    else:
        assert got[0] == want[0] and got[3:] == want[3:]
        assert math.isclose(got[1], want[1], rel_tol=0.0, abs_tol=closure.MARGIN_RESOLUTION)


@pytest.mark.skipif(not HAVE_JIT, reason="numba is not installed: no compiled single-triple path")
@pytest.mark.parametrize(
    ("points", "normals"),
    [
        ([[0.0, 0, 0], [0.05, 0, 0], [0.1, 2e-10, 0]], _GOOD_N),
        (_GOOD_P, [[1e-12, 0.0, 0.0], *_GOOD_N[1:]]),
    ],
)
def test_borderline_triples_are_left_to_the_full_checks(points, normals, fast_calls):
    r = force_closure(points, normals, 0.5)
    assert fast_calls == [None]
    b = force_closure_triples([points], [normals], 0.5)
    assert (r.is_force_closure, r.margin) == (bool(b.is_force_closure[0]), float(b.margin[0]))
