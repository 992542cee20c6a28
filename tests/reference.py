"""Independent reference for force closure, written for the tests only.

Wrench-space formulation, unlike the library's force-space one: a grasp is
force closure iff the primitive contact wrenches positively span R^6, i.e.
they span R^6 and a strictly positive combination of them is zero. The cones
are linearised by m-sided pyramids whose edges lie *on* the cone (inscribed:
proves FC) or on a cone widened by 1/cos(pi/m) (circumscribed: disproves FC).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linprog


def _wrenches(points: np.ndarray, normals: np.ndarray, tan_edge: float, m: int) -> np.ndarray:
    centre = points.mean(axis=0)
    length = max(float(np.max(np.linalg.norm(points - centre, axis=1))), 1e-300)
    u = -normals / np.linalg.norm(normals, axis=1, keepdims=True)
    helper = np.where((np.abs(u[:, 0]) < 0.6)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    t1 = np.cross(u, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(u, t1)
    th = 2.0 * math.pi * np.arange(m) / m
    # Edge forces, shape (k, m, 3), and their torques about the centroid.
    f = u[:, None] + tan_edge * (
        np.cos(th)[None, :, None] * t1[:, None] + np.sin(th)[None, :, None] * t2[:, None]
    )
    r = ((points - centre) / length)[:, None, :]
    tau = np.cross(np.broadcast_to(r, f.shape), f)
    return np.concatenate([f, tau], axis=2).reshape(-1, 6).T  # (6, k*m)


def positively_spans(w: np.ndarray) -> bool:
    """True iff the columns of ``w`` (6 x N) positively span R^6."""
    if np.linalg.matrix_rank(w, tol=1e-9) < 6:
        return False
    n = w.shape[1]
    res = linprog(np.zeros(n), A_eq=w, b_eq=np.zeros(6), bounds=[(1.0, None)] * n, method="highs")
    return res.status == 0


def reference_force_closure(points: np.ndarray, normals: np.ndarray, mu: float, m: int = 32) -> str:
    """``"fc"``, ``"not"`` or ``"undecided"`` (the true answer is within the bracket)."""
    inner = positively_spans(_wrenches(points, normals, mu, m))
    if inner:
        return "fc"
    outer = positively_spans(_wrenches(points, normals, mu / math.cos(math.pi / m), m))
    return "undecided" if outer else "not"
