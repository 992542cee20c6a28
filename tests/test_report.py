"""Tests of the HTML report: content, self-containment, posed hands, headless Chromium.

The plan and regions documents are synthetic (hand-made regions and
candidates on the built-in box scaled 2x, so that the Allegro hand can reach
some grasps) but their ranking entries carry real IK solutions.
"""

from __future__ import annotations

import base64
import functools
import json
import math
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
import yourdfpy

from handgrasp import objects
from handgrasp._report_assets import HAND_MESH_CELL_M, cluster_decimate, pose_hand
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.hands import load_hand
from handgrasp.ik import solve_grasp_ik_all
from handgrasp.polyhedron import Polyhedron
from handgrasp.report import REPORT_MARKER, render_plan_html, render_regions_html

MU = 0.5
CHROMIUM = "/usr/bin/chromium"


# --------------------------------------------------------------------------- #
# fixtures: a plan on the 2x box with real IK results
# --------------------------------------------------------------------------- #


@functools.lru_cache(maxsize=1)
def box2() -> Polyhedron:
    return Polyhedron.from_trimesh(objects.get("box").mesh.copy().apply_scale(2.0))


@functools.lru_cache(maxsize=1)
def hand():
    return load_hand("allegro_right")


def _face_with_normal(poly: Polyhedron, normal: list[float]) -> int:
    for f in poly.faces:
        if np.allclose(f.normal, normal, atol=1e-9):
            return f.index
    raise AssertionError(normal)


def _rect(face: Any, u0: float, u1: float, v0: float, v1: float) -> list[list[float]]:
    uv = [[u0, v0], [u1, v0], [u1, v1], [u0, v1]]
    return face.from_plane(uv).tolist()


def _regions_doc() -> dict[str, Any]:
    """A regions document: three initial contacts, three regions, four candidates."""
    poly = box2()
    fy_minus = _face_with_normal(poly, [0, -1, 0])
    fy_plus = _face_with_normal(poly, [0, 1, 0])
    fz_plus = _face_with_normal(poly, [0, 0, 1])
    contacts = [
        {"point": [0.0, -0.06, 0.0], "face": fy_minus, "normal": [0.0, -1.0, 0.0]},
        {"point": [0.04, 0.06, 0.0], "face": fy_plus, "normal": [0.0, 1.0, 0.0]},
        {"point": [-0.04, 0.06, 0.0], "face": fy_plus, "normal": [0.0, 1.0, 0.0]},
    ]
    fp = poly.faces[fy_plus]
    fz = poly.faces[fz_plus]
    # the +y region: a square ring around the face centre (a region with a hole)
    centre = fp.to_plane([[0.0, 0.06, 0.0]])[0]
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    outer = (centre + square * [0.025, 0.03]).tolist()
    inner = (centre + square * 0.005).tolist()
    cz = fz.to_plane([[0.0, 0.0, 0.05]])[0]
    regions = [
        {
            "face": fy_plus,
            "lift": [0, 1, 2],
            "source": "paper",
            "case": "3.1",
            "polygons": [
                {
                    "exterior": fp.from_plane(outer).tolist(),
                    "holes": [fp.from_plane(inner).tolist()],
                }
            ],
            "area": 0.05 * 0.06 - 0.01 * 0.01,
        },
        {
            "face": fz_plus,
            "lift": [1, 2],
            "source": "completion",
            "case": None,
            "polygons": [
                {
                    "exterior": _rect(fz, cz[0] - 0.03, cz[0] + 0.03, cz[1] - 0.02, cz[1] + 0.02),
                    "holes": [],
                }
            ],
            "area": 0.06 * 0.04,
        },
        {
            "face": fz_plus,
            "lift": [0],
            "source": "paper",
            "case": "3.4",
            "polygons": [
                {
                    "exterior": _rect(fz, cz[0] + 0.04, cz[0] + 0.07, cz[1] - 0.04, cz[1] + 0.04),
                    "holes": [],
                }
            ],
            "area": 0.03 * 0.08,
        },
    ]
    candidates = [
        {"point": [0.0, 0.06, 0.0], "face": fy_plus, "lift": [0, 1, 2], "score": 0.91},
        {"point": [0.0, 0.06, 0.02], "face": fy_plus, "lift": [0, 1, 2], "score": 0.74},
        {"point": [0.0, 0.06, -0.02], "face": fy_plus, "lift": [0, 1, 2], "score": 0.62},
        {"point": [0.0, 0.0, 0.05], "face": fz_plus, "lift": [1, 2], "score": 0.40},
    ]
    return {
        "schema": "handgrasp.regions/1",
        "object": {"source": "builtin:box", "scale": 2.0, "n_faces": poly.n_faces},
        "mu": MU,
        "contacts": contacts,
        "regions": regions,
        "candidates": candidates,
    }


