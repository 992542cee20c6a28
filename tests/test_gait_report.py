"""Tests of the gait HTML report: frames, tables, posed hands (against Pinocchio), Chromium.

The gait documents are built here from a real plan on the built-in box scaled
1.5x: the start is the top reachable grasp's three initial contacts (with the
free finger retracted), then the free finger is placed, then liftable fingers
are lifted and placed back in turn. The waypoints interpolate the moving
finger's joints linearly between a retracted posture and the IK solution.
"""

from __future__ import annotations

import functools
import json
import math
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from test_report import CHROMIUM, _chromium_flags, decode, figures, traces_with, without_plotlyjs

from handgrasp import force_closure, objects
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.gait_report import render_gait_html
from handgrasp.hands import load_hand
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import plan
from handgrasp.report import REPORT_MARKER

MU = 0.36
WAYPOINTS = 20


# --------------------------------------------------------------------------- #
# fixtures: a gait built from a real plan
# --------------------------------------------------------------------------- #


@functools.lru_cache(maxsize=1)
def hand():
    return load_hand("allegro_right")


@functools.lru_cache(maxsize=1)
def box15() -> Polyhedron:
    base = objects.get("box")
    return Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)


@functools.lru_cache(maxsize=1)
def _plan_json() -> str:
    result = plan(box15(), hand(), MU, top=2, rng=np.random.default_rng(0), workers=1)
    assert result.feasible, result.note
    doc = result.to_json()
    top = result.feasible[0]
    doc["top"] = top.to_json()
    doc["top"]["subset_margins"] = list(top.subset_margins)
    return json.dumps(doc)


def _retracted(joints: dict[str, float], finger: str) -> dict[str, float]:
    """The hand's "wide" posture for one finger, the others as given."""
    wide = hand().posture("wide")
    return {**joints, **{j: wide[j] for j in hand().finger(finger).joints}}


def _path(a: dict[str, float], b: dict[str, float], finger: str) -> list[dict[str, float]]:
    """Linear interpolation of the finger's joints from a to b, b included, a not."""
    names = hand().finger(finger).joints
    return [
        {j: (1 - t) * a[j] + t * b[j] for j in names}
        for t in np.linspace(0.0, 1.0, WAYPOINTS + 1)[1:]
    ]


def gait_doc(n_moves: int = 2) -> dict[str, Any]:
    """A gait document: place the free finger, then lift and place back liftable fingers."""
    doc = json.loads(_plan_json())
    top = doc["top"]
    finger_of = {k: role for role, k in top["assignment"].items()}
    faces = [c["face"] for c in doc["contacts"]] + [doc["candidates"][top["candidate"]]["face"]]
    full = dict(top["ik"]["joints"])
    points = np.array(top["contacts"])
    normals = np.array(top["normals"])

    def state(on: list[int]) -> dict[str, Any]:
        joints = full
        for k in range(4):
            if k not in on:
                joints = _retracted(joints, finger_of[k])
        if len(on) == 4:
            margin = min(top["subset_margins"][k] for k in top["lift"])
            lift = [finger_of[k] for k in top["lift"]]
        else:
            margin = force_closure(points[on], normals[on], MU).margin
            lift = []
        return {
            "contacts": [
                {
                    "finger": finger_of[k],
                    "point": points[k].tolist(),
                    "normal": normals[k].tolist(),
                    "face": faces[k],
                }
                for k in on
            ],
            "joints": joints,
            "margin_rad": margin,
            "lift": lift,
        }

    states = [state([0, 1, 2])]
    # the start's regions are the plan's, their lift sets as fingers
    states[0]["regions"] = [
        {**r, "lift": [finger_of[k] for k in r["lift"]]} for r in doc["regions"]
    ]
    moves = []
    sequence = [("place", 3)]
    for k in top["lift"]:
        sequence += [("lift", k), ("place", k)]
    assert len(sequence) >= n_moves
    on = [0, 1, 2]
    for action, k in sequence[:n_moves]:
        on = sorted([*on, k]) if action == "place" else [j for j in on if j != k]
        before, after = states[-1], state(on)
        states.append(after)
        moves.append(
            {
                "from": len(states) - 2,
                "to": len(states) - 1,
                "action": action,
                "finger": finger_of[k],
                "waypoints": _path(before["joints"], after["joints"], finger_of[k]),
                "min_distance_mm": 3.0 + len(moves),
            }
        )
    for n, s in enumerate(states):
        s["index"] = n
    return {
        "schema": "handgrasp.gait/1",
        "object": doc["object"],
        "mu": MU,
        "hand": doc["hand"],
        "palm_pose": top["ik"]["palm_pose"],
        "goal": {"kind": "cycle"},
        "reached": True,
        "note": "every finger was lifted once <and> placed back",
        "states": states,
        "moves": moves,
        "timings_s": {"total": 1.0},
    }


