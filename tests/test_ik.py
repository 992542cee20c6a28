"""Tests of the precision-grasp IK (both backends), re-checked without the solvers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from handgrasp.exceptions import (
    InvalidArgumentError,
    InvalidFrictionError,
    NonFiniteInputError,
    ShapeError,
)
from handgrasp.ik import (
    IKResult,
    IKTolerances,
    enumerate_assignments,
    solve_grasp_ik,
    solve_grasp_ik_all,
)
from handgrasp.ik.reach import ReachBound, reach_violations
from tests.ik_fixtures import (
    IDENTITY,
    box_mesh,
    check_independently,
    frustum_mesh,
    hand,
    reachable_grasps,
)

MU = 0.36
ALPHA = math.atan(MU)
N_REACHABLE = 50


def _assert_independently_feasible(res: IKResult, contacts, normals, obstacle=None, mu=MU):
    chk = check_independently(hand(), res, contacts, normals, obstacle)
    for role, err in chk.tip_error_m.items():
        assert err <= 1e-3 + 1e-9, (role, err)
    for role, ang in chk.pad_angle_rad.items():
        assert ang < math.atan(mu), (role, math.degrees(ang))
    assert chk.joint_violation_rad <= 1e-6
    if obstacle is not None:
        assert chk.max_depth_m <= 1e-3 + 1e-6, (chk.deepest, chk.max_depth_m)


@pytest.mark.parametrize("backend", ["pinocchio", "mink"])
def test_reaches_known_feasible_targets(backend):
    grasps = reachable_grasps(hand(), N_REACHABLE, seed=7)
    reached = 0
    failures = []
    for g in grasps:
        res = solve_grasp_ik(
            hand(),
            g.contacts,
            g.normals,
            MU,
            backend,
            assignment=IDENTITY,
            rng=np.random.default_rng(3),
        )
        if res.feasible:
            reached += 1
            _assert_independently_feasible(res, g.contacts, g.normals)
        else:
            failures.append(res.reasons)
    print(f"{backend}: {reached}/{len(grasps)} reached; failures: {failures}")
    assert reached >= math.ceil(0.98 * len(grasps)), failures


def test_far_apart_contacts_infeasible_tip_error():
    contacts = np.array([[0.0, 0, 0], [0.4, 0, 0], [0.4, 0.4, 0], [0, 0.4, 0]])
    normals = np.tile([0.0, 0, 1], (4, 1))
    res = solve_grasp_ik(hand(), contacts, normals, MU, assignment=IDENTITY, max_starts=2)
    assert not res.feasible
    assert any(r.startswith("tip_error:") for r in res.reasons), res.reasons
    assert res.reasons[0].startswith("out_of_reach:"), res.reasons
    assert res.iterations == 0


def test_reach_filter_is_necessary():
    """Every known-feasible target (random in-limit configurations, including the
    ones the reach tests solve) passes the pre-IK reach test, with 0 tip tolerance."""
    bound = ReachBound.for_hand(hand())
    grasps = (
        reachable_grasps(hand(), N_REACHABLE, seed=7)
        + reachable_grasps(hand(), 200, seed=123)
        + reachable_grasps(hand(), 2000, seed=2025)
    )
    radii = np.array([f.tip_radius for f in hand().fingers])[:, None]
    off_diagonal = ~np.eye(4, dtype=bool)
    worst = -math.inf
    for g in grasps:
        centres = g.contacts + radii * g.normals
        assert reach_violations(bound, centres, 0.0) == []
        d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
        worst = max(worst, float(np.max((d - bound.span)[off_diagonal])))
    print(f"largest pairwise distance minus span: {worst * 1e3:.0f} mm")
    assert worst < 0.0


@pytest.mark.parametrize("backend", ["pinocchio", "mink"])
def test_pad_that_must_face_away_infeasible(backend):
    """Same sphere centres as a reachable grasp, but the index pad would have to
    face the opposite way: the pad constraint, not reach, must be what fails."""
    g = reachable_grasps(hand(), 1, seed=11)[0]
    centres = g.contacts + 0.012 * g.normals
    normals = g.normals.copy()
    normals[1] = -normals[1]
    contacts = centres - 0.012 * normals
    res = solve_grasp_ik(hand(), contacts, normals, MU, backend, assignment=IDENTITY, max_starts=3)
    assert not res.feasible
    assert any(r.startswith("pad_outside_cone:") for r in res.reasons), res.reasons


def test_penetration_reported_for_hand_inside_object():
    """A reachable grasp whose object is a big box swallowing the palm."""
    g = reachable_grasps(hand(), 1, seed=5)[0]
    res = solve_grasp_ik(hand(), g.contacts, g.normals, MU, assignment=IDENTITY)
    assert res.feasible
    blob = trimesh.creation.box((0.5, 0.5, 0.5))
    blob.apply_translation(res.palm_position)
    res2 = solve_grasp_ik(
        hand(), g.contacts, g.normals, MU, assignment=IDENTITY, obstacle=blob, max_starts=1
    )
    assert not res2.feasible
    assert any(r.startswith("penetration:") for r in res2.reasons), res2.reasons
    assert res2.min_distance_mm < -1.0


def _candidate_grasps(mesh: trimesh.Trimesh, count: int, seed: int):
    """Random surface contacts plus opposed grasps (thumb against three fingers)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        if len(out) % 2 == 0:
            pts, faces = trimesh.sample.sample_surface(mesh, 4, seed=int(rng.integers(1 << 30)))
        else:
            # thumb on one side, three fingers spread on the far side
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            origins = np.vstack([-direction * 0.2, np.tile(direction * 0.2, (3, 1))])
            side = np.cross(direction, rng.normal(size=3))
            side /= np.linalg.norm(side)
            offsets = np.array([0.0, -0.03, 0.0, 0.03])[:, None] * side
            locs, rays, tri = mesh.ray.intersects_location(
                origins + offsets,
                np.vstack([direction, -np.tile(direction, (3, 1))]),
                multiple_hits=False,
            )
            if len(set(rays.tolist())) < 4:
                continue
            order = np.argsort(rays)
            pts, faces = locs[order], tri[order]
        normals = mesh.face_normals[faces]
        if np.min(np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(4)) < 0.026:
            continue
        out.append((np.asarray(pts), np.asarray(normals)))
    return out


