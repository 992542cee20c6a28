"""The report's 3-D view shows the regions: translucent hand, camera facing the regions."""

from __future__ import annotations

import math

import numpy as np
from test_report import box2, figures, plan_doc, plan_html, traces_with

from handgrasp.report import render_regions_html


def _eye(fig) -> np.ndarray:
    eye = fig["layout"]["scene"]["camera"]["eye"]
    return np.array([eye["x"], eye["y"], eye["z"]])


def _region_direction(doc) -> np.ndarray:
    """Area-weighted mean outward normal of the faces holding regions (computed here)."""
    poly = box2()
    d = sum(r["area"] * np.asarray(poly.faces[r["face"]].normal) for r in doc["regions"])
    return d / np.linalg.norm(d)


def test_hand_starts_translucent_and_buttons_change_only_its_opacity():
    fig = figures(plan_html())["hg-scene"]
    meshes = [
        k
        for k, t in enumerate(fig["data"])
        if (t.get("meta") or {}).get("handgrasp") == "hand-mesh"
    ]
    assert meshes
    assert all(0.0 < fig["data"][k]["opacity"] < 1.0 for k in meshes)
    # the object and the regions stay opaque
    assert all(t.get("opacity", 1.0) == 1.0 for t in traces_with(fig, "regions"))
    menus = fig["layout"]["updatemenus"]
    opacity_buttons = [b for m in menus for b in m["buttons"] if "opacity" in b["args"][0]]
    assert {b["label"] for b in opacity_buttons} == {"hand opaque", "hand translucent"}
    for b in opacity_buttons:
        assert sorted(b["args"][1]) == meshes


def test_camera_faces_the_regions():
    doc = plan_doc()
    regions_page = render_regions_html({**doc, "schema": "handgrasp.regions/1"}, box2())
    for page in (plan_html(), regions_page):
        eye = _eye(figures(page)["hg-scene"])
        want = _region_direction(doc)
        angle = math.degrees(math.acos(np.clip(eye @ want / np.linalg.norm(eye), -1, 1)))
        assert angle < 25.0, angle
        assert 1.5 < np.linalg.norm(eye) < 2.5
