"""Fingertip spheres against the mesh itself: no part of the hand inside the object.

On a non-convex object the IK's collision model is a set of convex pieces
that may lie millimetres outside the surface; the fingertip spheres are
measured against the mesh instead (``CollisionChecker.mesh_tips``). These
tests check the verdicts independently: yourdfpy forward kinematics for the
sphere centres and a brute-force signed distance (every triangle, ray-parity
sign: :mod:`tests.mesh_oracle`), on random configurations with fixed seeds
and on the IK's feasible answers.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from handgrasp import hand_grasps, objects
from handgrasp.ik.collision import CollisionChecker, object_geometry, tip_distances
from handgrasp.ik.pinocchio_backend import GraspTargets, PinocchioHandModel, evaluate
from handgrasp.ik.result import IKResult
from handgrasp.ik.tolerances import IKTolerances
from handgrasp.polyhedron import Polyhedron
from tests import mesh_oracle
from tests.ik_fixtures import _urdf, check_independently, hand

MU = 0.36


@functools.cache
def _mesh(name: str) -> trimesh.Trimesh:
    if name == "torus":
        mesh = trimesh.creation.torus(0.034, 0.016, major_sections=24, minor_sections=10)
        return Polyhedron.from_trimesh(mesh, source="torus").mesh
    base = objects.get(name)
    return Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source).mesh


def _tip_spheres(res: IKResult) -> dict[str, tuple[np.ndarray, float]]:
    """Per fingertip link: its collision sphere's centre [m] and radius, by yourdfpy FK."""
    h = hand()
    robot = _urdf(str(h.urdf))
    robot.update_cfg({name: float(v) for name, v in res.joints.items()})
    palm = res.palm_transform()
    out = {}
    for f in h.fingers:
        T = palm @ robot.get_transform(frame_to=f.tip_frame, frame_from=robot.base_link)
        for c in robot.link_map[f.tip_frame].collisions:
            if c.geometry.sphere is not None:
                origin = c.origin if c.origin is not None else np.eye(4)
                out[f.tip_frame] = ((T @ origin)[:3, 3], float(c.geometry.sphere.radius))
    assert len(out) == len(h.fingers)
    return out


def _random_results(name: str, seed: int, count: int) -> list[IKResult]:
    """``evaluate`` at random hand configurations around the object (tips near its surface)."""
    h = hand()
    mesh = _mesh(name)
    pm = PinocchioHandModel.for_hand(h)
    checker = CollisionChecker.for_hand(h, pm.model, mesh)
    rng = np.random.default_rng(seed)
    # Targets are irrelevant to the collision verdict: any four surface points.
    pts, tri = trimesh.sample.sample_surface(mesh, 4, seed=seed)
    targets = GraspTargets.build(
        h, pts, mesh.face_normals[tri], MU, {r: i for i, r in enumerate(h.roles)}
    )
    out = []
    for _ in range(count):
        q = pin.neutral(pm.model)
        q[:3] = np.asarray(mesh.centroid) + rng.uniform(-0.07, 0.07, 3)
        q[3:7] = pin.Quaternion(*rng.normal(size=4)).normalized().coeffs()
        q[7:] = rng.uniform(pm.lower, pm.upper)
        out.append(
            evaluate(pm, q, targets, checker, IKTolerances(), backend="t", iterations=0, time_ms=0)
        )
    return out