@pytest.mark.parametrize(
    ("mesh_name", "mesh_fn", "scale"),
    [
        ("box", box_mesh, 1.0),
        ("frustum14", frustum_mesh, 1.0),
        ("box", box_mesh, 2.0),
        ("frustum14", frustum_mesh, 2.0),
    ],
)
def test_backends_agree_on_feasibility(mesh_name, mesh_fn, scale):
    """At scale 1 (6 x 5 x 4 cm box, 7 cm frustum) the Allegro, whose fingers are
    27.5 mm wide, reaches none of the candidates; the 2x objects add feasible ones."""
    mesh = mesh_fn().apply_scale(scale)
    grasps = _candidate_grasps(mesh, 20, seed=2024)
    verdicts = []
    disagreements = []
    for i, (p, n) in enumerate(grasps):
        rp = solve_grasp_ik(
            hand(), p, n, MU, "pinocchio", obstacle=mesh, rng=np.random.default_rng(i)
        )
        rm = solve_grasp_ik(hand(), p, n, MU, "mink", obstacle=mesh, rng=np.random.default_rng(i))
        for r in (rp, rm):
            if r.feasible:
                _assert_independently_feasible(r, p, n, mesh)
        verdicts.append((rp.feasible, rm.feasible))
        if rp.feasible != rm.feasible:
            disagreements.append((i, rp.feasible, rp.reasons[:3], rm.feasible, rm.reasons[:3]))
    agree = sum(a == b for a, b in verdicts) / len(verdicts)
    feasible = sum(a for a, _ in verdicts)
    print(
        f"{mesh_name} x{scale:g}: agreement {agree:.0%}, "
        f"pinocchio feasible {feasible}/{len(verdicts)}"
    )
    for d in disagreements:
        print("  disagreement:", d)
    assert agree >= 0.95, disagreements


