"""Shared pieces of the batch tests: generated meshes and output comparison."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import trimesh

#: Boxes the Allegro hand grasps (10 to 14 cm, like the built-in box at x1.5),
#: by relative path in the generated folder.
BOXES = {
    "box_a.stl": (0.12, 0.09, 0.075),
    "box_b.stl": (0.13, 0.095, 0.08),
    "nested/box_c.stl": (0.14, 0.10, 0.07),
    "nested/deeper/box_d.obj": (0.12, 0.10, 0.09),
}
#: Planning options of the tests: a short ranking keeps each object near 0.3 s.
TOP = 4
SEED = 3


def write_boxes(folder: Path, boxes: dict[str, tuple[float, float, float]] = BOXES) -> None:
    """Export each box of ``boxes`` under ``folder`` (parents created)."""
    for rel, extents in boxes.items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        trimesh.creation.box(extents=extents).export(path)


def write_broken_folder(folder: Path) -> None:
    """The boxes plus a broken mesh, a file that is not a mesh, and a hidden mesh."""
    write_boxes(folder)
    (folder / "broken.stl").write_text("solid broken\n  this is not a facet\nendsolid\n")
    (folder / "notes.md").write_text("not a mesh: ignored\n")
    hidden = folder / ".cache"
    hidden.mkdir()
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(hidden / "skipped.stl")


def object_names(boxes: dict[str, tuple[float, float, float]] = BOXES) -> list[str]:
    """Object names a folder of ``boxes`` gives (relative path, '/' -> '__', no suffix)."""
    return ["__".join(Path(rel).with_suffix("").parts) for rel in boxes]


def comparable(doc: dict[str, Any]) -> dict[str, Any]:
    """A plan document without what measures time or names the worker process."""
    doc = copy.deepcopy(doc)
    doc.pop("timings_s", None)
    for entry in doc.get("ranking", []):
        entry.get("ik", {}).pop("time_ms", None)
    block = doc.get("batch")
    if block is not None:
        for key in ("time_s", "worker"):
            block.pop(key, None)
    return doc


def read_plan(folder: Path, name: str) -> dict[str, Any]:
    return json.loads((folder / f"{name}.plan.json").read_text())
