"""Ferrari-Canny L1 epsilon (ranking.epsilon_l1): known cases, an LP reference, invariances."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from handgrasp.ranking import epsilon_l1, primitive_wrenches, torque_length

MU = 0.36


def _box_grasp(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Four contacts on a box 6 cm long, 4 cm wide: on -x and +x, on -y and +y."""
    hx, hy = 0.03, 0.02
    jitter = rng.uniform(-0.005, 0.005, size=(4, 2))
    points = np.array(
        [
            [-hx, jitter[0, 0], jitter[0, 1]],
            [hx, jitter[1, 0], jitter[1, 1]],
            [jitter[2, 0], -hy, jitter[2, 1]],
            [jitter[3, 0], hy, jitter[3, 1]],
        ]
    )
    normals = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, 1.0, 0]])
    return points, normals


def _ray_length(w: np.ndarray, u: np.ndarray) -> float:
    """Largest t with t u in conv(w), by LP (independent of qhull)."""
    k = len(w)
    # variables: lambda (k), t; maximise t s.t. W^T lambda - t u = 0, sum lambda = 1.
    a_eq = np.zeros((7, k + 1))
    a_eq[:6, :k] = w.T
    a_eq[:6, k] = -u
    a_eq[6, :k] = 1.0
    b_eq = np.r_[np.zeros(6), 1.0]
    c = np.zeros(k + 1)
    c[k] = -1.0
    res = linprog(c, A_eq=a_eq, b_eq=b_eq, bounds=[(0, None)] * k + [(None, None)])
    assert res.status == 0
    return float(res.x[k])


def test_two_contacts_and_frictionless_contacts_have_zero_epsilon():
    # Two antipodal contacts cannot resist a torque about their common line, and
    # frictionless contacts at face centres no torque at all: the hull is flat.
    p = np.array([[-0.03, 0, 0], [0.03, 0, 0]])
    n = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    assert epsilon_l1(p, n, MU, np.zeros(3), 0.03) == 0.0
    faces = np.vstack([np.eye(3), -np.eye(3)])
    assert epsilon_l1(0.02 * faces, faces, 1e-12, np.zeros(3), 0.02) == 0.0


def test_not_force_closure_is_zero():
    # All four contacts on one face: every force pushes the same way.
    p = np.array([[0.0, 0, 0.02], [0.01, 0, 0.02], [0, 0.01, 0.02], [0.01, 0.01, 0.02]])
    n = np.tile([0.0, 0.0, 1.0], (4, 1))
    assert epsilon_l1(p, n, MU, np.zeros(3), 0.03) == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_an_lp_reference(seed):
    rng = np.random.default_rng(seed)
    p, n = _box_grasp(rng)
    length = torque_length(p, np.zeros(3))
    eps = epsilon_l1(p, n, MU, np.zeros(3), length)
    assert eps > 0.0
    w = primitive_wrenches(p, n, MU, np.zeros(3), length)
    # Every direction's ray leaves the hull no closer than epsilon ...
    dirs = rng.normal(size=(40, 6))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rays = np.array([_ray_length(w, u) for u in dirs])
    assert rays.min() >= eps - 1e-9
    # ... and along the normal of the nearest facet it leaves at exactly epsilon.
    from scipy.spatial import ConvexHull

    eq = ConvexHull(w).equations
    nearest = eq[np.argmin(-eq[:, -1]), :6]
    assert _ray_length(w, nearest) == pytest.approx(eps, rel=1e-6)


@pytest.mark.parametrize("seed", [3, 4, 5, 6])
def test_invariant_under_rigid_motion(seed):
    rng = np.random.default_rng(seed)
    p, n = _box_grasp(rng)
    centre = rng.uniform(-0.005, 0.005, 3)
    length = 0.05
    rot = Rotation.random(random_state=seed).as_matrix()
    shift = rng.uniform(-1.0, 1.0, 3)
    before = epsilon_l1(p, n, MU, centre, length)
    after = epsilon_l1(p @ rot.T + shift, n @ rot.T, MU, rot @ centre + shift, length)
    assert before > 0.0
    assert after == pytest.approx(before, rel=1e-7)


