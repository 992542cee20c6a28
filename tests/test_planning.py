"""The staged planner: validation, fallback order, fail-fast tests, time budget, ranking order."""

from __future__ import annotations

import math
from dataclasses import replace
from types import MappingProxyType

import numpy as np
import pytest

from handgrasp import objects, planning, ranking
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.ik.result import IKResult
from handgrasp.planning import AUTO_STRATEGIES, GIVEN_STRATEGIES, plan
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import (
    DUPLICATE_DISTANCE_M,
    RankedGrasp,
    distinct_reached,
    duplicate_of,
    epsilon_l1,
    order_grasps,
    rank_grasps,
    with_epsilons,
)
from tests.ik_fixtures import check_independently, hand

MU = 0.36
ROLES = ("thumb", "index", "middle", "ring")


def _poly(name: str, scale: float) -> Polyhedron:
    base = objects.get(name)
    return Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)


def test_fallback_order_is_data():
    assert [s.name for s in AUTO_STRATEGIES] == ["held", "geometric", "hand-first"]
    assert [s.name for s in GIVEN_STRATEGIES] == ["held", "given"]


@pytest.mark.parametrize(
    ("name", "value"),
    [("workers", 0), ("initial_tries", 0), ("max_starts", 0), ("time_budget", -1.0)],
)
def test_bad_arguments_are_named(name, value):
    with pytest.raises(InvalidArgumentError, match=name):
        plan(_poly("box", 1.5), hand(), MU, **{name: value})


@pytest.mark.parametrize(("scale", "words"), [(0.1, "fingertips need"), (5.0, "narrowest width")])
def test_reach_test_ends_hopeless_objects_at_once(scale, words):
    # 8 x 6 x 5 mm: four fingertips do not fit; 40 x 30 x 25 cm: the thumb cannot
    # span the narrowest width. No stage runs; the note says why.
    calls: list[str] = []
    p = plan(
        _poly("box", scale),
        hand(),
        MU,
        workers=1,
        stage_progress=lambda stage, _d, _t: calls.append(stage),
    )
    assert p.grasps == () and p.regions is None
    assert words in p.note
    assert calls == []


def test_time_budget_stops_the_search_with_a_note():
    # A budget far below one held grasp's cost: the search stops after the first
    # stage that checks it, and the note says the budget ran out.
    p = plan(_poly("pentakis60", 1.5), hand(), MU, workers=1, time_budget=1e-3)
    assert not p.feasible
    assert "time budget of 0.001 s ran out" in p.note


def test_failure_path_says_why_and_skips_the_fallbacks(monkeypatch):
    # The 8 cm ovoid: the hand holds initial grasps but its free finger reaches
    # no region point; the slow fallbacks (meant for grasps the hand cannot
    # hold) are not run, and the note explains both.
    # It is 87 mm across, within the default span: the wide span would keep the
    # same triples, so no second pool is sampled once the first is used up.
    stages: list[str] = []
    pools: list[float] = []
    real = planning.initial_triples

    def counted(req, gen, span=planning.DEFAULT_SPAN_M):
        pools.append(span)
        return real(req, gen, span)

    monkeypatch.setattr(planning, "initial_triples", counted)
    p = plan(
        _poly("pentakis60", 1.5),
        hand(),
        MU,
        workers=1,
        stage_progress=lambda stage, _d, _t: stages.append(stage),
    )
    assert not p.feasible and p.initial_source == "held"
    assert "free finger touches none" in p.note
    assert "were not run" in p.note
    assert "no wide-span search: the object is 87 mm across" in p.note
    assert pools == [planning.DEFAULT_SPAN_M]
    assert "hand-first" not in stages
    assert {"initial", "holds", "regions", "screen", "IK"} <= set(stages)


@pytest.mark.parametrize(("name", "scale"), [("pentakis60", 1.5), ("box", 1.5), ("frame", 1.0)])
def test_object_diameter_is_the_largest_vertex_distance(name, scale):
    # Reference: every pair of mesh vertices (not only the hull's).
    poly = _poly(name, scale)
    v = np.asarray(poly.mesh.vertices)
    brute = float(np.linalg.norm(v[:, None] - v[None], axis=2).max())
    assert planning.object_diameter(poly) == pytest.approx(brute, rel=1e-12)


def _ik(assignment: dict[str, int], feasible: bool = True) -> IKResult:
    zero = MappingProxyType({r: 0.0 for r in ROLES})
    return IKResult(
        feasible=feasible,
        reasons=() if feasible else ("tip_error: thumb 3.0 mm > 1 mm",),
        tip_error_mm=zero,
        pad_angle_deg=zero,
        min_distance_mm=0.0,
        joint_margin_rad=0.1,
        palm_position=np.zeros(3),
        palm_quaternion_wxyz=np.array([1.0, 0, 0, 0]),
        joints=MappingProxyType({}),
        iterations=1,
        time_ms=1.0,
        backend="pinocchio",
        assignment=MappingProxyType(assignment),
    )


def _grasp(k: int, p4: list[float], score: float, assignment: dict[str, int]) -> RankedGrasp:
    # A box 6 x 4 x 4 cm: P1, P2 on the x faces, P3 on -y, P4 on +y (all lifts promised).
    contacts = np.array([[-0.03, 0, 0], [0.03, 0, 0], [0, -0.02, 0], p4])
    normals = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, 1.0, 0]])
    margins = (0.1, 0.1, 0.1, 0.1)
    return RankedGrasp.unranked(
        k, contacts, normals, (0, 1, 2, 3), margins, _ik(assignment), score, MU
    )


