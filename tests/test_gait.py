"""Finger gaits: every state and waypoint re-checked without the planner's own code.

The states and moves of produced gaits are checked with yourdfpy forward
kinematics (not Pinocchio), trimesh signed distances (not coal), the
test-only wrench-space LP of ``tests/reference.py`` (not the library's
force-space test), and the regions of the state before each place.
"""

from __future__ import annotations

import itertools
import json
import math
from functools import lru_cache

import numpy as np
import pytest
import trimesh
import yourdfpy

from handgrasp import objects
from handgrasp.cli import main
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.gait import Gait, Goal, plan_gait
from handgrasp.polyhedron import Polyhedron
from tests.ik_fixtures import hand
from tests.reference import reference_force_closure

MU = 0.36
ROLES = ("thumb", "index", "middle", "ring")
#: The IK's tolerances (IKTolerances defaults) and a margin for the sampled re-check.
TIP_M = 1e-3 + 2e-4
DEPTH_M = 1e-3 + 5e-4


def _poly(name: str, scale: float) -> Polyhedron:
    base = objects.get(name)
    return Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)


@lru_cache(maxsize=4)
def _gait(name: str, scale: float, goal: str, seed: int = 0) -> Gait:
    return plan_gait(_poly(name, scale), hand(), MU, goal=goal, rng=np.random.default_rng(seed))


@lru_cache(maxsize=1)
def _robot() -> yourdfpy.URDF:
    return yourdfpy.URDF.load(
        str(hand().urdf), load_meshes=False, build_collision_scene_graph=False,
        load_collision_meshes=False,
    )  # fmt: skip


def _palm(doc: dict) -> np.ndarray:
    w, x, y, z = doc["palm_pose"]["quaternion_wxyz"]
    out = np.eye(4)
    out[:3, :3] = trimesh.transformations.quaternion_matrix([w, x, y, z])[:3, :3]
    out[:3, 3] = doc["palm_pose"]["position"]
    return out


def _finger_links(role: str) -> set[str]:
    """The URDF links a finger's joints move (its chain and the fixed tip link)."""
    robot = _robot()
    links = {robot.joint_map[j].child for j in hand().finger(role).joints}
    grew = True
    while grew:
        more = {j.child for j in robot.joint_map.values() if j.parent in links} - links
        links |= more
        grew = bool(more)
    return links


def _box_points(size: np.ndarray) -> np.ndarray:
    g = np.array([-0.5, 0.0, 0.5])
    return np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T * size


def _depths(joints: dict, palm: np.ndarray, mesh: trimesh.Trimesh, links: set[str]) -> dict:
    """Deepest sampled point [m] of each link's collision primitives in the object.

    Boxes: corners, edge and face midpoints and centre; spheres: radius plus
    the centre's signed distance (trimesh: positive inside).
    """
    robot = _robot()
    robot.update_cfg(joints)
    out = {}
    for name in links:
        link = robot.link_map[name]
        t_link = palm @ robot.get_transform(frame_to=name, frame_from=robot.base_link)
        for c in link.collisions:
            t = t_link @ (c.origin if c.origin is not None else np.eye(4))
            if c.geometry.box is not None:
                pts = _box_points(np.asarray(c.geometry.box.size)) @ t[:3, :3].T + t[:3, 3]
                d = float(np.max(trimesh.proximity.signed_distance(mesh, pts)))
            elif c.geometry.sphere is not None:
                d = float(
                    c.geometry.sphere.radius
                    + trimesh.proximity.signed_distance(mesh, t[None, :3, 3])[0]
                )
            else:
                continue
            out[name] = max(out.get(name, -math.inf), d)
    return out