def test_finer_pyramid_and_more_friction_only_grow_the_ball():
    # The 8 edges are a subset of the 16 (same angles), and a wider cone contains
    # the narrower one's pyramid after rescaling: epsilon cannot decrease.
    p, n = _box_grasp(np.random.default_rng(7))
    e8 = epsilon_l1(p, n, MU, np.zeros(3), 0.05, edges=8)
    e16 = epsilon_l1(p, n, MU, np.zeros(3), 0.05, edges=16)
    wider = epsilon_l1(p, n, 2 * MU, np.zeros(3), 0.05, edges=8)
    assert e16 >= e8 - 1e-12 and wider >= e8 - 1e-12


def test_plan_reports_epsilon_for_reached_grasps():
    from handgrasp import objects
    from handgrasp.closure import force_closure
    from handgrasp.polyhedron import Polyhedron
    from handgrasp.ranking import plan
    from tests.ik_fixtures import hand

    base = objects.get("box")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    p = plan(poly, hand(), MU, top=4, rng=np.random.default_rng(0), workers=1)
    assert p.feasible
    centre = np.asarray(poly.mesh.center_mass)
    length = torque_length(poly.mesh.vertices, centre)
    for g in p.feasible:
        q = g.quality
        assert q["epsilon"] == pytest.approx(
            epsilon_l1(g.contacts, g.normals, MU, centre, length), rel=1e-9
        )
        assert q["epsilon"] > 0.0
        lifts = [q[f"epsilon_without_P{k + 1}"] for k in g.lift]
        assert q["epsilon_lift_min"] == min(lifts)
        for k in g.lift:
            rest = [i for i in range(4) if i != k]
            assert force_closure(g.contacts[rest], g.normals[rest], MU).is_force_closure
            assert q[f"epsilon_without_P{k + 1}"] > 0.0
    doc = p.to_json()
    assert any("epsilon" in key for key in doc["ranking"][0]["quality"])


@pytest.mark.parametrize(("mu", "half"), [(0.2, 0.02), (0.36, 0.03), (0.5, 0.05), (1.5, 0.04)])
def test_cube_face_centres_with_a_four_edge_pyramid_match_the_hand_derivation(mu, half):
    r"""Six contacts at the face centres of a cube, 4-edge pyramids: epsilon = mu / sqrt(3).

    Derivation (independent of the code). Contacts ``p = a s e_i`` with outward
    normals ``s e_i`` (``s = +-1``, ``i = 1..3``), torque about the centre,
    torque length ``L = a``. The four pyramid edges of a contact are
    ``f = -s e_i + mu t e_j`` (``t = +-1``, ``j != i``): whichever tangent
    axis ``u`` is chosen, ``{+-u, +-v} = {+-e_j, +-e_k}``. Their torques are
    ``(a s e_i) x f / a = mu s t eps_ijk e_k``, so the 24 primitive wrenches are
    ``w(i, j, s, t) = (-s e_i + mu t e_j, mu s t eps_ijk e_k)``.

    Upper bound: with ``d = (0, (1, 1, 1) / sqrt 3)``, every ``d . w = mu s t
    eps_ijk / sqrt 3 <= mu / sqrt 3``: the hull lies in that half-space.

    Lower bound: for a unit direction ``d = (x, y)``, fix ``k``, ``(i, j, k)``
    cyclic, ``g = sign(y_k)``. The wrenches of ``(i, j)`` with ``s t = g`` give
    ``d . w = mu |y_k| + s (mu g x_j - x_i)``, best ``mu |y_k| + |x_i - mu g x_j|``;
    those of ``(j, i)`` with ``s t = -g`` give ``mu |y_k| + |x_j + mu g x_i|``.
    The squares of the two absolute values sum to ``(1 + mu^2)(x_i^2 + x_j^2)``,
    so the larger is at least ``mu rho_k / sqrt 2`` with ``rho_k^2 = x_i^2 + x_j^2``,
    and the support value ``h(d) >= mu (|y_k| + rho_k / sqrt 2)`` for each ``k``.
    Summing the squares over ``k`` (cross terms are non-negative):
    ``sum_k (|y_k| + rho_k / sqrt 2)^2 >= |y|^2 + |x|^2 = 1``, hence for some ``k``
    the bracket is at least ``1 / sqrt 3`` and ``h(d) >= mu / sqrt 3``.

    So the largest ball about the origin in the hull has radius exactly
    ``mu / sqrt 3``, for any cube size ``a`` (and any ``mu > 0``).
    """
    faces = np.vstack([np.eye(3), -np.eye(3)])
    eps = epsilon_l1(half * faces, faces, mu, np.zeros(3), half, edges=4)
    assert eps == pytest.approx(mu / np.sqrt(3.0), rel=1e-7)
    # The same cube moved rigidly (a rotation of the cube onto itself, then any
    # translation; the centre moves with it): the same epsilon.
    rot = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    shift = np.array([0.3, -0.7, 1.1])
    moved = epsilon_l1(half * faces @ rot.T + shift, faces @ rot.T, mu, shift, half, edges=4)
    assert moved == pytest.approx(eps, rel=1e-7)