def test_rank_grasps_dedupes_and_spreads():
    a = {"thumb": 0, "index": 1, "middle": 2, "ring": 3}
    b = {"thumb": 1, "index": 0, "middle": 2, "ring": 3}
    near = 0.4 * DUPLICATE_DISTANCE_M
    grasps = [
        _grasp(0, [0.0, 0.02, 0.0], 0.9, a),
        _grasp(1, [near, 0.02, 0.0], 0.89, a),  # duplicate of 0
        _grasp(2, [0.0, 0.02, 2 * near], 0.88, a),  # 0.8 x the distance: duplicate of 0
        _grasp(3, [0.0, 0.02, 0.01], 0.87, a),  # distinct, same group as 0
        _grasp(4, [near, 0.02, 0.0], 0.5, b),  # other assignment: distinct
    ]
    faces = [3, 3, 3, 3, 3]
    ranked = rank_grasps(grasps, 3, faces=faces, mu=MU, centre=np.zeros(3), length=0.04)
    # Three distinct grasps exist and top=3 gives them; the other assignment's
    # group comes second (spread) although its quality is lower.
    assert [g.candidate for g in ranked] == [0, 4, 3]
    assert [g.rank for g in ranked] == [1, 2, 3]
    for i, g in enumerate(ranked):
        assert duplicate_of(g, ranked[:i]) is None
        assert g.quality["epsilon"] > 0.0
    everything = rank_grasps(grasps, 5, faces=faces, mu=MU, centre=np.zeros(3), length=0.04)
    assert [g.candidate for g in everything] == [0, 4, 3, 1, 2]


def test_epsilons_added_later_are_those_the_ranking_gives():
    a = {"thumb": 0, "index": 1, "middle": 2, "ring": 3}
    grasps = [
        _grasp(0, [0.0, 0.02, 0.0], 0.9, a),
        _grasp(1, [0.0, 0.02, 0.01], 0.87, a),
        replace(_grasp(2, [0.0, 0.02, -0.01], 0.4, a), ik=_ik(a, feasible=False)),
    ]
    kw = {"faces": [3, 3, 3], "mu": MU, "centre": np.zeros(3), "length": 0.04}
    whole = rank_grasps(grasps, 3, **kw)
    bare = order_grasps(grasps, 3, faces=kw["faces"])
    assert not any("epsilon" in g.quality for g in bare)
    later = with_epsilons(bare, MU, np.zeros(3), 0.04)

    def same(x: RankedGrasp, y: RankedGrasp) -> bool:
        # Same grasp, same quality keys in the same order, same floats (NaN as NaN).
        return (
            (x.candidate, x.rank) == (y.candidate, y.rank)
            and list(x.quality) == list(y.quality)
            and np.array_equal(list(x.quality.values()), list(y.quality.values()), equal_nan=True)
        )

    assert len(later) == len(whole) == 3
    assert all(same(x, y) for x, y in zip(later, whole, strict=True))
    again = with_epsilons(later, MU, np.zeros(3), 1.0)  # another length: kept, not recomputed
    assert all(x is y for x, y in zip(again, later, strict=True))
    # Independent value: epsilon_l1 of the contacts themselves.
    g = next(g for g in later if g.feasible)
    assert g.quality["epsilon"] == epsilon_l1(g.contacts, g.normals, MU, np.zeros(3), 0.04)
    assert math.isnan(next(g for g in later if not g.feasible).quality["epsilon"])


def test_plans_carry_epsilons_computed_once_for_the_grasps_returned(monkeypatch):
    calls: list[bytes] = []
    real = ranking.epsilon_l1

    def counted(points, *args, **kwargs):
        calls.append(np.ascontiguousarray(points).tobytes())
        return real(points, *args, **kwargs)

    monkeypatch.setattr(ranking, "epsilon_l1", counted)
    p = plan(_poly("box", 1.5), hand(), MU, top=4, rng=np.random.default_rng(0), workers=1)
    assert p.feasible
    for g in p.grasps:
        assert "epsilon" in g.quality and "epsilon_lift_min" in g.quality
    # One hull per distinct contact set of the returned grasps (four contacts and
    # each promised triple), none for rankings built and discarded on the way.
    want = set()
    for g in p.feasible:
        want.add(np.ascontiguousarray(g.contacts).tobytes())
        for k in g.lift:
            want.add(np.ascontiguousarray(g.contacts[[i for i in range(4) if i != k]]).tobytes())
    assert sorted(calls) == sorted(want)


def test_top_k_gives_k_distinct_grasps_on_the_box():
    p = plan(_poly("box", 1.5), hand(), MU, top=8, rng=np.random.default_rng(0), workers=1)
    reached = p.feasible
    assert len(reached) == 8
    for i, g in enumerate(reached):
        assert duplicate_of(g, reached[:i]) is None
    box = _poly("box", 1.5)
    for g in reached[:2]:  # the independent FK re-check of reached grasps
        chk = check_independently(hand(), g.ik, g.contacts, g.normals, box.mesh)
        assert max(chk.tip_error_m.values()) < 1.5e-3, chk
        assert max(chk.pad_angle_rad.values()) < math.atan(MU) + 1e-3, chk
        assert chk.max_depth_m < 2e-3, chk