@pytest.mark.parametrize(("name", "seed"), [("frame", 7), ("torus", 8)])
def test_every_tip_inside_the_mesh_is_reported_and_no_other(name, seed):
    # The verdict names a fingertip "penetration" exactly when its sphere (yourdfpy
    # centre) is deeper in the mesh than the tolerance (brute-force signed distance),
    # with that depth; no tip sphere the verdict lets pass enters the mesh deeper.
    tol = IKTolerances().penetration_m
    mesh = _mesh(name)
    flagged = passed = 0
    for res in _random_results(name, seed, 24):
        spheres = _tip_spheres(res)
        centres = np.array([c for c, _r in spheres.values()])
        radii = np.array([r for _c, r in spheres.values()])
        depth = radii - mesh_oracle.signed_distances(mesh, centres)
        said = {
            r.split()[1]: float(r.split()[2]) * 1e-3
            for r in res.reasons
            if r.startswith("penetration:")
        }
        for link, d in zip(spheres, depth, strict=True):
            if d > tol + 1e-9:
                assert link in said, (link, d, res.reasons)
                assert said[link] == pytest.approx(d, abs=1e-4)  # reasons print 0.1 mm
                flagged += 1
            elif d < tol - 1e-9:
                assert link not in said, (link, d, res.reasons)
                passed += 1
    assert flagged > 0 and passed > 0  # both kinds occur at these seeds


def test_tip_distances_is_the_sphere_distance_to_the_mesh_and_exact_on_a_convex_one():
    # tip_distances, shared by the checker and touchable_triangles: against the mesh
    # (non-convex), against the single exact piece (convex; coal): both the
    # brute-force signed distance of the centre less the radius.
    rng = np.random.default_rng(9)
    box = Polyhedron.from_trimesh(objects.get("box").mesh, scale=1.5, source="box").mesh
    for mesh in (_mesh("frame"), box):
        geo = object_geometry(mesh)
        assert (geo.surface is None) == geo.convex
        lo, hi = mesh.bounds
        centres = rng.uniform(lo - 0.02, hi + 0.02, (60, 3))
        got = tip_distances(geo, centres, 0.012)
        want = mesh_oracle.signed_distances(mesh, centres) - 0.012
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_held_grasps_on_a_non_convex_object_keep_the_hand_out_of_it():
    # Feasible three-finger holds on the frame x1.5 (non-convex, decomposed): the
    # tips on their targets and in their cones, and no collision primitive deeper
    # in the mesh than the tolerance, by yourdfpy FK and trimesh (ik_fixtures),
    # the tip spheres exactly (brute-force signed distance of their centres).
    h = hand()
    mesh = _mesh("frame")
    poly = Polyhedron.from_trimesh(objects.get("frame").mesh, scale=1.5, source="frame")
    tol = IKTolerances()
    triples = hand_grasps.find_hand_initial_grasps(poly, MU, h, np.random.default_rng(0), count=6)
    held = [
        x
        for t in triples
        for x in hand_grasps.hold_initial_grasp(poly, MU, h, t, np.random.default_rng(1))
    ]
    assert held
    pm = PinocchioHandModel.for_hand(h)
    checker = CollisionChecker.for_hand(h, pm.model, mesh)
    for x in held:
        targets = GraspTargets.build(
            h, x.contacts, x.normals, MU, {r: i for i, r in enumerate(x.roles[:3])}
        )
        res = evaluate(pm, x.q, targets, checker, tol, backend="t", iterations=0, time_ms=0)
        assert res.feasible, res.reasons
        # The free finger's tip is only near ``fourth`` (its error is not asserted).
        pts4 = np.vstack([x.contacts, x.fourth])
        nrm4 = np.vstack([x.normals, poly.normals[x.fourth_face]])
        full = GraspTargets.build(h, pts4, nrm4, MU, x.assignment)
        both = evaluate(pm, x.q, full, checker, tol, backend="t", iterations=0, time_ms=0)
        chk = check_independently(h, both, pts4, nrm4, mesh)
        for role in x.roles[:3]:
            assert chk.tip_error_m[role] <= tol.tip_m + 1e-9
            assert chk.pad_angle_rad[role] <= math.atan(MU) + 1e-9
        assert chk.max_depth_m <= tol.penetration_m + 1e-6, chk
        spheres = _tip_spheres(res)
        centres = np.array([c for c, _r in spheres.values()])
        radii = np.array([r for _c, r in spheres.values()])
        depth = radii - mesh_oracle.signed_distances(mesh, centres)
        assert depth.max() <= tol.penetration_m + 1e-9