@functools.lru_cache(maxsize=1)
def _plan_json() -> str:
    doc = _regions_doc()
    poly = box2()
    initial = np.array([c["point"] for c in doc["contacts"]])
    initial_n = np.array([c["normal"] for c in doc["contacts"]])
    entries = []
    for k, cand in enumerate(doc["candidates"]):
        p = np.vstack([initial, cand["point"]])
        n = np.vstack([initial_n, poly.faces[cand["face"]].normal])
        results = solve_grasp_ik_all(
            hand(),
            p,
            n,
            MU,
            obstacle=poly.mesh,
            max_assignments=2,
            max_starts=3,
            rng=np.random.default_rng(k),
        )
        for res in results:
            entry = res.to_json()
            entry.update(
                candidate=k,
                contacts=p.tolist(),
                normals=n.tolist(),
                lift=[*cand["lift"], 3],
                quality={"min_margin": 0.01 * (k + 1), "selection_score": cand["score"]},
            )
            entries.append(entry)
    entries.sort(key=lambda e: (not e["feasible"], e["candidate"]))
    for rank, e in enumerate(entries, start=1):
        e["rank"] = rank
    doc.update(
        schema="handgrasp.plan/1",
        hand={"name": "allegro_right", "urdf": str(hand().urdf), "tip_radius": 0.012},
        ranking=entries,
    )
    return json.dumps(doc)


def plan_doc() -> dict[str, Any]:
    return json.loads(_plan_json())


@functools.lru_cache(maxsize=1)
def plan_html() -> str:
    return render_plan_html(plan_doc(), box2())


# --------------------------------------------------------------------------- #
# reading figures back out of the HTML
# --------------------------------------------------------------------------- #


_FIGURE_RE = re.compile(
    r'<script type="application/json" class="hg-figure" data-target="([^"]+)">(.*?)</script>',
    re.S,
)


def figures(page: str) -> dict[str, dict[str, Any]]:
    return {m.group(1): json.loads(m.group(2)) for m in _FIGURE_RE.finditer(page)}


def decode(value: Any) -> np.ndarray:
    """A plotly data array: a plain list or a typed array ``{"dtype", "bdata"}``."""
    if isinstance(value, dict):
        raw = base64.b64decode(value["bdata"])
        return np.frombuffer(raw, dtype=np.dtype(value["dtype"]))
    return np.asarray(value, dtype=float)