def test_distinct_reached_counts_reached_grasps_no_two_duplicates():
    a = {"thumb": 0, "index": 1, "middle": 2, "ring": 3}
    b = {"thumb": 1, "index": 0, "middle": 2, "ring": 3}
    near = 0.4 * DUPLICATE_DISTANCE_M
    grasps = [
        _grasp(0, [0.0, 0.02, 0.0], 0.9, a),
        _grasp(1, [near, 0.02, 0.0], 0.89, a),  # duplicate of 0
        _grasp(2, [0.0, 0.02, 0.01], 0.87, a),  # distinct
        _grasp(3, [near, 0.02, 0.0], 0.5, b),  # other assignment: distinct
        replace(_grasp(4, [0.0, 0.02, -0.01], 0.4, a), ik=_ik(a, feasible=False)),
    ]
    # Reference: greedy over the reached grasps with the definition written out.
    kept: list[RankedGrasp] = []
    for g in grasps:
        if not g.feasible:
            continue
        if not any(
            dict(g.ik.assignment) == dict(h.ik.assignment)
            and np.linalg.norm(g.contacts - h.contacts, axis=1).max() < DUPLICATE_DISTANCE_M
            for h in kept
        ):
            kept.append(g)
    assert distinct_reached(grasps) == len(kept) == 3
    assert distinct_reached(grasps[4:]) == 0


def test_ik_stops_dispatching_chunks_once_enough_are_reached(monkeypatch):
    # Fake jobs: job k is reached when k >= 10. With enough=2 the first chunk
    # (jobs 0-7) reaches none, the second (8-15) reaches 6: no third chunk.
    def fake(job):
        return job[0], planning._pack(_ik({"thumb": 0}, feasible=job[0] >= 10))

    monkeypatch.setattr(planning, "_solve_job", fake)
    req = _request(_poly("box", 1.5), top=4)
    jobs = [(k,) for k in range(30)]
    got = planning._run_jobs(req, jobs, math.inf, enough=2)
    assert sorted(got) == list(range(2 * planning.IK_CHUNK))
    assert sum(r.feasible for r in got.values()) == 2 * planning.IK_CHUNK - 10
    assert sorted(planning._run_jobs(req, jobs, math.inf)) == list(range(30))


def test_ik_gives_up_after_give_up_jobs_in_a_row_not_reached(monkeypatch):
    # Fake jobs, reached as ``hits`` says. Chunks of IK_CHUNK; no chunk starts once the
    # last ``give_up`` jobs (in order) were all not reached, nor once ``enough`` are.
    chunk = planning.IK_CHUNK
    hits = {3, chunk + 5}  # one reached job in each of the first two chunks
    ik_hits = {k: _ik({"thumb": 0}, feasible=k in hits) for k in range(10 * chunk)}

    def fake(job):
        return job[0], planning._pack(ik_hits[job[0]])

    monkeypatch.setattr(planning, "_solve_job", fake)
    req = _request(_poly("box", 1.5), top=4)
    jobs = [(k,) for k in range(10 * chunk)]
    got = planning._run_jobs(req, jobs, math.inf, enough=100, give_up=2 * chunk)
    # Reference: walk the chunks, stopping where the rule says.
    expected: list[int] = []
    for a in range(0, len(jobs), chunk):
        if len(expected) >= 2 * chunk and not hits & set(expected[-2 * chunk :]):
            break
        expected.extend(range(a, a + chunk))
    assert sorted(got) == expected == list(range(4 * chunk))  # chunks 3 and 4 all fail
    # Without give_up every job runs (enough is never met).
    assert sorted(planning._run_jobs(req, jobs, math.inf, enough=100)) == list(range(10 * chunk))
    # give_up larger than the jobs run so far never stops early.
    assert len(planning._run_jobs(req, jobs[:chunk], math.inf, enough=100, give_up=chunk + 1)) == (
        chunk
    )


def test_hand_first_gives_up_after_placements_without_a_grasp():
    # pentakis60 x1.5: the hand-first search finds no grasp there; with
    # give_up=3 it slides 3 placements and stops.
    from handgrasp.hand_grasps import sample_hand_grasps

    calls: list[int] = []
    found = sample_hand_grasps(
        _poly("pentakis60", 1.5), MU, hand(), np.random.default_rng(0), count=3,
        give_up=3, progress=lambda done, _t: calls.append(done),
    )  # fmt: skip
    assert found == [] and calls == [1, 2, 3]
    with pytest.raises(InvalidArgumentError, match="give_up"):
        sample_hand_grasps(_poly("box", 1.5), MU, hand(), give_up=0)


def test_geometric_search_probes_before_verifying_everything():
    # The baseline pipeline (no holds) on the 8 cm ovoid: the first candidates'
    # IK fails, so the rest are not verified, and the note says so.
    p = plan(
        _poly("pentakis60", 1.5), hand(), MU, workers=1, hold_initial=False, hand_first=False,
        rng=np.random.default_rng(0),
    )  # fmt: skip
    assert not p.feasible
    assert len(p.grasps) == planning.PROBE_CANDIDATES < len(p.candidates)
    assert "were not verified" in p.note


