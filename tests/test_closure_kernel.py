"""The three-contact kernel: compiled (numba) and NumPy paths, against each other and the LP."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import random_convex_polyhedron, sample_on_faces
from reference import reference_force_closure

from handgrasp import _fc3, closure, force_closure_triples
from handgrasp.closure import MARGIN_RESOLUTION, _triples

MUS = (0.05, 0.2, 0.36, 1.0, 3.0)
HAVE_JIT = closure._jit_kernel() is not None


def _random_triples(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Half on random convex polyhedra (realistic), half fully random (every geometry)."""
    rng = np.random.default_rng(seed)
    pts, nrm = [], []
    while len(pts) < n // 2:
        poly = random_convex_polyhedron(rng)
        p, _, q = sample_on_faces(poly, rng, 3 * 20)
        pts.extend(p.reshape(20, 3, 3))
        nrm.extend(q.reshape(20, 3, 3))
    p = rng.normal(size=(n - n // 2, 3, 3))
    q = rng.normal(size=(n - n // 2, 3, 3))
    q /= np.linalg.norm(q, axis=2, keepdims=True)
    points = np.concatenate([np.array(pts[: n // 2]), p])
    return points, np.concatenate([np.array(nrm[: n // 2]), q])


@pytest.mark.skipif(not HAVE_JIT, reason="numba is not installed: only the NumPy path exists")
@pytest.mark.parametrize("mu", MUS)
def test_compiled_and_numpy_paths_agree(mu):
    pts, nrm = _random_triples(21, 4000)
    alpha = math.atan(mu)
    v_np, m_np = _triples(pts, nrm, alpha, True, MARGIN_RESOLUTION, jit=False)
    v_jit, m_jit = _triples(pts, nrm, alpha, True, MARGIN_RESOLUTION, jit=True)
    np.testing.assert_array_equal(v_jit, v_np)
    # Both are within the resolution above alpha*, so within it of each other.
    np.testing.assert_allclose(m_jit, m_np, rtol=0.0, atol=MARGIN_RESOLUTION)
    if mu >= 0.2:  # at mu = 0.05 hardly a random triple is FC; margins still compared
        assert 0 < v_np.sum() < len(v_np)
    # Verdict-only calls give the same verdicts.
    v_fast, m_fast = _triples(pts, nrm, alpha, False, MARGIN_RESOLUTION, jit=True)
    np.testing.assert_array_equal(v_fast, v_np)
    assert np.all(np.isnan(m_fast))


@pytest.mark.skipif(not HAVE_JIT, reason="numba is not installed: only the NumPy path exists")
def test_paths_agree_at_a_fine_resolution():
    pts, nrm = _random_triples(22, 2000)
    alpha = math.atan(0.36)
    _, m_np = _triples(pts, nrm, alpha, True, 1e-13, jit=False)
    _, m_jit = _triples(pts, nrm, alpha, True, 1e-13, jit=True)
    np.testing.assert_allclose(m_jit, m_np, rtol=0.0, atol=1e-13)


@pytest.mark.parametrize("jit", [False, True])
def test_margin_brackets_the_lp_threshold(jit):
    # The LP reference decides FC just above and just below alpha* (where it
    # can: pyramids of 32 sides leave a band of relative width ~5e-3 undecided).
    if jit and not HAVE_JIT:
        pytest.skip("numba is not installed")
    pts, nrm = _random_triples(23, 240)
    alpha = math.atan(0.36)
    _, margins = _triples(pts, nrm, alpha, True, MARGIN_RESOLUTION, jit=jit)
    star = alpha - margins
    checked = 0
    for i in range(len(pts)):
        if not 0.02 < star[i] < 1.4:
            continue
        above = reference_force_closure(pts[i], nrm[i], math.tan(star[i] * 1.01))
        below = reference_force_closure(pts[i], nrm[i], math.tan(star[i] * 0.99))
        assert above != "not", (i, star[i])
        assert below != "fc", (i, star[i])
        checked += above == "fc" and below == "not"
    assert checked >= 60, checked


@pytest.mark.parametrize("jit", [False, True])
def test_verdicts_agree_with_lp_reference(jit):
    if jit and not HAVE_JIT:
        pytest.skip("numba is not installed")
    pts, nrm = _random_triples(24, 300)
    counts = {"fc": 0, "not": 0}
    for mu in (0.2, 1.0):
        verdict, margins = _triples(pts, nrm, math.atan(mu), True, MARGIN_RESOLUTION, jit=jit)
        for i in range(len(pts)):
            ref = reference_force_closure(pts[i], nrm[i], mu)
            if ref == "undecided":  # alpha* within the pyramids' band of alpha
                continue
            assert verdict[i] == (ref == "fc"), (mu, i, margins[i])
            counts[ref] += 1
    assert min(counts.values()) >= 50, counts


def test_numpy_path_is_used_when_switched_off(monkeypatch):
    pts, nrm = _random_triples(25, 200)
    monkeypatch.setenv(closure.JIT_ENV, "0")
    try:
        assert closure._jit_kernel() is None
        off = force_closure_triples(pts, nrm, 0.36)
        with pytest.raises(RuntimeError, match="numba"):
            _triples(pts, nrm, 0.3, False, MARGIN_RESOLUTION, jit=True)
    finally:
        monkeypatch.delenv(closure.JIT_ENV)
    assert (closure._jit_kernel() is not None) == HAVE_JIT
    on = force_closure_triples(pts, nrm, 0.36)
    np.testing.assert_array_equal(off.is_force_closure, on.is_force_closure)
    np.testing.assert_allclose(off.margin, on.margin, rtol=0.0, atol=MARGIN_RESOLUTION)


@pytest.mark.parametrize("jit", [False, True])
def test_threshold_sits_at_a_break_or_a_sign_change(jit):
    # alpha* is where the verdict flips: FC just above, not just below.
    if jit and not HAVE_JIT:
        pytest.skip("numba is not installed")
    pts, nrm = _random_triples(26, 1000)
    alpha = math.atan(0.36)
    _, margins = _triples(pts, nrm, alpha, True, MARGIN_RESOLUTION, jit=jit)
    star = alpha - margins
    inside = (star > 1e-6) & (star < 0.5 * math.pi - 1e-6)
    frames = _fc3.triple_frames(pts[inside], nrm[inside])
    s = star[inside]
    assert np.all(_fc3.slack(frames, s + 1e-12) > 0.0)
    assert np.all(_fc3.slack(frames, s - MARGIN_RESOLUTION - 1e-12) <= 0.0)
    assert inside.sum() >= 300


def test_box_known_answers_on_both_paths():
    # Antipodal pair plus a third contact: alpha* = 0 (FC for any friction);
    # offset pair: alpha* = atan(0.25) exactly.
    pts = np.array([[[0.04, 0.0, 0.0], [-0.04, 0.0, 0.0], [0.0, 0.03, 0.0]]])
    nrm = np.array([[[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]]])
    offset = pts.copy()
    offset[0, 1] = [-0.04, -0.02, 0.0]
    for jit in (False, True) if HAVE_JIT else (False,):
        _, m = _triples(pts, nrm, math.atan(0.36), True, MARGIN_RESOLUTION, jit=jit)
        assert m[0] == pytest.approx(math.atan(0.36), abs=MARGIN_RESOLUTION)
        _, m = _triples(offset, nrm, math.atan(0.36), True, MARGIN_RESOLUTION, jit=jit)
        assert math.atan(0.36) - m[0] == pytest.approx(math.atan(0.25), abs=MARGIN_RESOLUTION)


_PROBE = (
    "from handgrasp import closure; "
    "r = closure.force_closure([[0.04, 0, 0], [-0.04, -0.02, 0], [0, 0.03, 0]], "
    "[[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]], 0.36); "
    "print(closure._jit_kernel() is not None, repr(r.min_mu))"
)


@pytest.mark.skipif(not HAVE_JIT, reason="numba is not installed")
def test_kernel_caches_in_numba_cache_dir_and_works_without_any_cache(tmp_path):
    """NUMBA_CACHE_DIR receives the compiled kernel; with no usable cache folder at all
    (as for a read-only install and no user cache) the kernel is compiled in memory."""
    cache = tmp_path / "numba-cache"
    base = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    base.pop(closure.JIT_ENV, None)
    runs = [
        subprocess.Popen(
            [sys.executable, "-c", _PROBE],
            env={**base, **extra},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for extra in (
            {"NUMBA_CACHE_DIR": str(cache)},
            {"NUMBA_CACHE_LOCATOR_CLASSES": "ZipCacheLocator"},
        )
    ]
    for proc in runs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        used, min_mu = out.split()
        assert used == "True"
        assert float(min_mu) == pytest.approx(0.25, rel=1e-7)
    assert any(cache.rglob("_fc3_jit.*.nbi")), sorted(p.name for p in cache.rglob("*"))