@functools.lru_cache(maxsize=1)
def gait_html() -> str:
    return render_gait_html(gait_doc(), box15(), hand=hand())


def gait_frames(page: str) -> dict[str, Any]:
    m = re.search(r'<script type="application/json" id="hg-gait-frames">(.*?)</script>', page, re.S)
    assert m is not None
    return json.loads(m.group(1))


@functools.lru_cache(maxsize=1)
def _pin_model() -> tuple[Any, Any]:
    model = pin.buildModelFromUrdf(str(hand().urdf))
    return model, model.createData()


def pin_tips(joints: dict[str, float], pose: dict[str, Any]) -> dict[str, np.ndarray]:
    """Fingertip frame origins in the object frame by Pinocchio forward kinematics."""
    model, data = _pin_model()
    q = pin.neutral(model)
    for name, value in joints.items():
        q[model.joints[model.getJointId(name)].idx_q] = value
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    w, x, y, z = pose["quaternion_wxyz"]
    palm = pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.array(pose["position"]))
    root = data.oMf[model.getFrameId(hand().root_link)]
    return {
        f.role: (palm * root.inverse() * data.oMf[model.getFrameId(f.tip_frame)]).translation
        for f in hand().fingers
    }


def _expected_sequence(doc: dict[str, Any]) -> list[tuple[int, int | None, int | None]]:
    """(state index, move, waypoint) of every frame, straight from the document."""
    out: list[tuple[int, int | None, int | None]] = [(doc["states"][0]["index"], None, None)]
    for m, move in enumerate(doc["moves"]):
        out += [(move["from"], m, k) for k in range(len(move["waypoints"]))]
        out.append((move["to"], None, None))
    return out


def _frame_joints(doc: dict[str, Any], frame: dict[str, Any]) -> dict[str, float]:
    state = next(s for s in doc["states"] if s["index"] == frame["state"])
    if frame["move"] is None:
        return state["joints"]
    return {**state["joints"], **doc["moves"][frame["move"]]["waypoints"][frame["waypoint"]]}


# --------------------------------------------------------------------------- #
# content
# --------------------------------------------------------------------------- #


def test_gait_report_is_self_contained_and_marked():
    page = gait_html()
    assert page.startswith("<!DOCTYPE html>")
    assert REPORT_MARKER in page[:200]
    for pattern in ('src="http', "src='http", "<link", "@import", "url(http", "<img"):
        assert pattern not in page, pattern
    own = without_plotlyjs(page)
    assert "http://" not in own and "https://" not in own
    assert "Plotly.newPlot" in page and page.count("plotly.js v") <= 2
    assert 'id="hg-gait-slider"' in page and 'id="hg-gait-play"' in page
    print(f"gait report, 2 moves x {WAYPOINTS} waypoints: {len(page.encode()) / 1e6:.2f} MB")