def _reference_wrenches(points, normals, mu, centre, length, edges=8):
    """primitive_wrenches written out plainly (np.cross, every tangent choice formed)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    c = np.asarray(centre, dtype=float)
    u = np.zeros_like(n)
    fixed = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    for toward in (c - p, p.mean(axis=0) - p, fixed):
        t_part = toward - np.einsum("ij,ij->i", toward, n)[:, None] * n
        size = np.linalg.norm(t_part, axis=1)
        todo = (np.linalg.norm(u, axis=1) == 0.0) & (size > 1e-9 * max(float(length), 1e-12))
        u[todo] = t_part[todo] / size[todo, None]
    v = np.cross(n, u)
    t = 2.0 * np.pi * np.arange(edges) / edges
    f = -n[:, None] + mu * (
        np.cos(t)[None, :, None] * u[:, None] + np.sin(t)[None, :, None] * v[:, None]
    )
    tau = np.cross((p - c)[:, None], f) / float(length)
    return np.concatenate([f, tau], axis=2).reshape(-1, 6)


def test_primitive_wrenches_match_the_plain_formulas_bit_for_bit():
    """The component cross products and the skipped tangent fallbacks change no bit:
    random contacts, contacts whose normal points at the centre (first fallback, the
    contacts' centroid) and a single such contact (second fallback, a fixed axis)."""
    rng = np.random.default_rng(31)
    centre = np.array([0.001, -0.002, 0.003])
    for trial in range(40):
        k = int(rng.integers(1, 5))
        points = rng.normal(0.0, 0.03, (k, 3))
        normals = rng.normal(size=(k, 3))
        if trial % 4 == 1:
            normals[0] = points[0] - centre  # tangent towards the centre vanishes
        if trial % 4 == 2:
            points, normals = points[:1], points[:1] - centre  # both fallbacks vanish
        length = float(rng.uniform(0.02, 0.2))
        for edges in (8, 12):
            got = primitive_wrenches(points, normals, MU, centre, length, edges)
            want = _reference_wrenches(points, normals, MU, centre, length, edges)
            np.testing.assert_array_equal(got, want)


def test_hull_planes_only_equal_the_convex_hull_planes(monkeypatch):
    """The planes read from scipy's qhull wrapper are ConvexHull(QJ)'s, bit for bit, and
    epsilon is the same float both ways (four-contact grasps and triples, some not in
    force closure)."""
    from scipy.spatial import ConvexHull

    import handgrasp.ranking as ranking

    def cases():
        # Four-contact grasps and triples; every third with every force along +x
        # (the origin outside the hull). The same cases on each call.
        rng = np.random.default_rng(32)
        for trial in range(24):
            points, normals = _box_grasp(rng)
            if trial % 3 == 0:
                points[:, 0], normals = -0.03, np.tile([-1.0, 0.0, 0.0], (4, 1))
            if trial % 2:
                points, normals = points[:3], normals[:3]
            centre = rng.normal(0.0, 0.002, 3)
            yield points, normals, centre, torque_length(points, centre) * 1.5

    eps_fast, seen = [], set()
    for points, normals, centre, length in cases():
        w = primitive_wrenches(points, normals, MU, centre, length)
        planes = ranking._hull_equations(w)
        assert planes is not None
        np.testing.assert_array_equal(planes, ConvexHull(w, qhull_options="QJ").equations)
        eps_fast.append(epsilon_l1(points, normals, MU, centre, length))
        seen.add(eps_fast[-1] > 0.0)
    assert seen == {True, False}  # inside and outside cases
    monkeypatch.setattr(ranking, "HULL_PLANES_ONLY", False)
    for trial, (points, normals, centre, length) in enumerate(cases()):
        assert epsilon_l1(points, normals, MU, centre, length) == eps_fast[trial]