def traces_with(fig: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    return [t for t in fig["data"] if (t.get("meta") or {}).get("handgrasp") == kind]


def without_plotlyjs(page: str) -> str:
    head, _, rest = page.partition('<script type="text/javascript">')
    _, _, tail = rest.partition("</script>")
    return head + tail


# --------------------------------------------------------------------------- #
# content
# --------------------------------------------------------------------------- #


def test_plan_report_is_self_contained_and_marked():
    page = plan_html()
    assert page.startswith("<!DOCTYPE html>")
    assert REPORT_MARKER in page[:200]
    # nothing is loaded from the network, anywhere in the page (plotly.js included)
    for pattern in ('src="http', "src='http", "<link", "@import", "url(http", "<img"):
        assert pattern not in page, pattern
    # and the page's own markup has no links out either
    own = without_plotlyjs(page)
    assert "http://" not in own and "https://" not in own
    assert "Plotly.newPlot" in page  # plotly.js inlined
    assert page.count("plotly.js v") <= 2  # inlined once
    size_mb = len(page.encode()) / 1e6
    print(f"plan report: {size_mb:.2f} MB")
    assert size_mb < 8.0


def test_plan_report_table_legend_and_plots():
    doc = plan_doc()
    page = plan_html()
    ranks = re.findall(r'<tr class="(feasible|infeasible)" data-rank="(\d+)">', page)
    assert [int(r) for _, r in ranks] == [e["rank"] for e in doc["ranking"]]
    assert [c == "feasible" for c, _ in ranks] == [e["feasible"] for e in doc["ranking"]]
    assert any(e["feasible"] for e in doc["ranking"])
    assert not all(e["feasible"] for e in doc["ranking"])
    # the legend names every lift set
    legend = re.search(r'<p id="lift-legend">(.*?)</p>', page, re.S)
    assert legend is not None
    for text in ("lift P1, P2, P3 (29.00 cm²)", "lift P2, P3 (24.00 cm²)", "lift P1 (24.00 cm²)"):
        assert text in legend.group(1)
    figs = figures(page)
    assert set(figs) == {"hg-scene", "hg-score-plot", "hg-pad-plot"}
    names = [t.get("name", "") for t in figs["hg-scene"]["data"]]
    assert "P4 here: lift P1, P2, P3" in names
    assert any(n.startswith("P4 candidates") for n in names)
    # one hand per top grasp with an IK pose, the first one visible, a drop-down to choose
    hands = traces_with(figs["hg-scene"], "hand-mesh")
    assert len(hands) == min(5, len(doc["ranking"]))
    assert [t.get("visible", True) for t in hands] == [True] + [False] * (len(hands) - 1)
    buttons = figs["hg-scene"]["layout"]["updatemenus"][0]["buttons"]
    assert len(buttons) == len(hands) + 1
    # the cone half-angle line of the pad-angle plot
    alpha = math.degrees(math.atan(MU))
    shapes = figs["hg-pad-plot"]["layout"]["shapes"]
    assert any(abs(s.get("y0", 0) - alpha) < 1e-9 for s in shapes)
    # the table shows reasons of infeasible grasps
    reason = next(e["reasons"][0] for e in doc["ranking"] if not e["feasible"])
    assert reason.split(":")[0] in page


def test_region_polygons_triangulated_on_their_faces():
    """The region meshes cover the region area, with the hole left out, just off the face."""
    doc = plan_doc()
    fig = figures(plan_html())["hg-scene"]
    trace = next(t for t in fig["data"] if t.get("name") == "P4 here: lift P1, P2, P3")
    v = np.c_[decode(trace["x"]), decode(trace["y"]), decode(trace["z"])]
    tri = np.c_[decode(trace["i"]), decode(trace["j"]), decode(trace["k"])].astype(int)
    area = trimesh.triangles.area(v[tri]).sum()
    assert area == pytest.approx(doc["regions"][0]["area"], rel=1e-9)
    off = v[:, 1] - 0.06
    assert np.all(off > 0) and np.all(off < 1e-3)  # lifted a hair along +y
    centroids = v[tri].mean(axis=1)
    assert not np.any((np.abs(centroids[:, 0]) < 0.005) & (np.abs(centroids[:, 2]) < 0.005))


def _urdf_with_meshes(h: Any) -> yourdfpy.URDF:
    def handler(fname: str) -> str:
        rest = fname.removeprefix("package://")
        return str(h.package_dirs[0] / rest)

    return yourdfpy.URDF.load(
        str(h.urdf), filename_handler=handler, build_collision_scene_graph=False
    )


def _region_areas(page: str) -> dict[tuple[int, ...], float]:
    """Area [m^2] of the drawn region triangles of a report page, per lift set."""
    areas = {}
    for t in figures(page)["hg-scene"]["data"]:
        if (t.get("meta") or {}).get("handgrasp") == "regions":
            v = np.c_[decode(t["x"]), decode(t["y"]), decode(t["z"])]
            tri = np.c_[decode(t["i"]), decode(t["j"]), decode(t["k"])].astype(int)
            areas[tuple(t["meta"]["lift"])] = trimesh.triangles.area(v[tri]).sum()
    return areas


def test_overlapping_regions_coloured_by_union_of_lift_sets():
    doc = _regions_doc()
    fz = box2().faces[doc["regions"][1]["face"]]
    cz = fz.to_plane([[0.0, 0.0, 0.05]])[0]
    # a second region over the right half of the [P2, P3] one, lifting P1 only
    doc["regions"][2]["polygons"][0]["exterior"] = _rect(
        fz, cz[0], cz[0] + 0.05, cz[1] - 0.02, cz[1] + 0.02
    )
    areas = _region_areas(render_regions_html(doc, box2()))
    assert areas[(0, 1, 2)] == pytest.approx(0.05 * 0.06 - 1e-4 + 0.03 * 0.04, rel=1e-9)
    assert areas[(1, 2)] == pytest.approx(0.03 * 0.04, rel=1e-9)
    assert areas[(0,)] == pytest.approx(0.02 * 0.04, rel=1e-9)


def test_a_region_with_a_zero_width_spike_is_drawn_and_an_empty_one_skipped():
    # A region polygon can come back from its 3-D JSON form with an edge that runs out
    # and back (a zero-width spike): make_valid then nests the area in a collection.
    # The view keeps that area; a region with nothing left draws nothing (and GEOS's
    # overlay, which fails on an empty operand, never sees it).
    doc = _regions_doc()
    fz = box2().faces[doc["regions"][1]["face"]]
    c = fz.to_plane([[0.0, 0.0, 0.05]])[0]
    # A spike out to (-1, 0) and back, then a bow tie of two triangles (area 1/4 each), in cm.
    ring = [[0, 0], [-1, 0], [0, 0], [1, 1], [1, 0], [0, 1]]
    spiked = fz.from_plane(0.01 * np.asarray(ring, dtype=float) + c).tolist()
    doc["regions"][1]["polygons"] = [{"exterior": spiked, "holes": []}]
    doc["regions"][2]["face"] = doc["regions"][1]["face"]
    doc["regions"][2]["polygons"] = [{"exterior": spiked[:2], "holes": []}]  # no area left
    areas = _region_areas(render_regions_html(doc, box2()))
    lift = tuple(doc["regions"][1]["lift"])
    assert areas[lift] == pytest.approx(0.5 * 0.01**2, rel=1e-9)  # both triangles


def test_posed_hand_matches_yourdfpy_forward_kinematics():
    doc = plan_doc()
    fig = figures(plan_html())["hg-scene"]
    h = hand()
    robot = _urdf_with_meshes(h)
    meshes = traces_with(fig, "hand-mesh")
    tips = traces_with(fig, "tip-centres")
    assert len(meshes) == len(tips) >= 2
    boxes = []
    for mesh_trace, tip_trace in zip(meshes, tips, strict=True):
        entry = next(e for e in doc["ranking"] if e["rank"] == mesh_trace["meta"]["rank"])
        pose = entry["ik"]["palm_pose"]
        palm = trimesh.transformations.quaternion_matrix(pose["quaternion_wxyz"])
        palm[:3, 3] = pose["position"]
        robot.update_cfg(entry["ik"]["joints"])
        # fingertip sphere centres: exact
        shown = np.c_[decode(tip_trace["x"]), decode(tip_trace["y"]), decode(tip_trace["z"])]
        for role, p in zip(tip_trace["meta"]["roles"], shown, strict=True):
            tip = h.finger(role).tip_frame
            expected = (palm @ robot.get_transform(frame_to=tip, frame_from=robot.base_link))[:3, 3]
            np.testing.assert_allclose(p, expected, atol=1e-9)
        # fingertip positions agree with the IK's own targets for a reachable grasp
        if entry["feasible"]:
            for role, k in entry["assignment"].items():
                target = np.add(
                    entry["contacts"][k], h.tip_radius * np.asarray(entry["normals"][k])
                )
                p = shown[tip_trace["meta"]["roles"].index(role)]
                assert np.linalg.norm(p - target) < 1.5e-3
        # the whole mesh: bounding box of the full-resolution yourdfpy scene
        full = robot.scene.to_mesh()
        full.apply_transform(palm)
        v = np.c_[decode(mesh_trace["x"]), decode(mesh_trace["y"]), decode(mesh_trace["z"])]
        tol = math.sqrt(3.0) * HAND_MESH_CELL_M + 1e-6  # vertex clustering + float32
        np.testing.assert_allclose(v.min(axis=0), full.bounds[0], atol=tol)
        np.testing.assert_allclose(v.max(axis=0), full.bounds[1], atol=tol)
        boxes.append(full.bounds)
    # the check can fail: two different grasps give different hand boxes
    assert np.abs(boxes[0] - boxes[1]).max() > 5 * tol or len(boxes) < 2


def test_zero_feasible_grasps_says_so():
    doc = plan_doc()
    doc["ranking"] = [e for e in doc["ranking"] if not e["feasible"]]
    for rank, e in enumerate(doc["ranking"], start=1):
        e["rank"] = rank
    page = render_plan_html(doc, box2(), hand=hand(), top_hands=2)
    assert 'id="no-feasible"' in page
    assert "No grasp is reachable" in page
    assert page.count('<tr class="infeasible"') == len(doc["ranking"])
    assert len(traces_with(figures(page)["hg-scene"], "hand-mesh")) == 2


def test_zero_regions_says_so():
    doc = plan_doc()
    doc.update(regions=[], candidates=[], ranking=[])
    page = render_plan_html(doc, box2())
    assert REPORT_MARKER in page
    assert 'id="no-regions"' in page and 'id="no-ranking"' in page
    assert 'id="ranking-table"' not in page and 'id="lift-legend"' not in page
    figs = figures(page)
    assert set(figs) == {"hg-scene"}  # object and initial contacts still drawn
    regions_doc = _regions_doc()
    regions_doc.update(regions=[], candidates=[])
    page = render_regions_html(regions_doc, box2())
    assert 'id="no-regions"' in page and 'id="regions-table"' not in page


def test_regions_report():
    doc = _regions_doc()
    page = render_regions_html(doc, box2(), title="Regions <of> the box")
    assert REPORT_MARKER in page[:200]
    assert "<title>Regions &lt;of&gt; the box</title>" in page
    assert page.count("<tr><td") == len(doc["regions"]) + len(doc["candidates"])
    assert 'id="lift-legend"' in page
    assert 'id="ranking-table"' not in page
    fig = figures(page)["hg-scene"]
    assert not traces_with(fig, "hand-mesh")


def test_text_from_input_is_escaped():
    doc = plan_doc()
    doc["object"]["source"] = "<script>alert(1)</script>"
    doc["ranking"][0]["reasons"] = ["<b>bold</b>"]
    page = render_plan_html(doc, box2(), top_hands=0)
    assert "<script>alert(1)" not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "<b>bold</b>" not in without_plotlyjs(page).split("hg-figure")[0]


def test_bad_input_rejected():
    with pytest.raises(InvalidArgumentError, match=r"handgrasp\.plan/1"):
        render_plan_html(_regions_doc(), box2())
    with pytest.raises(InvalidArgumentError, match="schema"):
        render_regions_html({"regions": []}, box2())
    with pytest.raises(InvalidArgumentError, match="top_hands"):
        render_plan_html(plan_doc(), box2(), top_hands=-1)
    doc = _regions_doc()
    doc["regions"][1]["face"] = 99
    with pytest.raises(InvalidArgumentError, match=r"regions\[1\]\.face"):
        render_regions_html(doc, box2())


def test_self_intersecting_region_polygon_still_drawn():
    doc = _regions_doc()
    ring = doc["regions"][1]["polygons"][0]["exterior"]
    ring[1], ring[2] = ring[2], ring[1]  # a bow tie
    page = render_regions_html(doc, box2())
    trace = next(
        t for t in figures(page)["hg-scene"]["data"] if t.get("name") == "P4 here: lift P2, P3"
    )
    assert len(decode(trace["i"])) >= 2


def test_unknown_hand_gives_notice_not_crash():
    doc = plan_doc()
    doc["hand"]["name"] = "no_such_hand"
    page = render_plan_html(doc, box2())
    assert "The hand meshes are not shown" in page
    assert not traces_with(figures(page)["hg-scene"], "hand-mesh")


def test_cluster_decimate_keeps_shape():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.02)
    v, f = cluster_decimate(sphere.vertices, sphere.faces, 0.004)
    assert 0 < len(f) < len(sphere.faces) / 3
    assert f.max() < len(v)
    np.testing.assert_allclose(v.min(axis=0), sphere.bounds[0], atol=0.004 * math.sqrt(3))
    np.testing.assert_allclose(v.max(axis=0), sphere.bounds[1], atol=0.004 * math.sqrt(3))
    # a cell smaller than every edge changes nothing but the order
    v2, f2 = cluster_decimate(sphere.vertices, sphere.faces, 1e-5)
    assert len(v2) == len(sphere.vertices) and len(f2) == len(sphere.faces)