def test_frames_are_states_and_waypoints_in_order():
    doc = gait_doc()
    data = gait_frames(gait_html())
    n_waypoints = sum(len(m["waypoints"]) for m in doc["moves"])
    assert len(data["frames"]) == len(doc["states"]) + n_waypoints == 3 + 2 * WAYPOINTS
    got = [(f["state"], f["move"], f["waypoint"]) for f in data["frames"]]
    assert got == _expected_sequence(doc)
    assert data["frames"][0]["label"].startswith("state 0")
    assert "move 1: lift" in data["frames"][len(data["frames"]) - 2]["label"]
    fig = figures(gait_html())["hg-scene"]
    # the slider's frames restyle existing traces of the scene
    n_traces = len(fig["data"])
    assert all(0 <= t < n_traces for t in [*data["parts"], *data["traces"].values()])
    assert [fig["data"][t]["meta"]["handgrasp"] for t in data["parts"]] == ["hand-mesh"] * 5


def test_tables_list_moves_and_states():
    doc = gait_doc()
    page = gait_html()
    moves = re.findall(r'<tr data-move="(\d+)">(.*?)</tr>', page, re.S)
    assert [int(m) for m, _ in moves] == list(range(len(doc["moves"])))
    for (_, row), move in zip(moves, doc["moves"], strict=True):
        cells = [re.sub(r"<[^>]+>", "", c) for c in re.findall(r"<td[^>]*>(.*?)</td>", row)]
        margin = math.degrees(doc["states"][move["to"]]["margin_rad"])
        assert cells == [
            cells[0],
            move["action"],
            move["finger"],
            f"{move['from']} → {move['to']}",
            str(WAYPOINTS),
            f"{move['min_distance_mm']:.1f}",
            f"{margin:.1f}",
        ]
    states = re.findall(r'<tr data-state="(\d+)">(.*?)</tr>', page, re.S)
    assert len(states) == len(doc["states"])
    for (_, row), state in zip(states, doc["states"], strict=True):
        for c in state["contacts"]:
            assert f"{c['finger']} on face {c['face']}" in row
        assert f"{math.degrees(state['margin_rad']):.1f}" in row
    # the four-finger state lists its liftable fingers
    assert ", ".join(doc["states"][1]["lift"][:1]) in states[1][1]


def test_goal_reached_and_note_at_the_top():
    page = gait_html()
    outcome = re.search(
        r'<div class="gait-outcome (\S+)" id="gait-outcome">(.*?)</div>', page, re.S
    )
    assert outcome is not None
    assert outcome.group(1) == "reached"
    assert "cycle" in outcome.group(2) and ">reached<" in outcome.group(2)
    assert "lifted once &lt;and&gt; placed back" in outcome.group(2)  # escaped
    assert page.index('id="gait-outcome"') < page.index('id="hg-scene"')
    assert "Time: total 1.00 s." in outcome.group(2)
    doc = gait_doc(1)
    doc.update(reached=False, goal={"kind": "free-face", "face": 3}, note="no path")
    page = render_gait_html(doc, box15())  # the hand loaded by the name in the document
    assert 'class="gait-outcome not-reached"' in page
    assert "free-face (face 3)" in page and ">not reached<" in page and "no path" in page
    assert len(traces_with(figures(page)["hg-scene"], "hand-mesh")) == 5