def _check_gait(gait: Gait) -> None:
    """Every claim of a gait, re-checked independently (see the module docstring)."""
    doc = json.loads(json.dumps(gait.to_json()))  # what a user reads back
    poly = gait.polyhedron
    mesh = poly.mesh
    h = hand()
    palm = _palm(doc)
    robot = _robot()
    states, moves = doc["states"], doc["moves"]
    assert [s["index"] for s in states] == list(range(len(states)))
    assert len(moves) == len(states) - 1
    assert len(states[0]["contacts"]) == 3
    # Palm fixed: one palm pose, and the planner's configurations all share it.
    for s in gait.states:
        np.testing.assert_allclose(s.q[:7], gait.states[0].q[:7], atol=0)
    all_links = set().union(*(_finger_links(r) for r in ROLES))
    for s in states:
        pts = np.array([c["point"] for c in s["contacts"]])
        nrm = np.array([c["normal"] for c in s["contacts"]])
        fingers = [c["finger"] for c in s["contacts"]]
        assert len(set(fingers)) == len(fingers) in (3, 4)
        # Contacts on their faces, with the faces' outward normals.
        for c in s["contacts"]:
            face = poly.faces[c["face"]]
            assert abs(float(np.dot(face.normal, c["point"])) - face.offset) < 1e-6
            np.testing.assert_allclose(c["normal"], face.normal, atol=1e-9)
        # Touching contacts force closure (the independent LP; "undecided" would be
        # within the pyramid bracket of the boundary, which a margin of 1 deg excludes).
        assert s["margin_rad"] > 0.0
        assert reference_force_closure(pts, nrm, MU) == "fc"
        # The lift set: exactly the fingers whose removal leaves a force-closure triple.
        if len(fingers) == 4:
            for k, f in enumerate(fingers):
                rest = [j for j in range(4) if j != k]
                verdict = reference_force_closure(pts[rest], nrm[rest], MU)
                assert verdict != "undecided"
                assert (verdict == "fc") == (f in s["lift"]), (s["index"], f, verdict)
        else:
            assert s["lift"] == []
        # Fingertips on the contacts, pads in the cones (yourdfpy FK).
        robot.update_cfg(s["joints"])
        for c in s["contacts"]:
            fg = h.finger(c["finger"])
            t = palm @ robot.get_transform(frame_to=fg.tip_frame, frame_from=robot.base_link)
            target = np.asarray(c["point"]) + fg.tip_radius * np.asarray(c["normal"])
            assert np.linalg.norm(t[:3, 3] - target) < TIP_M, (s["index"], c["finger"])
            pad = t[:3, :3] @ fg.pad_axis
            assert math.acos(np.clip(-pad @ np.asarray(c["normal"]), -1, 1)) < math.atan(MU)
        # No part of the hand deeper in the object than the IK's tolerance.
        depth = _depths(s["joints"], palm, mesh, all_links)
        assert max(depth.values()) < DEPTH_M, (s["index"], max(depth.items(), key=lambda kv: kv[1]))
    for m in moves:
        a, b = states[m["from"]], states[m["to"]]
        assert m["to"] == m["from"] + 1
        fa = {c["finger"]: c for c in a["contacts"]}
        fb = {c["finger"]: c for c in b["contacts"]}
        f = m["finger"]
        # One finger per move: the others keep their contacts and joints.
        if m["action"] == "place":
            assert set(fb) - set(fa) == {f} and set(fa) <= set(fb)
        else:
            assert m["action"] == "lift"
            assert set(fa) - set(fb) == {f} and set(fb) <= set(fa)
            assert f in a["lift"]
        for g in set(fa) & set(fb):
            assert fa[g]["point"] == fb[g]["point"]
        names = h.finger(f).joints
        for j, v in a["joints"].items():
            if j not in names:
                assert b["joints"][j] == v, (m, j)
        wps = m["waypoints"]
        assert len(wps) >= 2
        assert all(set(w) == set(names) for w in wps)
        for n in names:
            assert wps[0][n] == pytest.approx(a["joints"][n], abs=1e-12)
            assert wps[-1][n] == pytest.approx(b["joints"][n], abs=1e-12)
        # The moving finger's links out of the object at every waypoint and
        # between them (midpoints), re-checked independently.
        links = _finger_links(f)
        for w0, w1 in itertools.pairwise(wps):
            for t in (0.0, 0.5):
                joints = dict(a["joints"])
                joints.update({n: w0[n] + t * (w1[n] - w0[n]) for n in names})
                depth = _depths(joints, palm, mesh, links)
                assert max(depth.values()) < DEPTH_M, (m, t, depth)
        assert math.isfinite(m["min_distance_mm"])
        assert m["min_distance_mm"] > -DEPTH_M * 1e3
    # Each place puts P4 inside a region of the three-finger state before it,
    # and the four-finger state keeps the region's promise.
    for m in gait.moves:
        if m.action != "place":
            continue
        before, after = gait.states[m.start], gait.states[m.end]
        assert before.regions is not None
        p4 = after.touch(m.finger)
        assert p4 is not None
        promised = before.regions.lift_at(p4.point[None], [p4.face])[0]
        assert promised, "P4 outside every region"
        assert {before.touches[i].finger for i in promised} <= set(after.lift)


