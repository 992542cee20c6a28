"""planning.HELD_MORE: a held pass that screens nothing, or reaches few, holds more grasps."""

from __future__ import annotations

import math

import numpy as np
import trimesh

from handgrasp import objects, planning
from handgrasp.planning import plan
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import distinct_reached
from tests.ik_fixtures import check_independently, hand

MU = 0.36


def _capsule() -> Polyhedron:
    # benchmarks/bench_plan.py's capsule: 11 cm long, 5.6 cm across.
    mesh = trimesh.creation.capsule(height=0.054, radius=0.028, count=[24, 24])
    return Polyhedron.from_trimesh(mesh, source="capsule")


def _counting(monkeypatch, name: str) -> list[int]:
    """Count the calls of ``planning.<name>`` (the real function still runs)."""
    calls: list[int] = []
    real = getattr(planning, name)

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(planning, name, counted)
    return calls


def test_held_more_rescues_a_seed_whose_holds_screen_nothing(monkeypatch):
    # The capsule at seed 9: the rule off, neither pass's three held grasps lets the free
    # finger screen enough, and no grasp is reached; with it, the pass goes on to held
    # grasps that screen candidates and reaches at least three distinct grasps. The
    # reached grasps are re-checked with yourdfpy's kinematics and trimesh's geometry.
    poly = _capsule()
    monkeypatch.setattr(planning, "HELD_MORE", 0)
    off = plan(poly, hand(), MU, rng=np.random.default_rng(9), workers=1)
    assert distinct_reached(off.grasps[:8]) < 3
    monkeypatch.setattr(planning, "HELD_MORE", 2)
    holds = _counting(monkeypatch, "held_grasp")
    pools = _counting(monkeypatch, "initial_triples")
    on = plan(poly, hand(), MU, rng=np.random.default_rng(9), workers=1)
    assert distinct_reached(on.grasps[:8]) >= 3
    assert on.initial_source == "held"
    # Reached in the first pass (one pool of triples: no wide-span pass), holding more
    # triples than its initial_tries (3).
    assert len(pools) == 1 and len(holds) > 3
    for g in on.feasible[:2]:
        chk = check_independently(hand(), g.ik, g.contacts, g.normals, poly.mesh)
        assert max(chk.tip_error_m.values()) < 1.5e-3, chk
        assert max(chk.pad_angle_rad.values()) < math.atan(MU) + 1e-3, chk
        assert chk.max_depth_m < 2e-3, chk


def test_held_more_does_nothing_when_the_first_held_grasps_reach_enough(monkeypatch):
    # The box x1.5 at seed 0 reaches its grasps from its first held grasp: the rule
    # neither holds more nor tests a free finger, and the plan is the same with it off.
    poly = Polyhedron.from_trimesh(objects.get("box").mesh, scale=1.5)
    touches = _counting(monkeypatch, "free_finger_touches")
    holds = _counting(monkeypatch, "held_grasp")
    on = plan(poly, hand(), MU, rng=np.random.default_rng(0), workers=1)
    n_on = len(holds)
    assert distinct_reached(on.grasps[:8]) >= 3 and not touches
    monkeypatch.setattr(planning, "HELD_MORE", 0)
    off = plan(poly, hand(), MU, rng=np.random.default_rng(0), workers=1)
    assert len(holds) == 2 * n_on
    assert [g.contacts.tobytes() for g in on.grasps] == [g.contacts.tobytes() for g in off.grasps]


def test_held_more_test_gives_turned_down_held_grasps_no_regions(monkeypatch):
    # With free_finger_touches turning every extra held grasp down, each held pass asks
    # for regions of at most initial_tries held grasps (the extra ones cost their hold
    # only), and the failure note names the rule. pentakis60 x2.0 at seed 3: nothing is
    # reached (its free finger screens nothing in either pass).
    poly = Polyhedron.from_trimesh(objects.get("pentakis60").mesh, scale=2.0)
    monkeypatch.setattr(planning, "free_finger_touches", lambda _req, _initial: False)
    regions = _counting(monkeypatch, "regions_of")
    holds = _counting(monkeypatch, "held_grasp")
    p = plan(poly, hand(), MU, rng=np.random.default_rng(3), workers=1, hand_first=False)
    assert not p.feasible
    assert len(regions) <= 2 * 3 < len(holds)
    assert "HELD_MORE_TEST" in p.note and "HELD_MORE" in p.note


def test_free_finger_touches_is_the_static_screen_of_a_surface_sample():
    # Independent of the helper: screen the same sample with each hint's
    # FreeFingerScreen one point at a time; the helper says True exactly when one
    # point passes one screen. On the capsule's first held grasps.
    from handgrasp.screening import FreeFingerScreen, body_planes, far_from

    poly = _capsule()
    req = planning.validate_request(
        poly, hand(), MU, None, top=32, backend="pinocchio", workers=1, initial_tries=3,
        max_assignments=2, max_starts=4, hand_first=True, hold_initial=True,
        time_budget=None, progress=None, stage_progress=None,
    )  # fmt: skip
    gen = np.random.default_rng(0)
    pts, tri = trimesh.sample.sample_surface(poly.mesh, planning.TOUCH_SAMPLES, seed=0)
    nrm = np.asarray(poly.mesh.face_normals)[tri]
    seen = set()
    for triple in planning.initial_triples(req, gen)[:4]:
        held = planning.held_grasp(req, triple, gen)
        if held is None:
            continue
        keep = far_from(pts, held.contacts, req.spacing)
        hit = False
        for hint in held.hints:
            screen = FreeFingerScreen(req.hand, hint, MU, req.spacing, body_planes(poly))
            for p, n in zip(pts[keep], nrm[keep], strict=True):
                ok, _j = screen.screen(p[None], n[None])
                hit = hit or bool(ok[0])
        assert planning.free_finger_touches(req, held) is hit
        seen.add(hit)
    assert seen  # some held grasps were tested