def test_answers_do_not_depend_on_the_tips_measured_before():
    # The checker skips measuring a tip when its last measurement (any earlier
    # update) bounds it beyond the margin. Along a path of small steps its answers
    # must be those of a checker that has measured nothing before (its memory of
    # earlier measurements cleared), and it must have skipped some measurements.
    h = hand()
    mesh = _mesh("torus")
    pm = PinocchioHandModel.for_hand(h)
    geo = object_geometry(mesh)
    warm = CollisionChecker(h, pm.model, geo)
    fresh = CollisionChecker(h, pm.model, geo)
    fresh_data = fresh.create_data()
    rng = np.random.default_rng(10)
    q0 = pin.neutral(pm.model)
    q0[:3] = np.asarray(mesh.centroid) + np.array([0.0, 0.0, 0.07])
    q0[3:7] = pin.Quaternion(*rng.normal(size=4)).normalized().coeffs()
    q0[7:] = rng.uniform(pm.lower, pm.upper)
    q1 = q0.copy()
    q1[:3] -= np.array([0.0, 0.0, 0.09])
    data = pm.model.createData()
    warm_data = warm.create_data()
    measured = 0
    for t in np.linspace(0.0, 1.0, 30):
        q = pin.interpolate(pm.model, q0, q1, float(t))
        pin.forwardKinematics(pm.model, data, q)
        fresh._anchor_c.fill(np.inf)  # nothing measured before
        warm.update(pm.model, data, warm_data)
        fresh.update(pm.model, data, fresh_data)
        for margin in (2e-3, 0.01):
            got = warm.near_arrays(warm_data, margin)
            want = fresh.near_arrays(fresh_data, margin)
            assert (got is None) == (want is None)
            if got is not None and want is not None:
                for a, b in zip(got, want, strict=True):
                    np.testing.assert_array_equal(a, b)
        measured += int(warm._tip_have.sum())
    assert 0 < measured < 4 * 30  # some tips measured, some skipped by the bound


def test_the_gait_finger_clearance_reads_the_tip_against_the_mesh():
    # FingerMover.clearance (the gait's path checks) must judge a fingertip as the IK
    # does: on a non-convex object against the mesh itself. Its tip clearance is the
    # brute-force signed distance of the yourdfpy sphere centre less the radius.
    from handgrasp.ik.finger import FingerMover

    h = hand()
    mesh = _mesh("frame")
    mover = FingerMover(h, mesh, IKTolerances())
    pm = mover.pm
    rng = np.random.default_rng(12)
    pts, tri = trimesh.sample.sample_surface(mesh, 4, seed=12)
    targets = GraspTargets.build(
        h, pts, mesh.face_normals[tri], MU, {r: i for i, r in enumerate(h.roles)}
    )
    checker = CollisionChecker.for_hand(h, pm.model, mesh)
    inside = outside = 0
    for _ in range(12):
        q = pin.neutral(pm.model)
        q[:3] = np.asarray(mesh.centroid) + rng.uniform(-0.07, 0.07, 3)
        q[3:7] = pin.Quaternion(*rng.normal(size=4)).normalized().coeffs()
        q[7:] = rng.uniform(pm.lower, pm.upper)
        res = evaluate(
            pm, q, targets, checker, IKTolerances(), backend="t", iterations=0, time_ms=0
        )
        spheres = _tip_spheres(res)
        for f in h.fingers:
            centre, radius = spheres[f.tip_frame]
            want = float(mesh_oracle.signed_distances(mesh, centre[None])[0]) - radius
            got = mover.clearance(q, f.role).tip
            assert got == pytest.approx(want, abs=1e-7), (f.role, got, want)
            inside += want < 0
            outside += want >= 0
    assert inside > 0 and outside > 0  # both kinds occur at this seed