def test_only_the_kept_held_grasp_is_filled(monkeypatch):
    # pentakis60 x1.5: the hand holds 2 initial grasps, its free finger screens
    # no candidate of either; both are screened, only the one kept gets the
    # fill-in selection (planning.select_candidates; the screen has its own).
    fills: list[int] = []
    real = planning.select_candidates

    def counted(regions, count, **kw):
        fills.append(count)
        return real(regions, count, **kw)

    monkeypatch.setattr(planning, "select_candidates", counted)
    screens: list[planning.ScreenedSet] = []
    real_screen = planning.screen_candidates

    def seen(req, regions, initial, gen):
        screens.append(real_screen(req, regions, initial, gen))
        return screens[-1]

    monkeypatch.setattr(planning, "screen_candidates", seen)
    p = plan(_poly("pentakis60", 1.5), hand(), MU, workers=1, rng=np.random.default_rng(0))
    assert "holds 2 of the initial grasps" in p.note
    assert len(screens) == 2 and all(s.screened == 0 for s in screens)
    assert fills == [4 * planning.DEFAULT_TOP]


@pytest.mark.parametrize(("name", "scale"), [("frustum14", 1.5), ("pentakis60", 2.0)])
def test_screened_count_before_fill_ins_is_exact_when_it_says_so(monkeypatch, name, scale):
    # Each held grasp's screened count before fill-ins is an upper bound of the
    # count after them, and equal when ``exact``: checked by filling every one.
    seen: list[tuple[planning.PlanRequest, planning.ScreenedSet]] = []
    real = planning.screen_candidates

    def keep(req, regions, initial, gen):
        seen.append((req, real(req, regions, initial, gen)))
        return seen[-1][1]

    monkeypatch.setattr(planning, "screen_candidates", keep)
    p = plan(_poly(name, scale), hand(), MU, workers=1, rng=np.random.default_rng(0))
    assert p.feasible and seen
    for req, part in seen:
        after = planning.fill_candidates(req, part).screened
        assert after <= part.screened
        if part.exact:
            assert after == part.screened
    if name == "frustum14":  # there the fill-ins do change a count: both cases are checked
        assert any(not part.exact for _req, part in seen)