def test_frustum_has_14_faces():
    mesh = frustum_mesh()
    normals = np.unique(np.round(mesh.face_normals, 6), axis=0)
    assert len(normals) == 14


def test_result_json_layout():
    g = reachable_grasps(hand(), 1, seed=1)[0]
    res = solve_grasp_ik(hand(), g.contacts, g.normals, MU, assignment=IDENTITY)
    doc = res.to_json()
    assert set(doc) == {"assignment", "feasible", "reasons", "ik"}
    assert set(doc["ik"]) == {
        "backend",
        "palm_pose",
        "joints",
        "tip_error_mm",
        "pad_angle_deg",
        "min_distance_mm",
        "joint_margin_rad",
        "iterations",
        "time_ms",
    }
    assert set(doc["ik"]["joints"]) == set(hand().joint_names)
    assert len(doc["ik"]["palm_pose"]["quaternion_wxyz"]) == 4
    assert doc["ik"]["min_distance_mm"] is None  # no obstacle
    json.dumps(doc)
    q = np.array(doc["ik"]["palm_pose"]["quaternion_wxyz"])
    assert np.linalg.norm(q) == pytest.approx(1.0)


def test_solve_all_sorted_and_assignments_distinct():
    mesh = box_mesh()
    p = np.array([[-0.03, 0, 0], [0.03, 0.0, 0.015], [0.03, 0.0, -0.015], [0.0, 0.0, 0.02]])
    n = np.array([[-1.0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 0, 1]])
    results = solve_grasp_ik_all(hand(), p, n, MU, obstacle=mesh, max_assignments=4, max_starts=2)
    assert len(results) == 4
    keys = [tuple(sorted(r.assignment.items())) for r in results]
    assert len(set(keys)) == 4
    badness = [(not r.feasible, r.badness()) for r in results]
    assert badness == sorted(badness)


def test_assignments_thumb_opposes():
    p = np.array([[-0.03, 0, 0], [0.03, 0.02, 0], [0.03, 0, 0], [0.03, -0.02, 0]])
    n = np.array([[-1.0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]])
    assignments = enumerate_assignments(p, n)
    assert assignments and all(a["thumb"] == 0 for a in assignments)
    lp = enumerate_assignments(p, n, lp=(0, 2))
    assert all({a["thumb"], a["middle"]} == {0, 2} for a in lp)
    with pytest.raises(InvalidArgumentError):
        enumerate_assignments(p, n, lp=(1, 1))


def test_input_validation():
    h = hand()
    good = np.zeros((4, 3)) + np.arange(4)[:, None] * 0.03
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    with pytest.raises(ShapeError):
        solve_grasp_ik(h, good[:3], normals, MU)
    with pytest.raises(ShapeError):
        solve_grasp_ik(h, good, normals[:, :2], MU)
    bad = good.copy()
    bad[2, 1] = np.nan
    with pytest.raises(NonFiniteInputError):
        solve_grasp_ik(h, bad, normals, MU)
    for mu in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(InvalidFrictionError):
            solve_grasp_ik(h, good, normals, mu)
    with pytest.raises(InvalidArgumentError, match="pinocchio"):
        solve_grasp_ik(h, good, normals, MU, backend="drake")
    with pytest.raises(InvalidArgumentError):
        solve_grasp_ik(
            h, good, normals, MU, assignment={"thumb": 0, "index": 0, "middle": 1, "ring": 2}
        )
    with pytest.raises(InvalidArgumentError):
        solve_grasp_ik(h, good, np.zeros((4, 3)), MU)
    with pytest.raises(InvalidArgumentError):
        IKTolerances(tip_m=-1.0)


def test_reproducible_with_same_generator():
    g = reachable_grasps(hand(), 1, seed=9)[0]
    a = solve_grasp_ik(hand(), g.contacts, g.normals, MU, rng=np.random.default_rng(4))
    b = solve_grasp_ik(hand(), g.contacts, g.normals, MU, rng=np.random.default_rng(4))
    assert a.joints == b.joints
    assert a.assignment == b.assignment