def test_posed_hand_tips_match_pinocchio_forward_kinematics():
    doc = gait_doc()
    page = gait_html()
    data = gait_frames(page)
    fig = figures(page)["hg-scene"]
    # the figure as drawn before any slider step: frame 0
    (tips,) = traces_with(fig, "tip-centres")
    shown = np.c_[decode(tips["x"]), decode(tips["y"]), decode(tips["z"])]
    expected = pin_tips(doc["states"][0]["joints"], doc["palm_pose"])
    for role, p in zip(tips["meta"]["roles"], shown, strict=True):
        np.testing.assert_allclose(p, expected[role], atol=1e-6)
    # every frame's tips, waypoints included (the from-state with the waypoint's joints)
    for frame in data["frames"]:
        upd = frame["update"]["tips"]
        got = np.c_[upd["x"], upd["y"], upd["z"]]
        want = pin_tips(_frame_joints(doc, frame), doc["palm_pose"])
        np.testing.assert_allclose(got, [want[r] for r in tips["meta"]["roles"]], atol=2e-6)
    # in the four-finger state the tips sit on the contacts, one tip radius off the face
    four = next(f for f in data["frames"] if f["move"] is None and f["state"] == 1)
    upd = four["update"]["tips"]
    got = dict(zip(tips["meta"]["roles"], np.c_[upd["x"], upd["y"], upd["z"]], strict=True))
    for c in doc["states"][1]["contacts"]:
        target = np.add(c["point"], hand().tip_radius * np.asarray(c["normal"]))
        assert np.linalg.norm(got[c["finger"]] - target) < 1.5e-3


def test_finger_meshes_move_with_their_finger_only():
    doc = gait_doc()
    page = gait_html()
    data = gait_frames(page)
    fig = figures(page)["hg-scene"]
    parts = [fig["data"][t]["meta"]["part"] for t in data["parts"]]
    assert parts == ["palm", *(f.role for f in hand().fingers)]
    # the palm never moves; a finger has one posture per distinct value of its joints
    for k, part in enumerate(parts):
        names = hand().finger(part).joints if part != "palm" else ()
        distinct = {
            tuple(round(_frame_joints(doc, f)[j], 9) for j in names) for f in data["frames"]
        }
        assert len(data["postures"][k]) == len(distinct), part
        assert len({f["posture"][k] for f in data["frames"]}) == len(distinct)
    # each finger's mesh at each frame wraps its own fingertip (Pinocchio), not another's
    radius = hand().tip_radius
    for frame in data["frames"][::7]:
        tips = pin_tips(_frame_joints(doc, frame), doc["palm_pose"])
        for k, part in enumerate(parts[1:], start=1):
            p = data["postures"][k][frame["posture"][k]]
            v = np.c_[decode(p["x"]), decode(p["y"]), decode(p["z"])]
            near = np.linalg.norm(v - tips[part], axis=1).min()
            assert near < radius + 1.5e-3, (part, near)
            for other in parts[1:]:
                if other != part:
                    assert np.linalg.norm(v - tips[other], axis=1).min() > 0.5 * radius


def test_regions_shown_with_their_state_only():
    doc = gait_doc()
    page = gait_html()
    data = gait_frames(page)
    fig = figures(page)["hg-scene"]
    regions = traces_with(fig, "regions")
    assert regions and {t["meta"]["state"] for t in regions} == {0}
    assert [fig["data"][t]["meta"]["state"] for t in data["regions"]] == [0] * len(regions)
    for frame in data["frames"]:
        assert frame["regions"] == [frame["state"] == 0] * len(regions)
    # the drawn area is the union of the start's regions (they overlap on a face)
    import trimesh

    area = 0.0
    for t in regions:
        v = np.c_[decode(t["x"]), decode(t["y"]), decode(t["z"])]
        tri = np.c_[decode(t["i"]), decode(t["j"]), decode(t["k"])].astype(int)
        area += trimesh.triangles.area(v[tri]).sum()
    listed = [r["area"] for r in doc["states"][0]["regions"]]
    assert max(listed) < area <= sum(listed) * (1 + 1e-9)
    # legend: the free finger and the fingers it lets lift, by name
    free = doc["moves"][0]["finger"]
    assert all(f"{free} here, lift " in t["name"] for t in regions)
    fingers = {c["finger"] for c in doc["states"][0]["contacts"]}
    for t in regions:
        lifted = t["name"].split("lift ", 1)[1].split(" (")[0].split(", ")
        assert set(lifted) <= fingers