@pytest.mark.parametrize("name,scale", [("box", 1.5), ("frustum14", 1.5), ("pentakis60", 2.5)])
def test_cycle_is_reached_and_every_claim_holds(name, scale):
    gait = _gait(name, scale, "cycle")
    assert gait.reached, gait.note
    actions = [m.action for m in gait.moves]
    # The start's free finger is placed, then three lift-and-place pairs.
    assert actions == ["place"] + ["lift", "place"] * 3
    relocated = [m.finger for m in gait.moves[1::2]]
    assert [m.finger for m in gait.moves[2::2]] == relocated
    assert len(set(relocated)) == 3
    assert gait.moves[0].finger not in gait.states[0].fingers
    _check_gait(gait)


def test_gait_json_has_the_design_keys():
    doc = _gait("box", 1.5, "cycle").to_json()
    assert doc["schema"] == "handgrasp.gait/1"
    for key in ("object", "mu", "hand", "palm_pose", "goal", "reached", "note", "states",
                "moves", "timings_s"):  # fmt: skip
        assert key in doc
    assert doc["goal"] == {"kind": "cycle", "count": 3}
    assert set(doc["palm_pose"]) == {"position", "quaternion_wxyz"}
    assert np.linalg.norm(doc["palm_pose"]["quaternion_wxyz"]) == pytest.approx(1.0)
    for s in doc["states"]:
        assert set(s) >= {"index", "contacts", "joints", "margin_rad", "lift"}
        assert set(s["joints"]) == set(hand().joint_names)
        assert ("regions" in s) == (len(s["contacts"]) == 3)
    for m in doc["moves"]:
        assert set(m) >= {"from", "to", "action", "finger", "waypoints", "min_distance_mm"}
    json.dumps(doc, allow_nan=False)


def test_unreachable_goal_is_a_normal_result_with_a_note():
    gait = _gait("box", 1.5, "cycle")
    thumb_face = gait.states[0].touch("thumb").face
    start = gait.states[0]
    contacts = np.array([t.point for t in start.touches])
    faces = [t.face for t in start.touches]
    out = plan_gait(
        gait.polyhedron, hand(), MU, contacts, faces=faces,
        goal=f"relocate:ring:{thumb_face}", rng=np.random.default_rng(0),
    )  # fmt: skip
    assert not out.reached
    assert "ring reaching no point of face" in out.note
    assert len(out.states) == 1 and not out.moves
    _check_gait(out)


def test_goal_parsing():
    assert Goal.parse("cycle", ROLES, 6) == Goal("cycle", count=3)
    assert Goal.parse("cycle:5", ROLES, 6) == Goal("cycle", count=5)
    assert Goal.parse("free-face:2", ROLES, 6) == Goal("free-face", face=2)
    assert Goal.parse("relocate:index:5", ROLES, 6) == Goal("relocate", face=5, finger="index")
    for bad in ("", "cycle:0", "cycle:x", "free-face:6", "free-face:-1", "relocate:pinky:1",
                "relocate:index", "walk"):  # fmt: skip
        with pytest.raises(InvalidArgumentError):
            Goal.parse(bad, ROLES, 6)


def test_bad_arguments_raise_before_any_work():
    poly = _poly("box", 1.5)
    with pytest.raises(InvalidArgumentError):
        plan_gait(poly, hand(), MU, goal="free-face:9")
    with pytest.raises(InvalidArgumentError):
        plan_gait(poly, hand(), MU, goal="cycle", max_steps=0)


