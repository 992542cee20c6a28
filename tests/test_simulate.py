"""MuJoCo hold and lift tests: calibration against the analytic capacity, controls, CLI."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import handgrasp as hg
from handgrasp.capacity import contact_jacobians
from handgrasp.cli import main
from handgrasp.simulate import GraspRunner, SimGrasp, simulate

MU = 0.36


@pytest.fixture(scope="module")
def box() -> hg.Polyhedron:
    return hg.Polyhedron.from_trimesh(hg.objects.get("box").mesh, scale=1.5, source="builtin:box")


@pytest.fixture(scope="module")
def box_plan(box: hg.Polyhedron) -> hg.Plan:
    hand = hg.load_hand("allegro_right")
    return hg.plan(box, hand, MU, top=2, rng=np.random.default_rng(0), workers=1)


@pytest.fixture(scope="module")
def runner(box_plan: hg.Plan) -> GraspRunner:
    g = box_plan.feasible[0]
    return GraspRunner(box_plan.hand, box_plan.polyhedron, SimGrasp.from_ranked(g), MU)


def test_mujoco_jacobian_matches_pinocchio(runner: GraspRunner) -> None:
    """The scene's palm pose and joint mapping agree with the analysis's Jacobians."""
    import mujoco

    scene, grasp = runner.scene, runner.grasp
    for k in range(4):
        role = grasp.role_of(k)
        (jac,) = contact_jacobians(
            runner.hand,
            grasp.palm_position,
            grasp.palm_quaternion_wxyz,
            grasp.joints,
            grasp.contacts[[k]],
            [role],
        )
        body = scene.model.body(runner.hand.finger(role).tip_frame).id
        jacp = np.zeros((3, scene.model.nv))
        mujoco.mj_jac(scene.model, scene.data, jacp, None, grasp.contacts[k], body)
        cols = [scene.dof_of[j] for j in runner.hand.finger(role).joints]
        np.testing.assert_allclose(jacp[:, cols], jac, atol=1e-9)


def test_calibration_half_and_twice_capacity(runner: GraspRunner) -> None:
    cap = runner.capacity_kg
    assert cap > 0.05
    assert runner.hold(0.5 * cap).ok
    assert not runner.hold(2.0 * cap).ok
    promised = runner.grasp.lift
    assert promised
    for k in promised:
        c = runner.lift_capacity_kg[k]
        assert c > 0.02
        half = runner.lift(k, 0.5 * c)
        assert half.ok, (k, c, half)
        assert not runner.lift(k, 2.0 * c).ok


def test_non_force_closure_lift_fails(runner: GraspRunner) -> None:
    others = [k for k in range(4) if k not in runner.grasp.lift]
    assert others  # the thumb: the three fingers left are all on one face
    for k in others:
        assert runner.lift_capacity_kg[k] == 0.0
        res = runner.lift(k, 0.05)
        assert not res.ok
        assert res.drift_mm > 20.0


def test_negative_control_open_hand_drops(box_plan: hg.Plan) -> None:
    """Joints at their lower limits: no finger holds the object, the hold fails."""
    g = SimGrasp.from_ranked(box_plan.feasible[0])
    opened = replace(g, joints={j: lo for j, (lo, _hi) in box_plan.hand.joint_limits.items()})
    run = GraspRunner(box_plan.hand, box_plan.polyhedron, opened, MU)
    res = run.hold(0.05)
    assert not res.ok
    assert min(res.per_direction_mm) > 20.0  # it falls whichever way gravity points


def test_simulate_document_and_cli(box_plan: hg.Plan, tmp_path: Path) -> None:
    plan_json = tmp_path / "plan.json"
    plan_json.write_text(json.dumps(box_plan.to_json()))
    out = tmp_path / "sim.json"
    assert (
        main(["simulate", str(plan_json), "--top", "1", "--mass", "0.05", "--json", str(out)]) == 0
    )
    doc = json.loads(out.read_text())
    assert doc["schema"] == "handgrasp.sim/1"
    assert set(doc) >= {"source", "mu", "mass_kg", "thresholds", "grasps", "timings_s"}
    assert doc["mass_kg"] == 0.05
    (g,) = doc["grasps"]
    assert set(g) == {"rank", "capacity_kg", "hold", "lifts"}
    assert g["hold"]["ok"] is True
    assert [lift["contact"] for lift in g["lifts"]] == [0, 1, 2, 3]
    for lift in g["lifts"]:
        assert set(lift) == {
            "contact",
            "finger",
            "promised",
            "capacity_kg",
            "ok",
            "drift_mm",
            "drift_deg",
        }
        # At 50 g every promised lift of this grasp has capacity to spare (> 0.1 kg).
        assert lift["ok"] == lift["promised"]
    # The Python API on the same document gives the same verdicts.
    rep = simulate(box_plan, mass=0.05, top=1)
    assert [r.ok for *_rest, r in rep.grasps[0].lifts] == [lift["ok"] for lift in g["lifts"]]


def test_gait_states(box_plan: hg.Plan, tmp_path: Path) -> None:
    """A gait document: each state is hold-tested with its own fingers."""
    g = box_plan.feasible[0]
    roles = {v: k for k, v in g.ik.assignment.items()}

    def state(index: int, contacts: list[int]) -> dict:
        return {
            "index": index,
            "contacts": [
                {
                    "finger": roles[k],
                    "point": g.contacts[k].tolist(),
                    "normal": g.normals[k].tolist(),
                    "face": 0,
                }
                for k in contacts
            ],
            "joints": dict(g.ik.joints),
            "margin_rad": 0.0,
            "lift": [],
        }

    promised = g.lift[0]
    unpromised = next(k for k in range(4) if k not in g.lift)
    doc = {
        "schema": "handgrasp.gait/1",
        "object": box_plan.polyhedron.describe(),
        "mu": MU,
        "hand": {"name": "allegro_right"},
        "palm_pose": {
            "position": g.ik.palm_position.tolist(),
            "quaternion_wxyz": g.ik.palm_quaternion_wxyz.tolist(),
        },
        "states": [
            state(0, [0, 1, 2, 3]),
            state(1, [k for k in range(4) if k != promised]),
            state(2, [k for k in range(4) if k != unpromised]),
        ],
    }
    path = tmp_path / "gait.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "sim.json"
    assert main(["simulate", str(path), "--mass", "0.03", "--json", str(out)]) == 0
    sim = json.loads(out.read_text())
    assert [s["index"] for s in sim["states"]] == [0, 1, 2]
    assert [s["ok"] for s in sim["states"]] == [True, True, False]
    assert sim["states"][2]["capacity_kg"] == 0.0


def test_cli_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["simulate", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "JSON" in err[0]
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"schema": "handgrasp.regions/1"}))
    assert main(["simulate", str(other)]) == 2
    assert "handgrasp.plan/1" in capsys.readouterr().err
    assert main(["simulate", str(tmp_path / "missing.json")]) == 2
    with pytest.raises(SystemExit) as exc:
        main(["simulate", str(other), "--mass", "-1"])
    assert exc.value.code == 2


def test_plan_cli_mass_rank_by_capacity_simulate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, page = tmp_path / "plan.json", tmp_path / "plan.html"
    argv = ["plan", "box", "--scale", "1.5", "--auto", "--top", "2", "--workers", "1"]
    argv += ["--mass", "0.2", "--rank-by", "capacity", "--simulate", "--quiet"]
    assert main([*argv, "--json", str(out), "--html", str(page)]) == 0
    text = capsys.readouterr().out
    assert "cap kg" in text and "gait kg" in text and "load: " in text
    doc = json.loads(out.read_text())
    assert doc["schema"] == "handgrasp.plan/1"
    assert doc["capacity"]["mass_kg"] == 0.2 and doc["capacity"]["rank_by"] == "capacity"
    reached = [e for e in doc["ranking"] if e["feasible"]]
    gait = [e["quality"]["gait_capacity_kg"] for e in reached]
    assert gait == sorted(gait, reverse=True)
    sim = doc["simulation"]
    assert sim["schema"] == "handgrasp.sim/1" and sim["mass_kg"] == 0.2
    assert [g["rank"] for g in sim["grasps"]] == [e["rank"] for e in reached]
    # The simulation and the analysis agree on which promised lifts carry 0.2 kg here.
    for g in sim["grasps"]:
        for lift in g["lifts"]:
            if lift["promised"]:
                assert lift["ok"] == (lift["capacity_kg"] >= 0.2)
    html = page.read_text()
    assert "id='capacity'" in html and "id='simulation'" in html


def test_hard_negative_opposing_faces_fails(box_plan: hg.Plan) -> None:
    """Thumb moved 3 cm on its face: thumb + two fingers on the opposite face, just not FC.

    A hard negative: the three contacts oppose each other but miss force closure by
    fractions of a degree; the lift must still drop the object.
    """
    from handgrasp.closure import force_closure
    from handgrasp.ik import solve_grasp_ik

    g = box_plan.feasible[0]
    box = box_plan.polyhedron
    thumb = g.ik.assignment["thumb"]
    moved = g.contacts.copy()
    moved[thumb] += [-0.03, 0.0, 0.0]
    snap = box.snap(moved)
    ik = solve_grasp_ik(
        box_plan.hand,
        snap.points,
        snap.normals,
        MU,
        obstacle=box.mesh,
        assignment=g.ik.assignment,
        rng=np.random.default_rng(0),
    )
    assert ik.feasible
    sg = SimGrasp(
        0,
        snap.points,
        snap.normals,
        dict(ik.assignment),
        ik.palm_position,
        ik.palm_quaternion_wxyz,
        dict(ik.joints),
        (),
    )
    run = GraspRunner(box_plan.hand, box, sg, MU)
    checked = 0
    for k in range(4):
        keep = [i for i in range(4) if i != k]
        fc = force_closure(snap.points[keep], snap.normals[keep], MU)
        opposing = np.min(snap.normals[keep] @ snap.normals[thumb]) < -0.99
        if k == thumb or fc.is_force_closure or not opposing:
            continue
        checked += 1
        assert run.lift_capacity_kg[k] == 0.0
        assert not run.lift(k, 0.045).ok
    assert checked >= 2