def test_waypoint_frames_show_the_moving_finger_contact():
    doc = gait_doc()
    data = gait_frames(gait_html())
    place = next(f for f in data["frames"] if f["move"] == 0)
    lift = next(f for f in data["frames"] if f["move"] == 1)
    finger0, finger1 = doc["moves"][0]["finger"], doc["moves"][1]["finger"]
    assert place["update"]["moving"]["text"] == [f"{finger0} (placed here)"]
    assert lift["update"]["moving"]["text"] == [f"{finger1} (lifted from here)"]
    assert finger1 not in lift["update"]["labels"]["text"]
    assert len(lift["update"]["labels"]["text"]) == 3
    state = next(f for f in data["frames"] if f["move"] is None and f["state"] == 1)
    assert sorted(state["update"]["labels"]["text"]) == sorted(
        c["finger"] for c in doc["states"][1]["contacts"]
    )
    assert state["update"]["moving"]["text"] == []


def test_bad_documents_rejected():
    good = gait_doc(1)
    with pytest.raises(InvalidArgumentError, match=r"handgrasp\.gait/1"):
        render_gait_html({**good, "schema": "handgrasp.plan/1"}, box15(), hand=hand())
    with pytest.raises(InvalidArgumentError, match="schema"):
        render_gait_html([], box15(), hand=hand())  # type: ignore[arg-type]
    no_states = {k: v for k, v in good.items() if k != "states"}
    with pytest.raises(InvalidArgumentError, match="states"):
        render_gait_html(no_states, box15(), hand=hand())
    # A gait that never started: a page with its note, no 3-D view; moves without states fail.
    never = {**good, "states": [], "moves": [], "reached": False, "note": "no held start <x>"}
    page = render_gait_html(never, box15(), hand=hand())
    assert 'id="no-states"' in page and "no held start &lt;x&gt;" in page
    assert "3-D view" not in page
    with pytest.raises(InvalidArgumentError, match="moves"):
        render_gait_html({**never, "moves": good["moves"]}, box15(), hand=hand())

    def broken(edit: Any) -> dict[str, Any]:
        doc = json.loads(json.dumps(good))
        edit(doc)
        return doc

    cases = [
        (
            lambda d: d["states"][1]["contacts"][0].update(face=99),
            r"states\[1\]\.contacts\[0\]\.face",
        ),
        (lambda d: d["states"][0]["contacts"][1].update(finger="pinky"), r"finger.*thumb, index"),
        (lambda d: d["states"][0]["contacts"][1].update(point=[0, 1]), r"contacts\[1\]\.point"),
        (lambda d: d["states"][0]["joints"].update({"joint_99": 0.1}), r"joint_99"),
        (lambda d: d["states"][0]["joints"].update({"joint_1.0": "x"}), r"finite angle"),
        (lambda d: d["moves"][0].update({"from": 7}), r"moves\[0\]\.from"),
        (lambda d: d["moves"][0].update(action="jump"), r"moves\[0\]\.action"),
        (lambda d: d["moves"][0].update(finger="thumb"), r"moves\[0\]"),
        (lambda d: d["moves"][0]["waypoints"][3].update({"joint_x": 0.0}), r"waypoints\[3\]"),
        (
            lambda d: d["states"][0]["regions"][0].update(face=-1),
            r"states\[0\]\.regions\[0\]\.face",
        ),
        (
            lambda d: d.update(palm_pose={"position": [0, 0], "quaternion_wxyz": [1, 0, 0, 0]}),
            "palm_pose",
        ),
        (lambda d: d.update(palm_pose=None), "palm_pose"),
    ]
    for edit, match in cases:
        with pytest.raises(InvalidArgumentError, match=match):
            render_gait_html(broken(edit), box15(), hand=hand())
    # a second move that does not start where the first ended
    doc = gait_doc(2)
    doc["moves"][1]["from"] = 0
    with pytest.raises(InvalidArgumentError, match=r"moves\[1\]\.from.*expected 1"):
        render_gait_html(doc, box15(), hand=hand())