def test_next_held_grasps_are_verified_while_few_are_reached(monkeypatch):
    # The case made on purpose rather than found by a seed (a seed's course changes
    # with the libraries' rounding): every hold returns the same held grasp of the
    # 60-face ovoid x2.0, so each pass holds several grasps with screened candidates
    # (top 128: no grasp screens the quarter of top that ends the pass early), and
    # the verification of the first grasp kept is made to reach nothing. The next
    # held grasps of the pass (at most NEXT_HELD) are then verified, the best is kept.
    real_hold, real_verified = planning.held_grasp, planning._verified
    first: list[object] = []

    def same_hold(req, triple, gen, faces=None):
        if not first:
            held = real_hold(req, triple, gen, faces=faces)
            if held is None:
                return None
            first.append(held)
        return first[0]

    passes: list[list[tuple[int, int]]] = []  # per pass (_plan_initials): (screened, reached)
    real_pass = planning._plan_initials

    def one_pass(*args, **kwargs):
        passes.append([])
        return real_pass(*args, **kwargs)

    def verified(req, state, gen, timings, stats):
        out = real_verified(req, state, gen, timings, stats)
        if not passes[-1]:  # the grasp kept reaches nothing
            out = replace(out, grasps=())
        passes[-1].append((state.screened, len(out.feasible)))
        return out

    monkeypatch.setattr(planning, "held_grasp", same_hold)
    monkeypatch.setattr(planning, "_plan_initials", one_pass)
    monkeypatch.setattr(planning, "_verified", verified)
    top = 128
    p = plan(_poly("pentakis60", 2.0), hand(), MU, top=top, workers=1, rng=np.random.default_rng(0))
    assert first and any(len(one) >= 2 for one in passes)
    for one in passes:
        assert len(one) <= 1 + planning.NEXT_HELD
        assert all(0 < screened < top // 4 for screened, _ in one)
        for k in range(1, len(one)):  # a next grasp only while few are reached
            assert 2 * max(r for _, r in one[:k]) < top
    assert len(p.feasible) == max(r for one in passes for _, r in one) > 0


def test_a_hand_named_again_is_the_same_object_while_its_files_are_unchanged(monkeypatch):
    calls: list[object] = []
    real = planning.load_hand
    monkeypatch.setattr(planning, "_NAMED_HANDS", {})
    monkeypatch.setattr(planning, "load_hand", lambda spec: calls.append(spec) or real(spec))
    first = planning.named_hand("allegro_right")
    assert planning.named_hand("allegro_right") is first
    assert calls == ["allegro_right"]
    assert planning.named_hand("allegro_left") is not first  # another name, another hand
    # A changed hand.toml or URDF (another modification time) is read again.
    monkeypatch.setattr(planning, "_stamp", lambda _hand: (0, 0))
    again = planning.named_hand("allegro_right")
    assert again is not first and calls == ["allegro_right", "allegro_left", "allegro_right"]
    # plan() takes the kept hand for a name.
    req = planning.validate_request(
        _poly("box", 1.5), "allegro_right", MU, None, top=4, backend="pinocchio", workers=1,
        initial_tries=2, max_assignments=None, max_starts=2, hand_first=False,
        hold_initial=True, time_budget=None, progress=None, stage_progress=None,
    )  # fmt: skip
    assert req.hand is again


def test_duplicate_anchors_agree_with_brute_force_and_the_spread_order():
    from handgrasp.selection import Candidate

    rng = np.random.default_rng(5)
    centres = rng.uniform(-0.03, 0.03, (6, 3))
    pts = centres[rng.integers(0, 6, 40)] + rng.normal(
        scale=0.6 * DUPLICATE_DISTANCE_M, size=(40, 3)
    )
    anchors = planning.duplicate_anchors(list(pts))
    distinct = [k for k, a in enumerate(anchors) if a is None]
    gap = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    # Distinct points are pairwise at least the distance apart.
    assert all(gap[i, j] >= DUPLICATE_DISTANCE_M for i in distinct for j in distinct if i < j)
    for k, a in enumerate(anchors):
        if a is None:
            continue
        # Exactly the distinct points nearer than the distance, one of them earlier.
        assert set(a) == {j for j in distinct if gap[j, k] < DUPLICATE_DISTANCE_M}
        assert min(a) < k
    assert 6 <= len(distinct) < 40  # both kinds occur
    cands = [Candidate(p, 0, (0,), 1.0, 0, (0, 1)) for p in pts]
    kept, later = planning._spread_parts(cands)
    assert [id(c) for c in kept] == [id(cands[k]) for k in distinct]
    assert len(later) == 40 - len(distinct)


def _candidate_set(top: int):
    """A request on the box, five candidates (3 and 4 copy 0 and 1), a fake IK."""
    req = _request(_poly("box", 1.5), top=top)
    gen = np.random.default_rng(0)
    triple = planning.initial_triples(req, gen)[0]
    initial = planning.InitialGrasp(triple.points, faces=tuple(int(f) for f in triple.faces))
    regions = planning.regions_of(req, initial)
    from handgrasp.selection import select_candidates

    base = select_candidates(regions, 3, rng=np.random.default_rng(1), min_spacing=0.02)
    assert len(base) == 3
    near = [replace(c, point=c.point + 0.2 * DUPLICATE_DISTANCE_M) for c in base[:2]]
    chosen = (*base, *near)
    cands = planning.CandidateSet(regions, chosen, None, None, {}, len(chosen))
    return req, cands


def test_near_duplicates_are_verified_only_near_reached_candidates(monkeypatch):
    # Candidates 0, 1, 2 are distinct; 3 copies 0 (reached), 4 copies 1 (not
    # reached). The fake IK would reach 4, but it is not verified; with the
    # rule off every candidate is, the distinct ones first.
    calls: list[int] = []

    def fake(job):
        calls.append(job[0])
        return job[0], planning._pack(_ik({"thumb": 0}, feasible=job[0] in (0, 2, 3, 4)))

    monkeypatch.setattr(planning, "_solve_job", fake)
    req, cands = _candidate_set(8)
    assert planning.duplicate_anchors([c.point for c in cands.chosen]) == [
        None, None, None, (0,), (1,)
    ]  # fmt: skip
    _fours, results = planning.solve_candidates(req, cands, np.random.default_rng(0))
    assert calls == [0, 1, 2, 3] and sorted(results) == [0, 1, 2, 3]
    calls.clear()
    monkeypatch.setattr(planning, "SKIP_NEAR_FAILED", False)
    _fours, results = planning.solve_candidates(req, cands, np.random.default_rng(0))
    assert calls == [0, 1, 2, 3, 4] and results[4].feasible


def test_note_names_the_near_duplicates_not_verified(monkeypatch):
    # The IK reaches none: the distinct candidates are verified, their copies not,
    # and the note says why.
    monkeypatch.setattr(
        planning, "_solve_job", lambda job: (job[0], planning._pack(_ik({"thumb": 0}, False)))
    )
    req, cands = _candidate_set(8)
    got = planning._verified(req, cands, np.random.default_rng(0), {}, None)
    assert len(got.grasps) == 3 and not got.feasible
    assert "the other 2 were not verified" in got.note
    assert "2 of them lie within 5 mm of a candidate the hand does not reach" in got.note


def test_held_passes_are_compared_by_distinct_grasps_up_to_enough_then_reached():
    from handgrasp.ranking import Plan

    a = {"thumb": 0, "index": 1, "middle": 2, "ring": 3}
    near = 0.2 * DUPLICATE_DISTANCE_M

    def plan_of(points: list[list[float]]) -> Plan:
        grasps = tuple(_grasp(k, p, 0.9, a) for k, p in enumerate(points))
        return Plan(_poly("box", 1.5), hand(), MU, None, (), grasps, "pinocchio")

    req = _request(_poly("box", 1.5))
    # Seven reached, two distinct (copies of two grasps) against five, three distinct.
    copies = plan_of([[k * near, 0.02, z] for z in (0.0, 0.01) for k in range(4)][:7])
    spread = plan_of([[0.0, 0.02, z] for z in (-0.01, 0.0, 0.01)] + [[near, 0.02, 0.0]] * 2)
    assert (len(copies.feasible), distinct_reached(copies.feasible)) == (7, 2)
    assert (len(spread.feasible), distinct_reached(spread.feasible)) == (5, 3)
    assert planning._pass_key(req, spread) > planning._pass_key(req, copies)
    # Beyond ENOUGH_DISTINCT, more reached grasps win.
    four = plan_of([[0.0, 0.02, z] for z in (-0.015, -0.005, 0.005, 0.015)])
    assert distinct_reached(four.feasible) == 4 > planning.ENOUGH_DISTINCT
    assert planning._pass_key(req, spread) > planning._pass_key(req, four)


def test_fill_ins_are_probed_when_no_screened_candidate_is_reached(monkeypatch):
    # Seven distinct candidates: 0 screened, 1-6 fill-ins. Screened 0 fails: the
    # first PROBE_CANDIDATES fill-ins are verified, the rest only when one is reached.
    req, cands = _candidate_set(8)
    from handgrasp.selection import select_candidates

    chosen = tuple(
        select_candidates(cands.regions, 7, rng=np.random.default_rng(1), min_spacing=0.006)
    )
    assert len(chosen) == 7
    assert all(a is None for a in planning.duplicate_anchors([c.point for c in chosen]))
    cands = planning.CandidateSet(cands.regions, chosen, None, None, {id(chosen[0]): None}, 1)
    calls: list[int] = []
    reach: set[int] = set()

    def fake(job):
        calls.append(job[0])
        return job[0], planning._pack(_ik({"thumb": 0}, feasible=job[0] in reach))

    monkeypatch.setattr(planning, "_solve_job", fake)
    probe = planning.PROBE_CANDIDATES
    for reached, verified in (({6}, 1 + probe), ({2, 6}, 7), ({0, 6}, 7)):
        calls.clear()
        reach = reached
        _fours, results = planning.solve_candidates(req, cands, np.random.default_rng(0))
        assert calls == list(range(verified)) and sorted(results) == calls
    calls.clear()
    reach = {6}
    monkeypatch.setattr(planning, "PROBE_FILL_INS", False)
    planning.solve_candidates(req, cands, np.random.default_rng(0))
    assert calls == list(range(7))


def test_slide_fixed_point_gives_what_every_round_gives(monkeypatch):
    # SLIDE_FIXED_POINT ends the free sliding rounds at a configuration a round left
    # unchanged; the reference runs every round. Each slid placement must end in
    # exactly the same contacts, faces and configuration (or fail in both), and
    # the shortcut must have skipped some rounds (fewer pad fits).
    from handgrasp import hand_grasps

    poly = _poly("pentakis60", 2.5)
    real_slide, real_fit = hand_grasps._slide_to_surface, hand_grasps._pad_fit_points
    runs: dict[bool, tuple[list, list]] = {}
    for flag in (False, True):
        slid: list = []
        fits: list[int] = []

        def slide(*args, _slid=slid, **kw):
            out = real_slide(*args, **kw)
            _slid.append(out)
            return out

        def fit(*args, _fits=fits):
            _fits.append(1)
            return real_fit(*args)

        monkeypatch.setattr(hand_grasps, "SLIDE_FIXED_POINT", flag)
        # Every slide descends to its end (no precheck), so each one's outcome is compared.
        monkeypatch.setattr(hand_grasps, "SLIDE_PRECHECK", False)
        monkeypatch.setattr(hand_grasps, "SLIDE_SCREEN", False)
        monkeypatch.setattr(hand_grasps, "_slide_to_surface", slide)
        monkeypatch.setattr(hand_grasps, "_pad_fit_points", fit)
        hand_grasps.sample_hand_grasps(
            poly, MU, hand(), np.random.default_rng(0), count=50, refine=6
        )
        runs[flag] = (slid, fits)
    full, short = runs[False][0], runs[True][0]
    assert len(full) == len(short) == 6
    assert any(out is not None for out in full)
    for a, b in zip(full, short, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert len(runs[True][1]) < len(runs[False][1])


def _request(poly: Polyhedron, top: int = 32) -> planning.PlanRequest:
    return planning.validate_request(
        poly, hand(), MU, None, top=top, backend="pinocchio", workers=1, initial_tries=3,
        max_assignments=2, max_starts=4, hand_first=True, hold_initial=True,
        time_budget=None, progress=None, stage_progress=None,
    )  # fmt: skip


def test_tip_room_against_trimesh_closest_points():
    # The frame x1.5 (non-convex): random surface points, and contacts in its inner
    # corners. Oracle: trimesh's own closest point and containment of P + r n.
    import trimesh

    from handgrasp.ik.tolerances import IKTolerances

    poly = _poly("frame", 1.5)
    req = _request(poly)
    pts, tri = trimesh.sample.sample_surface(poly.mesh, 400, seed=5)
    nrm = poly.normals[poly.triangle_faces[np.asarray(tri)]]
    got = planning.tip_room(req, pts, nrm)
    r = hand().fingers[0].tip_radius
    tol = IKTolerances()
    centres = np.asarray(pts) + r * nrm
    _c, dist, _t = trimesh.proximity.closest_point(poly.mesh, centres)
    want = (dist >= r - tol.tip_m - tol.penetration_m) & ~poly.mesh.contains(centres)
    assert got.tolist() == want.tolist()
    assert 0 < int(got.sum()) < len(got)  # both kinds occur on this mesh


def test_pool_room_is_tip_room_of_each_triple():
    # One call for a pool gives, per triple, what tip_room of its own three contacts
    # gives (the held stage asks once per pool). Meshes where both answers occur
    # (frame x1.5, l_block x2.0) and one where every triple has room (box x1.5).
    seen: set[bool] = set()
    for name, scale in (("frame", 1.5), ("l_block", 2.0), ("box", 1.5)):
        poly = _poly(name, scale)
        req = _request(poly)
        pool = planning.initial_triples(req, np.random.default_rng(3))
        assert pool
        each = [bool(planning.tip_room(req, t.points, t.normals).all()) for t in pool]
        got = planning.pool_room(req, pool)
        assert got.shape == (len(pool),)
        assert got.tolist() == each
        assert got[1:].tolist() == planning.pool_room(req, pool[1:]).tolist()
        seen.update(each)
    assert seen == {True, False}
    assert planning.pool_room(req, []).shape == (0,)


def test_triples_without_tip_room_are_not_held(monkeypatch):
    # The frame x1.5: the held stage holds only the triples with room for every
    # fingertip; the others are counted and named in the note (TIP_ROOM).
    poly = _poly("frame", 1.5)
    req = _request(poly)
    state = planning.SearchState()
    planning._triples(req, state, np.random.default_rng(0))
    roomy = [bool(planning.tip_room(req, t.points, t.normals).all()) for t in state.triples]
    assert 0 < sum(roomy) < len(roomy)
    asked: list = []

    def no_hold(_req, triple, _gen, faces=None):
        asked.append(triple)
        return None

    monkeypatch.setattr(planning, "held_grasp", no_hold)
    planning._held_auto(req, state, np.random.default_rng(1))
    # The first pass's pool is state.triples (a wide-span pass samples its own).
    first = [i for i, t in enumerate(state.triples) if any(t is a for a in asked)]
    assert first == [i for i, ok in enumerate(roomy) if ok]
    assert all(planning.tip_room(req, t.points, t.normals).all() for t in asked)
    assert state.no_room >= roomy.count(False)
    assert state.hold_tried == len(asked) + state.no_room
    assert any("TIP_ROOM" in n and f"{state.no_room} of the" in n for n in state.notes)


def test_triples_without_tip_room_are_not_held_by_any_finger_pair():
    # The rule is a necessary test: on the frame x1.5, no finger pair holds a triple
    # it skips (every pair of TRIPLE_FINGER_PAIRS, 3 IK starts each).
    from handgrasp import hand_grasps as hg
    from handgrasp.ik.pinocchio_backend import GraspTargets, solve_pinocchio
    from handgrasp.ik.tolerances import IKTolerances
    from handgrasp.regions import initial_contacts

    poly = _poly("frame", 1.5)
    req = _request(poly)
    gen = np.random.default_rng(2)
    triples = planning.initial_triples(req, np.random.default_rng(0))
    skipped = [t for t in triples if not planning.tip_room(req, t.points, t.normals).all()]
    assert skipped
    for t in skipped[:3]:
        snapped = initial_contacts(poly, t)
        order = hg._thumb_first(snapped.normals)
        pts, nrm = snapped.points[order], snapped.normals[order]
        for a, b in hg.TRIPLE_FINGER_PAIRS:
            targets = GraspTargets.build(hand(), pts, nrm, MU, {"thumb": 0, a: 1, b: 2})
            res = solve_pinocchio(
                hand(), targets, obstacle=poly.mesh, tolerances=IKTolerances(), rng=gen,
                max_starts=3,
            )  # fmt: skip
            assert not res.feasible


@pytest.mark.parametrize(("more", "slides"), [(None, 20), (3, 8), (15, 20), (1, 3)])
def test_hand_first_stops_more_placements_after_its_last_find(monkeypatch, more, slides):
    # sample_hand_grasps with ``more``: once it has a grasp, it stops when the
    # ``more`` placements slid after its last find gave no other (HAND_FIRST_MORE);
    # None slides every placement (main's behaviour). The slides are scripted:
    # placements 2 and 5 give a grasp (on faces of their own), the others none. The
    # grasps found are the same either way (none comes after the stop).
    from handgrasp import hand_grasps

    calls: list[int] = []

    def slide(polyhedron, hand_, mu, rot, trans, joints, rounds, accept=None, screen=None):
        calls.append(1)
        if len(calls) not in (2, 5):
            return None
        pts = np.eye(4, 3) * 0.01 * len(calls)
        nrm = np.tile([0.0, 0.0, 1.0], (4, 1))
        faces = np.arange(4) + 10 * len(calls)
        if accept is not None and not accept(pts, nrm, faces):
            return None
        return pts, nrm, faces, np.zeros(23)

    def choose(polyhedron, mu, pts4, nrm4, faces4, trip_roles, spacing):
        return pts4, 0, np.full(3, 0.01 * len(calls)), tuple(int(f) for f in faces4[:3])

    monkeypatch.setattr(hand_grasps, "_slide_to_surface", slide)
    monkeypatch.setattr(hand_grasps, "_choose_triple", choose)
    found = hand_grasps.sample_hand_grasps(
        _poly("box", 1.5), MU, hand(), np.random.default_rng(0), count=3, refine=20, more=more
    )
    assert len(calls) == slides
    # Ordered by margin: the 5th placement's grasp (margin 0.05) before the 2nd's.
    assert [round(h.margin, 6) for h in found] == ([0.05, 0.02] if more != 1 else [0.02])
    with pytest.raises(InvalidArgumentError, match="more"):
        hand_grasps.sample_hand_grasps(_poly("box", 1.5), MU, hand(), more=0)


@pytest.mark.parametrize("more", [50, None])
def test_hand_first_stage_passes_hand_first_more_and_names_it(monkeypatch, more):
    # _hand_first hands HAND_FIRST_MORE to the search (None: every placement, main's
    # behaviour) and names the rule in its note when fewer than initial_tries were
    # found and none was reached; the search and the planning of its finds are stubs.
    from types import SimpleNamespace

    got: dict = {}
    find = SimpleNamespace(contacts=np.zeros((3, 3)), faces=(0, 1, 2))

    def search(*args, **kw):
        got.update(kw)
        return [find]

    monkeypatch.setattr(planning, "HAND_FIRST_MORE", more)
    monkeypatch.setattr(planning, "sample_hand_grasps", search)
    monkeypatch.setattr(planning, "_attempt", lambda *a, **k: SimpleNamespace(feasible=()))
    req = _request(_poly("box", 1.5))
    state = planning.SearchState()
    assert planning._hand_first(req, state, np.random.default_rng(0)) is None
    assert got["more"] == more and got["give_up"] == planning.HAND_FIRST_GIVE_UP
    (note,) = state.notes
    assert note.startswith("the hand-first search tried 1 initial grasps")
    assert ("HAND_FIRST_MORE" in note) == (more is not None)


@pytest.mark.parametrize("screened", [0, 43])
def test_hand_first_stage_names_the_slide_screen_when_it_skipped_placements(monkeypatch, screened):
    # When the search found fewer than initial_tries and SLIDE_SCREEN kept some placements
    # from being slid, the note says how many and names the rule (tally from a stub).
    def search(*args, tally=None, **kw):
        tally.update(tried=50, slid=50 - screened, screened=screened)
        return []

    monkeypatch.setattr(planning, "sample_hand_grasps", search)
    req = _request(_poly("box", 1.5))
    state = planning.SearchState()
    assert planning._hand_first(req, state, np.random.default_rng(0)) is None
    (note,) = state.notes
    assert note.startswith("the hand-first search found no four-finger configuration")
    assert ("SLIDE_SCREEN" in note) == bool(screened)
    assert ("43 of the 50 palm placements" in note) == bool(screened)


def _box_held_regions(seed: int = 0):
    """The box x1.5, a request on it, its first held grasp and that grasp's regions."""
    req = _request(_poly("box", 1.5))
    gen = np.random.default_rng(seed)
    held = next(
        h
        for t in planning.initial_triples(req, gen)
        if (h := planning.held_grasp(req, t, gen)) is not None
    )
    return req, held, planning.regions_of(req, held), gen


def test_near_contacts_only_against_points_drawn_in_the_regions():
    # near_contacts_only(regions, spacing) against brute force: points drawn in every
    # region (the selection's own sampler, many per region) and their distances to
    # the contacts. True must mean every drawn point is closer than spacing to a
    # contact; at the hand's spacing the box's regions have far points (False); at a
    # spacing past the box's diameter every region is near each contact (True); at the
    # largest vertex distance the test answers as the vertices do.
    from handgrasp.selection import select_candidates

    req, _held, regions, _gen = _box_held_regions()
    pts = np.array(
        [c.point for c in select_candidates(regions, 4000, rng=np.random.default_rng(3))]
    )
    contacts = regions.contacts.points
    least = np.linalg.norm(pts[:, None] - contacts[None], axis=2).min(axis=1)
    assert not planning.near_contacts_only(regions, req.spacing)
    assert (least >= req.spacing).any()
    diameter = planning.object_diameter(regions.polyhedron)
    assert planning.near_contacts_only(regions, diameter + 1e-3)
    for spacing in np.linspace(0.005, diameter, 25):
        if planning.near_contacts_only(regions, float(spacing)):
            assert (least < spacing).all(), spacing


@pytest.mark.parametrize("spacing", [None, 0.5])
def test_fill_candidates_same_with_and_without_the_near_contacts_test(monkeypatch, spacing):
    # NEAR_CONTACTS_TEST skips the fill-in draw only where it would keep nothing: the
    # candidate set is the same with the test off (main's behaviour). At the hand's
    # spacing the test does not apply (candidates are chosen); at 0.5 m every region
    # is near a contact and both give no candidate.
    req, held, regions, gen = _box_held_regions()
    if spacing is not None:
        req = replace(req, spacing=spacing)
    part = planning.screen_candidates(req, regions, held, gen)
    got = {}
    for flag in (False, True):
        monkeypatch.setattr(planning, "NEAR_CONTACTS_TEST", flag)
        got[flag] = planning.fill_candidates(req, part)
    a, b = got[False], got[True]
    assert [c.point.tolist() for c in a.chosen] == [c.point.tolist() for c in b.chosen]
    assert a.screened == b.screened and a.hint is b.hint
    assert bool(a.chosen) == (spacing is None)