def test_cli_gait_writes_json_and_rejects_bad_goals(tmp_path, capsys):
    out = tmp_path / "g.json"
    assert main(["gait", "box", "--scale", "1.5", "--auto", "--goal", "cycle:1",
                 "--json", str(out)]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "reached" in text and "place" in text
    doc = json.loads(out.read_text())
    assert doc["schema"] == "handgrasp.gait/1" and doc["reached"]
    assert [m["action"] for m in doc["moves"]] == ["place", "lift", "place"]
    bad = tmp_path / "bad.json"
    assert main(["gait", "box", "--auto", "--goal", "free-face:99", "--json", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "goal" in err and "0..5" in err and "Traceback" not in err
    assert not bad.exists()


def test_the_recheck_catches_a_tampered_gait():
    """The independent re-check is not vacuous: a finger off its contact fails it."""
    from dataclasses import replace

    gait = _gait("box", 1.5, "cycle")
    s = gait.states[1]
    q = s.q.copy()
    q[-1] += 0.3  # the last joint of the hand's last finger (ring tip joint on the Allegro)
    bad = replace(gait, states=(gait.states[0], replace(s, q=q), *gait.states[2:]))
    with pytest.raises(AssertionError):
        _check_gait(bad)


#: A held initial grasp on the 60-face ovoid x2.5 (from find_hand_initial_grasps, seed 0):
#: the thumb on face 23, the middle and ring fingers both on face 36.
OVOID_START = [[-0.002564, 0.024342, -0.046567], [-0.025465, -0.058203, 0.000325],
               [0.004609, -0.053688, 0.008364]]  # fmt: skip
OVOID_FACES = [23, 36, 36]


def test_free_face_clears_a_face_two_fingers_touch():
    poly = _poly("pentakis60", 2.5)
    gait = plan_gait(
        poly, hand(), MU, OVOID_START, faces=OVOID_FACES, goal="free-face:36",
        rng=np.random.default_rng(0),
    )  # fmt: skip
    assert gait.reached, gait.note
    assert sum(t.face == 36 for t in gait.states[0].touches) == 2
    assert all(t.face != 36 for t in gait.states[-1].touches)
    assert all(t.face != 36 for s in gait.states[1:] for t in s.touches if t.finger == "index")
    assert len(gait.moves) >= 3  # both fingers leave face 36, one at a time
    _check_gait(gait)


def test_free_face_on_the_box_is_unreachable_and_says_why():
    # On a box, with mu < 0.5, every force-closure grasp has contacts on two opposite
    # faces; from an opposed start the fixed palm leaves the fingers no third face.
    gait = _gait("box", 1.5, "cycle")
    start = gait.states[0]
    face = next(t.face for t in start.touches if t.finger != "thumb")
    out = plan_gait(
        gait.polyhedron, hand(), MU, np.array([t.point for t in start.touches]),
        faces=[t.face for t in start.touches], goal=f"free-face:{face}",
        rng=np.random.default_rng(0), time_budget=10.0,
    )  # fmt: skip
    assert not out.reached
    assert f"free-face:{face} not reached" in out.note and "blocked by" in out.note
    _check_gait(out)


def test_a_mass_every_state_must_carry():
    from handgrasp.capacity import held_capacity

    poly = _poly("box", 1.5)
    gait = plan_gait(poly, hand(), MU, goal="cycle:1", rng=np.random.default_rng(0), mass=0.1)
    assert gait.reached, gait.note
    doc = gait.to_json()
    assert doc["mass_kg"] == 0.1
    com = poly.mesh.center_mass
    for s in doc["states"]:
        # Recomputed from the JSON alone: the capacity the state claims, at least the mass.
        cap = held_capacity(
            hand(), [c["point"] for c in s["contacts"]], [c["normal"] for c in s["contacts"]],
            [c["finger"] for c in s["contacts"]], doc["palm_pose"]["position"],
            doc["palm_pose"]["quaternion_wxyz"], s["joints"], MU, com,
        )  # fmt: skip
        assert cap.full.capacity_kg == pytest.approx(s["capacity_kg"], rel=1e-6)
        assert s["capacity_kg"] >= 0.1
    assert doc["min_capacity_kg"] == min(s["capacity_kg"] for s in doc["states"])
    heavy = plan_gait(poly, hand(), MU, goal="cycle:1", rng=np.random.default_rng(0), mass=5.0)
    assert not heavy.reached and not heavy.states
    assert "carries 5 kg" in heavy.note


def test_cli_gait_that_never_starts_still_writes_its_reports(tmp_path, capsys):
    out, page = tmp_path / "g.json", tmp_path / "g.html"
    code = main(["gait", "box", "--scale", "0.1", "--auto", "--goal", "cycle",
                 "--json", str(out), "--html", str(page)])  # fmt: skip
    assert code == 0
    assert "not reached" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["states"] == [] and doc["moves"] == [] and not doc["reached"]
    assert "try --scale" in doc["note"]
    assert doc["note"].split(":")[0][:20] in page.read_text()


def test_cli_defaults_are_the_planners():
    from handgrasp import gait, gait_command

    assert gait_command._DEFAULT_MAX_STEPS == gait.DEFAULT_MAX_STEPS
    assert gait_command._DEFAULT_BUDGET_S == gait.DEFAULT_TIME_BUDGET_S