def test_unknown_hand_gives_notice_and_still_steps_through_frames():
    doc = gait_doc()
    doc["hand"]["name"] = "no_such_hand"
    page = render_gait_html(doc, box15())
    assert "The hand meshes are not shown" in page
    assert not traces_with(figures(page)["hg-scene"], "hand-mesh")
    data = gait_frames(page)
    assert data["parts"] == [] and len(data["frames"]) == 3 + 2 * WAYPOINTS


def test_a_long_gait_stays_small():
    """Seven moves of 20 waypoints each: every finger posture is embedded once."""
    doc = gait_doc(7)
    assert len(doc["moves"]) == 7
    page = render_gait_html(doc, box15(), hand=hand())
    size_mb = len(page.encode()) / 1e6
    data = gait_frames(page)
    assert len(data["frames"]) == 8 + 7 * WAYPOINTS
    print(f"gait report, 7 moves x {WAYPOINTS} waypoints: {size_mb:.2f} MB")
    assert size_mb < 15.0


# --------------------------------------------------------------------------- #
# headless Chromium
# --------------------------------------------------------------------------- #


def _chromium_dom(tmp_path: Path, url: str) -> str:
    """The DOM after the page's scripts ran (15 s of virtual time); fails on a JS error."""
    run = subprocess.run(
        [
            CHROMIUM,
            *_chromium_flags(tmp_path / "profile"),
            "--enable-logging=stderr",
            "--v=0",
            "--dump-dom",
            url,
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    dom = run.stdout
    assert 'data-figures-rendered="1"' in dom, dom[-2000:]
    assert 'data-gait-ready="1"' in dom
    console = [line for line in run.stderr.splitlines() if "CONSOLE" in line]
    assert not [line for line in console if "Uncaught" in line or "Error" in line], console
    return dom


@pytest.mark.slow
def test_gait_report_steps_in_headless_chromium(tmp_path):
    if shutil.which(CHROMIUM) is None:
        pytest.skip("chromium not installed: apt-get install chromium")
    report = tmp_path / "gait.html"
    report.write_text(gait_html(), encoding="utf-8")
    target = 2 + WAYPOINTS  # a waypoint frame of the second move
    dom = _chromium_dom(tmp_path, report.resolve().as_uri() + f"#frame={target}")
    scene = dom[dom.index('id="hg-scene"') :][:600]
    assert f'data-frame="{target}"' in scene  # the slider step went through Plotly.react
    assert re.search(r'<input type="range" id="hg-gait-slider"[^>]*max="42"', dom)
    label = re.search(r'<span id="hg-gait-label">(.*?)</span>', dom)
    assert label is not None and label.group(1).startswith("move 1: lift")
    assert re.search(r'<tr data-move="1" class="current">', dom)
    assert "WebGL is not supported" not in re.sub(r"<script.*?</script>", "", dom, flags=re.S)


@pytest.mark.slow
def test_gait_report_plays_to_the_end_in_headless_chromium(tmp_path):
    if shutil.which(CHROMIUM) is None:
        pytest.skip("chromium not installed: apt-get install chromium")
    # one move of 4 waypoints: 6 frames, each redrawn by software WebGL
    doc = gait_doc(1)
    doc["moves"][0]["waypoints"] = doc["moves"][0]["waypoints"][4::5]
    report = tmp_path / "gait.html"
    report.write_text(render_gait_html(doc, box15(), hand=hand()), encoding="utf-8")
    dom = _chromium_dom(tmp_path, report.resolve().as_uri() + "#play")
    assert 'data-frame="5"' in dom[dom.index('id="hg-scene"') :][:600]
    assert re.search(r'<button type="button" id="hg-gait-play">▶ play</button>', dom)
    label = re.search(r'<span id="hg-gait-label">(.*?)</span>', dom)
    assert label is not None and label.group(1).startswith("state 1:")
    assert re.search(r'<tr data-state="1" class="current">', dom)