def test_pose_hand_identity_is_urdf_rest_pose():
    h = hand()
    posed = pose_hand(h, {}, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])
    robot = _urdf_with_meshes(h)
    robot.update_cfg({j: 0.0 for j in robot.actuated_joint_names})
    for f in h.fingers:
        expected = robot.get_transform(frame_to=f.tip_frame, frame_from=robot.base_link)[:3, 3]
        np.testing.assert_allclose(posed.tip_centres[f.role], expected, atol=1e-12)


# --------------------------------------------------------------------------- #
# headless Chromium
# --------------------------------------------------------------------------- #


def _chromium_flags(profile: Path) -> list[str]:
    return [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        # software WebGL, so that plotly's 3-D traces draw without a GPU
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        # any network fetch would fail: the page must render without one
        "--proxy-server=127.0.0.1:9",
        "--host-resolver-rules=MAP * ~NOTFOUND",
        f"--user-data-dir={profile}",
        "--window-size=1400,1000",
        "--virtual-time-budget=15000",
    ]


@pytest.mark.slow
def test_report_renders_in_headless_chromium(tmp_path):
    if shutil.which(CHROMIUM) is None:
        pytest.skip("chromium not installed: apt-get install chromium")
    from PIL import Image

    report = tmp_path / "report.html"
    report.write_text(plan_html(), encoding="utf-8")
    url = report.resolve().as_uri()

    shot = tmp_path / "shot.png"
    # one run writes both the screenshot and the DOM after the page's scripts ran
    dom = subprocess.run(
        [
            CHROMIUM,
            *_chromium_flags(tmp_path / "profile"),
            f"--screenshot={shot}",
            "--dump-dom",
            url,
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    ).stdout
    assert 'data-figures-total="3"' in dom, dom[-2000:]
    assert 'data-figures-rendered="3"' in dom
    scene = dom[dom.index('id="hg-scene"') :]
    assert 'data-rendered="1"' in scene[:400]
    assert "gl-container" in scene  # the WebGL scene of plotly
    rendered = re.sub(r"<script.*?</script>", "", dom, flags=re.S)
    assert "WebGL is not supported" not in rendered  # plotly's message when WebGL fails
    n_rows = len(plan_doc()["ranking"])
    assert len(re.findall(r'<tr class="(?:feasible|infeasible)" data-rank=', dom)) == n_rows

    assert shot.is_file() and shot.stat().st_size > 10_000
    image = np.asarray(Image.open(shot).convert("RGB"))
    assert image.shape[:2] == (1000, 1400)
    colours = np.unique(image.reshape(-1, 3) // 8, axis=0)
    assert len(colours) > 50
    # the 3-D view (under the page header) is not blank: object grey, region colours
    view = image[150:850, 100:1300].reshape(-1, 3).astype(int)
    green = (np.abs(view - [0x2C, 0xA0, 0x2C]).sum(axis=1) < 90).sum()
    grey = (np.abs(view - [0xC9, 0xCE, 0xD6]).sum(axis=1) < 60).sum()
    print(f"screenshot {shot}: {len(colours)} colours, green px {green}, grey px {grey}")
    assert green > 200 and grey > 2000
