"""Coulomb friction cones and the geometric predicates the paper builds on.

A friction cone at a contact P with outward unit normal n and friction
coefficient mu is the solid open cone

    C = { x : angle(x - P, -n) < alpha },   alpha = atan(mu),

with apex P and axis the *inward* normal ``-n``. All predicates are strict
(open cones), vectorised over leading batch dimensions, and take unit axes.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from handgrasp._validate import as_mu


def half_angle(mu: float) -> float:
    """Cone half-angle ``alpha = atan(mu)`` [rad] for a friction coefficient ``mu``.

    Raises:
        InvalidFrictionError: ``mu`` is not a positive finite number.
    """
    return math.atan(as_mu(mu))


def angle_to_axis(directions: npt.ArrayLike, axis: npt.ArrayLike) -> np.ndarray:
    """Angle [rad] between direction vectors and a unit axis, shape ``(...)``.

    A zero direction gets angle ``pi/2`` (it is in no open cone).
    """
    d = np.asarray(directions, dtype=float)
    a = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(d, axis=-1)
    cosang = np.einsum("...i,...i->...", d, a) / np.where(norm > 0.0, norm, 1.0)
    out = np.arccos(np.clip(cosang, -1.0, 1.0))
    return np.where(norm > 0.0, out, 0.5 * np.pi)


def direction_in_cone(directions: npt.ArrayLike, axis: npt.ArrayLike, alpha: float) -> np.ndarray:
    """True where a direction lies strictly inside the cone of half-angle ``alpha`` about ``axis``.

    This is the paper's "line L through the apex is contained in C" for the
    direction of L that points into the cone.
    """
    d = np.asarray(directions, dtype=float)
    a = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(d, axis=-1)
    return (np.einsum("...i,...i->...", d, a) > math.cos(alpha) * norm) & (norm > 0.0)


def point_in_cone(
    points: npt.ArrayLike, apex: npt.ArrayLike, axis: npt.ArrayLike, alpha: float
) -> np.ndarray:
    """True where points lie strictly inside the solid cone (apex, unit axis, half-angle)."""
    p = np.asarray(points, dtype=float)
    return direction_in_cone(p - np.asarray(apex, dtype=float), axis, alpha)


def line_meets_cone(
    line_point: npt.ArrayLike,
    line_direction: npt.ArrayLike,
    apex: npt.ArrayLike,
    axis: npt.ArrayLike,
    alpha: float,
) -> np.ndarray:
    """True where the infinite line ``x(t) = p0 + t d`` meets the open solid cone.

    Solves the quadratic ``Q(t) = ((x-a).u)^2 - cos^2(alpha) |x-a|^2 > 0`` and
    keeps only the nappe ``(x-a).u > 0`` (the cone, not its mirror image).
    """
    p0 = np.asarray(line_point, dtype=float)
    d = np.asarray(line_direction, dtype=float)
    a = np.asarray(apex, dtype=float)
    u = np.asarray(axis, dtype=float)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    w = p0 - a
    c2 = math.cos(alpha) ** 2
    du = np.einsum("...i,...i->...", d, u)
    wu = np.einsum("...i,...i->...", w, u)
    wd = np.einsum("...i,...i->...", w, d)
    ww = np.einsum("...i,...i->...", w, w)
    qa = du * du - c2
    qb = wu * du - c2 * wd
    qc = wu * wu - c2 * ww
    # Direction itself (or its opposite) inside the double cone: the line ends
    # up in the positive nappe as t -> sign(du) * infinity.
    inside_dir = qa > 0.0
    # Otherwise Q > 0 on a bounded interval (qa < 0) around t = -qb/qa; that
    # interval lies in one nappe, read off at its midpoint.
    disc = qb * qb - qa * qc
    safe_qa = np.where(qa < 0.0, qa, -1.0)
    tm = -qb / safe_qa
    mid_u = wu + tm * du
    bounded = (qa < 0.0) & (disc > 0.0) & (mid_u > 0.0)
    # Direction exactly on the cone surface (qa == 0): Q is linear in t.
    flat = (qa == 0.0) & (qb * du > 0.0)
    return inside_dir | bounded | flat


def plane_meets_cone(plane_normal: npt.ArrayLike, axis: npt.ArrayLike, alpha: float) -> np.ndarray:
    """True where a plane through the cone's apex cuts the open cone.

    That holds iff the angle between the cone axis and the plane is smaller
    than ``alpha``: ``|axis . nu| < sin(alpha)`` for the plane's unit normal ``nu``.
    """
    nu = np.asarray(plane_normal, dtype=float)
    nu = nu / np.linalg.norm(nu, axis=-1, keepdims=True)
    return np.abs(np.einsum("...i,...i->...", nu, np.asarray(axis, dtype=float))) < math.sin(alpha)


def tangent_basis(axes: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(t1, t2)`` completing each unit axis to a right-handed frame."""
    a = np.atleast_2d(np.asarray(axes, dtype=float))
    helper = np.where(
        (np.abs(a[:, 0]) < 0.9)[:, None], np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    )
    t1 = cross(a, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = cross(a, t1)
    return t1, t2


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross(a, b)`` over the last axis (length 3): its products and differences,
    in its order (the same values, signed zeros too), without its axis handling,
    which costs more than the arithmetic on the few rows of a construction."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out
