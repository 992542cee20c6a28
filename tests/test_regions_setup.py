"""The batched and compiled set-ups of a regions construction against the code they replaced."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from handgrasp import objects
from handgrasp import region_sets as rs
from handgrasp import regions as reg
from handgrasp.cones import direction_in_cone
from handgrasp.initial import find_initial_grasps
from handgrasp.polyhedron import Polyhedron


def _unit_rows(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_pair_tests_match_the_pairwise_cone_tests():
    """inside / orientation of the batched tests equal one direction_in_cone call per
    direction (the former code), bit for bit, on random contacts and near-boundary ones."""
    rng = np.random.default_rng(7)
    seen_inside = {True: 0, False: 0}
    seen_orient = {1: 0, -1: 0, 0: 0}
    for trial in range(400):
        pts = rng.standard_normal((3, 3)) * 0.05
        u = _unit_rows(rng, 3)
        if trial % 3:  # axes towards (or away from) the others, so that every outcome occurs
            u = (pts.mean(axis=0) - pts) * (-1.0) ** trial + 0.02 * rng.standard_normal((3, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
        alpha = math.atan(rng.uniform(0.1, 1.2))
        inside, orient = reg._pair_tests(pts, u, alpha)
        for a in range(3):
            for b in range(3):
                if a == b:
                    continue
                want = bool(
                    direction_in_cone(pts[a] - pts[b], u[b], alpha)
                    or direction_in_cone(pts[b] - pts[a], u[b], alpha)
                )
                assert inside[(a, b)] is want
                seen_inside[want] += 1
                if a < b:
                    d = pts[b] - pts[a]
                    if direction_in_cone(d, u[a], alpha) and direction_in_cone(-d, u[b], alpha):
                        o = 1
                    elif direction_in_cone(-d, u[a], alpha) and direction_in_cone(d, u[b], alpha):
                        o = -1
                    else:
                        o = 0
                    assert orient[(a, b)] == o
                    seen_orient[o] += 1
    assert min(seen_inside.values()) > 10, seen_inside
    assert min(seen_orient.values()) > 10, seen_orient


def _chain_row(cones, t_min, t_max, n):
    """The chain rows as the set-up packed them before the templates, one cone block of
    11 columns after another (broadcast over n rows), void blocks after the cones."""
    row = np.zeros((n, rs.CHAIN_WIDTH))
    for j in range(3):
        blk = row[:, 11 * j : 11 * (j + 1)]
        if j < len(cones):
            c, sc, d, g, k = cones[j]
            blk[:, 0:3], blk[:, 3], blk[:, 4:7], blk[:, 7], blk[:, 8:11] = c, sc, d, g, k
        else:
            blk[:, 2], blk[:, 10] = 1.0, 1.0
    row[:, -2], row[:, -1] = t_min, t_max
    return row


def test_chain_template_is_a_row_of_chain_row():
    """The same numbers in the same places as the per-row packing (_chain_row), for one
    to three cones; the axis negation equals the packing of the negated axes."""
    rng = np.random.default_rng(11)
    for trial in range(200):
        k = 1 + trial % 3
        cones = [
            (
                rng.standard_normal(3),
                float(rng.choice([0.0, 1.0, -1.0])),
                rng.standard_normal(3),
                float(rng.standard_normal()),
                _unit_rows(rng, 1)[0],
            )
            for _ in range(k)
        ]
        t0, t1 = float(rng.uniform(-1, 1)), float(rng.choice([1.0, np.inf]))
        row = rs.chain_template(cones, t0, t1)
        want = _chain_row(cones, t0, t1, 1)[0]
        assert row.shape == (rs.CHAIN_WIDTH,)
        assert row.tobytes() == want.tobytes()
        if k == 3:
            negated = [(c, s, d, g, -1.0 * ax) for c, s, d, g, ax in cones]
            want_neg = _chain_row(negated, t0, t1, 1)[0]
            assert (row * rs.CHAIN_NEGATE_AXES).tobytes() == want_neg.tobytes()


@pytest.mark.skipif(reg.compiled("_sets_jit") is None, reason="numba is not installed")
def test_compiled_pair_tests_are_the_numpy_ones():
    """step_one's inside and orientation tables are _pair_tests' dictionaries on random
    and near-boundary contacts (any faces: the pair tests read only the contacts)."""
    rng = np.random.default_rng(8)
    fa = objects.get("box").face_arrays
    kernel = reg.compiled("_sets_jit")
    seen = set()
    for trial in range(300):
        pts = rng.standard_normal((3, 3)) * 0.05
        u = _unit_rows(rng, 3)
        if trial % 3:
            u = (pts.mean(axis=0) - pts) * (-1.0) ** trial + 0.02 * rng.standard_normal((3, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
        alpha = math.atan(rng.uniform(0.1, 1.2))
        inside, orient = reg._pair_tests(pts, u, alpha)
        n = len(fa.normals)
        ins, ori, *_ = kernel.step_one(
            pts, u, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, dtype=bool), 1.0, 0.0,
            math.cos(alpha), False, np.zeros(0), fa.normals, fa.offsets, fa.origins, fa.axes,
            fa.bounds, reg._face_centres_uv(fa), fa.radii, math.tan(alpha),
            *reg._face_rings(fa),
        )  # fmt: skip
        assert {k: bool(ins[k]) for k in inside} == inside
        assert {k: int(ori[k]) for k in orient} == orient
        seen |= {(bool(ins[k]), int(ori[k])) for k in orient}
    # Every outcome (an antipodal pair has P_a in the double cone at P_b).
    assert seen == {(False, 0), (True, 0), (True, 1), (True, -1)}, seen


class _SetupReached(Exception):
    pass


def _setup_inputs(poly, grasp, completion, only=None):
    """The arguments contact_regions passes to _set_table (the construction stops there)."""
    seen = []

    def stop(*args):
        seen.append(args)
        raise _SetupReached

    real, reg._set_table = reg._set_table, stop
    try:
        reg.contact_regions(poly, grasp, MU_SETUP, completion=completion, only=only)
    except _SetupReached:
        pass
    finally:
        reg._set_table = real
    return seen[0]


MU_SETUP = 0.36


def _same_setup(args):
    """The compiled pair tests, step 1 and set-up (``_set_table``) against the NumPy
    ones (``_set_table_numpy``): the table bit for bit, the certificates, ``inside``."""
    table, certs, inside = reg._set_table(*args)
    want_table, want_certs, want_inside = reg._set_table_numpy(*args)
    for name in ("kind", "face", "apex", "axis", "other", "sense", "chain", "chain_of"):
        got, want = getattr(table, name), getattr(want_table, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        assert got.tobytes() == want.tobytes(), name  # bit for bit, signs of zeros included
    for got, want in zip(certs, want_certs, strict=True):
        assert got.dtype == want.dtype and np.array_equal(got, want)
    assert inside == want_inside
    return table


@pytest.mark.skipif(reg.compiled("_setup_jit") is None, reason="numba is not installed")
def test_compiled_setup_equals_the_numpy_blocks():
    """Rows, chain rows and certificates of the compiled set-up are the NumPy set-up's,
    byte for byte: built-ins, three seeds, two grasps each, with and without the
    completion, on every face and on every other face."""
    kinds = set()
    for name in objects.names():
        poly = objects.get(name)
        for seed in range(3):
            rng = np.random.default_rng(seed)
            for g in find_initial_grasps(poly, MU_SETUP, rng, count=2, check_regions=False):
                for completion in (True, False):
                    for only in (None, np.arange(0, poly.n_faces, 2)):
                        table = _same_setup(_setup_inputs(poly, g, completion, only))
                        kinds |= set(table.kind.tolist())
    assert kinds == {rs.CONE, rs.RAY, rs.LINE, rs.CHAIN}


@pytest.mark.skipif(reg.compiled("_setup_jit") is None, reason="numba is not installed")
def test_compiled_setup_equals_numpy_on_a_large_mesh():
    """Above _BATCH_DISKS the concurrent points' disk tests run pair by pair in both
    set-ups; the arrays still agree (an icosphere of 20 480 faces)."""
    poly = Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=5, radius=0.05))
    assert 3 * len(reg._CONCURRENT_T) * poly.n_faces > reg._BATCH_DISKS
    g = find_initial_grasps(poly, MU_SETUP, np.random.default_rng(0), count=1, check_regions=False)
    args = _setup_inputs(poly, g[0], True)
    assert reg._step1(*args).z_ok is None  # the NumPy step 1 goes pair by pair
    table = _same_setup(args)
    assert (table.kind == rs.CHAIN).sum() > 0


@pytest.mark.skipif(reg.compiled("_setup_jit") is None, reason="numba is not installed")
def test_compiled_face_decisions_equal_the_numpy_steps(monkeypatch):
    """face_decisions gives _decisions' faces, lift bits, paper contacts and faces to
    clip, and the certificates' statuses, on real assemblies with their own statuses
    and with random ones (fixed seed), with and without the completion."""
    kernel = reg.compiled("_setup_jit")
    assemblies = []
    real = reg._Assembly.regions

    def keep(self, inside, completion):
        assemblies.append(self)
        return real(self, inside, completion)

    monkeypatch.setattr(reg._Assembly, "regions", keep)
    for name in ("pentakis60", "box", "l_block", "frustum14"):
        poly = objects.get(name)
        rng = np.random.default_rng(2)
        for g in find_initial_grasps(poly, MU_SETUP, rng, count=2, check_regions=False):
            reg.contact_regions(poly, g, MU_SETUP)
    rng = np.random.default_rng(23)
    fast_faces = geo_faces = 0
    for a in assemblies:
        n_faces = len(a.fa.normals)
        min_area = a.tol * a.tol
        for trial in range(12):
            status = a.status if trial == 0 else rng.integers(0, 3, len(a.status))
            a_status, a.status = a.status, status
            try:
                for completion in (True, False):
                    cstat, fast, code, i_paper, geo = kernel.face_decisions(
                        a.status, a.sets, a.face, a.tri, a.first, n_faces, completion,
                        a.fa.areas, min_area,
                    )  # fmt: skip
                    want_cstat = a.cert_status()
                    np.testing.assert_array_equal(cstat, want_cstat)
                    live = np.flatnonzero(want_cstat > rs.OUT)
                    want = a._decisions(live, want_cstat, completion, min_area)
                    for got, exp in zip((fast, code, i_paper, geo), want, strict=True):
                        np.testing.assert_array_equal(got, exp)
                    fast_faces += len(fast)
                    geo_faces += len(geo)
            finally:
                a.status = a_status
    assert fast_faces > 50 and geo_faces > 50, (fast_faces, geo_faces)


@pytest.mark.skipif(reg.compiled("_overlay_jit") is None, reason="numba is not installed")
def test_compiled_patch_ids_equal_the_numpy_numbering(monkeypatch):
    """patch_ids numbers the patches as the NumPy steps do (components of same-lift
    regions on one face or adjacent faces, largest total first, near-equal totals in
    the order of their first regions): random regions on an icosphere, with exact ties
    and totals within the tie bound (fixed seeds)."""
    poly = Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=2, radius=0.05))
    fa = poly.face_arrays
    rng = np.random.default_rng(31)
    patches = 0
    for trial in range(200):
        n = int(rng.integers(1, 120))
        face = np.sort(rng.integers(0, poly.n_faces, n))
        lift_id = rng.integers(0, len(reg.LIFT_SETS), n)
        area = rng.choice([1e-4, 2e-4, 1e-4 * (1 + 1e-11)], n) if trial % 2 else rng.random(n)
        got = reg._patch_ids(fa, face, lift_id, area)
        monkeypatch.setenv("HANDGRASP_JIT", "0")
        want = reg._patch_ids(fa, face, lift_id, area)
        monkeypatch.delenv("HANDGRASP_JIT")
        np.testing.assert_array_equal(got, want)
        patches += int(want.max()) + 1
    assert patches > 2000


@pytest.mark.skipif(reg.compiled("_sets_jit") is None, reason="numba is not installed")
def test_gathered_samples_are_the_stores_ranges():
    """The compiled copy of a sample store's ranges is the NumPy gather (expand_ranges
    and indexing): the same points, faces in the order asked, and their starts."""
    kernel = reg.compiled("_sets_jit")
    poly = objects.get("pentakis60")
    tol = reg.DEFAULT_TOLERANCE * poly.size
    store = reg._SampleStore(poly.n_faces)
    rng = np.random.default_rng(41)
    for _ in range(20):
        faces = np.sort(rng.choice(poly.n_faces, int(rng.integers(1, 30)), replace=False))
        rows, uv, xyz = store.get(poly.face_arrays, faces, tol)
        guv, gxyz, start = kernel.gather_ranges(
            store.uv, store.xyz, store.start[faces], store.count[faces]
        )
        assert guv.tobytes() == uv.tobytes() and gxyz.tobytes() == xyz.tobytes()
        np.testing.assert_array_equal(start, np.searchsorted(rows, np.arange(len(faces) + 1)))


@pytest.mark.skipif(reg.compiled("_sets_jit") is None, reason="numba is not installed")
def test_compiled_disk_tests_equal_the_numpy_path(monkeypatch):
    """disks_meet_faces answers as the NumPy disk test on every (face, apex, sign): apexes
    around the built-ins (non-convex faces included) at random, the face's enclosing
    circle deciding some and the ring distances others; both answers occur."""
    rng = np.random.default_rng(43)
    answers = np.zeros(2, dtype=int)
    for name in objects.names():
        poly = objects.get(name)
        fa = poly.face_arrays
        n = 4000
        faces = rng.integers(0, poly.n_faces, n)
        apex = fa.centres[faces] + rng.normal(scale=0.6 * poly.size, size=(n, 3))
        sign = rng.choice([1.0, -1.0], n)
        for alpha in (0.2, math.atan(0.36), 1.2):
            got = reg.disk_meets_faces(fa, faces, apex, sign, alpha)
            one = reg.disk_meets_faces(fa, faces, apex, 1.0, alpha)
            monkeypatch.setenv("HANDGRASP_JIT", "0")
            want = reg.disk_meets_faces(fa, faces, apex, sign, alpha)
            want_one = reg.disk_meets_faces(fa, faces, apex, 1.0, alpha)
            monkeypatch.delenv("HANDGRASP_JIT")
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(one, want_one)
            answers += np.bincount(want.astype(int), minlength=2)
    assert (answers > 1000).all(), answers
