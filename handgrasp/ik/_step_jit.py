"""One iteration of the Pinocchio IK descent, compiled with numba.

:mod:`handgrasp.ik.pinocchio_backend` runs its damped least-squares loop with
these two kernels where numba is installed (and ``HANDGRASP_JIT`` is not
``0``): :func:`tip_terms` (the tip errors and pad angles of the current
placements) and :func:`lm_step` (every row from the joint Jacobian, the
normal equations, the joint-limit projection and the step bound). They do
the arithmetic of the NumPy path of that module, term for term, as scalar
loops: an iteration then costs a few microseconds of arithmetic instead of
some fifty NumPy calls on arrays of a dozen numbers. Results agree with the
NumPy path up to rounding. Importing this module imports numba; the cache is
that of :mod:`handgrasp._fc3_jit`.
"""

from __future__ import annotations

import math

import numpy as np

from handgrasp._fc3_jit import _jit


@_jit
def tip_terms(
    placements: np.ndarray,
    centres: np.ndarray,
    inward: np.ndarray,
    pad_axes: np.ndarray,
    theta_ok: float,
    pos: np.ndarray,
    pads: np.ndarray,
    err: np.ndarray,
    theta: np.ndarray,
) -> tuple[float, float, float]:
    """Tip errors and pad angles of ``m`` active tips; fills ``pos``, ``pads``, ``err``, ``theta``.

    ``placements`` (m, 4, 4) are the tip frames' world placements, ``centres``
    (m, 3) the sphere-centre targets, ``inward`` (m, 3) the inward normals and
    ``pad_axes`` (m, 3) the pad axes in the tip frames. Returns the summed
    squared tip error [m^2], the largest tip error [m] and the summed excess of
    the pad angles over ``theta_ok`` [rad].
    """
    sq_err = 0.0
    max_e2 = 0.0
    excess = 0.0
    for i in range(placements.shape[0]):
        e2 = 0.0
        cos = 0.0
        for a in range(3):
            p = placements[i, a, 3]
            pos[i, a] = p
            d = centres[i, a] - p
            err[i, a] = d
            e2 += d * d
            v = (
                placements[i, a, 0] * pad_axes[i, 0]
                + placements[i, a, 1] * pad_axes[i, 1]
                + placements[i, a, 2] * pad_axes[i, 2]
            )
            pads[i, a] = v
            cos += v * inward[i, a]
        sq_err += e2
        max_e2 = max(max_e2, e2)
        t = math.acos(min(max(cos, -1.0), 1.0))
        theta[i] = t
        if t > theta_ok:
            excess += t - theta_ok
    return sq_err, math.sqrt(max_e2), excess


@_jit
def _cholesky_solve(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """``a x = b`` for a symmetric positive definite ``a`` (not modified); False if not SPD."""
    n = a.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        if not s > 0.0:
            return np.zeros(n), False
        d = math.sqrt(s)
        low[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s / d
    y = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= low[i, k] * y[k]
        y[i] = s / low[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= low[k, i] * x[k]
        x[i] = s / low[i, i]
    return x, True


@_jit
def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x, ok = _cholesky_solve(a, b)
    if ok:
        return x
    return np.linalg.solve(a, b)  # never with the damping; as the NumPy path


@_jit
def lm_step(
    jac: np.ndarray,
    pos: np.ndarray,
    pads: np.ndarray,
    err: np.ndarray,
    theta: np.ndarray,
    inward: np.ndarray,
    tip_mask: np.ndarray,
    near_dist: np.ndarray,
    near_point: np.ndarray,
    near_other: np.ndarray,
    near_dir: np.ndarray,
    near_joint: np.ndarray,
    near_other_joint: np.ndarray,
    support: np.ndarray,
    q: np.ndarray,
    q0_fingers: np.ndarray,
    lower_in: np.ndarray,
    upper_in: np.ndarray,
    params: np.ndarray,
    dq: np.ndarray,
) -> None:
    """The step ``dq`` (nv,) of one iteration (see the module docstring of the backend).

    ``jac`` is the WORLD-frame joint Jacobian (6, nv); ``pos``, ``pads``,
    ``err`` and ``theta`` come from :func:`tip_terms`; ``tip_mask`` (m, nv)
    holds each tip's support; the ``near_*`` arrays are
    :meth:`~handgrasp.ik.collision.CollisionChecker.near_arrays` (length 0 for
    none); ``params`` = (theta_goal, pad_weight, collision_safe, posture
    weight, damping, damping_error, max_joint_step, max_palm_step).
    """
    theta_goal, pad_weight, safe, w_post = params[0], params[1], params[2], params[3]
    damping, damping_error = params[4], params[5]
    max_joint_step, max_palm_step = params[6], params[7]
    m = pos.shape[0]
    nv = jac.shape[1]
    k = near_dist.shape[0]
    n_turn = 0
    for i in range(m):
        if theta[i] > theta_goal:
            n_turn += 1
    n = 3 * m + n_turn + k
    rows = np.zeros((n, nv))
    rhs = np.empty(n)
    # Tip rows: support * (J_lin - [p]x J_ang) for the sphere centre p.
    for i in range(m):
        px, py, pz = pos[i, 0], pos[i, 1], pos[i, 2]
        r = 3 * i
        for c in range(nv):
            s = tip_mask[i, c]
            if s == 0.0:
                continue
            j3, j4, j5 = jac[3, c], jac[4, c], jac[5, c]
            rows[r, c] = (jac[0, c] + pz * j4 - py * j5) * s
            rows[r + 1, c] = (jac[1, c] - pz * j3 + px * j5) * s
            rows[r + 2, c] = (jac[2, c] + py * j3 - px * j4) * s
        rhs[r] = err[i, 0]
        rhs[r + 1] = err[i, 1]
        rhs[r + 2] = err[i, 2]
    # Pad rows: turn the pad axis towards the inward normal about their cross product.
    r = 3 * m
    for i in range(m):
        if not theta[i] > theta_goal:
            continue
        ax, ay, az = pads[i, 0], pads[i, 1], pads[i, 2]
        bx, by, bz = inward[i, 0], inward[i, 1], inward[i, 2]
        cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        cn = math.sqrt(cx * cx + cy * cy + cz * cz)
        if cn < 1e-9:  # pad exactly opposite: any orthogonal axis
            if abs(ax) < 0.9:
                bx, by, bz = 1.0, 0.0, 0.0
            else:
                bx, by, bz = 0.0, 1.0, 0.0
            cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
            cn = math.sqrt(cx * cx + cy * cy + cz * cz)
        w = pad_weight / cn
        cx, cy, cz = w * cx, w * cy, w * cz
        for c in range(nv):
            s = tip_mask[i, c]
            if s != 0.0:
                rows[r, c] = (cx * jac[3, c] + cy * jac[4, c] + cz * jac[5, c]) * s
        rhs[r] = pad_weight * (theta[i] - theta_goal)
        r += 1
    # Collision rows: d . (J(point) - J(other point)), each term on its joint's support.
    for t in range(k):
        dx, dy, dz = near_dir[t, 0], near_dir[t, 1], near_dir[t, 2]
        px, py, pz = near_point[t, 0], near_point[t, 1], near_point[t, 2]
        ox, oy, oz = near_other[t, 0], near_other[t, 1], near_other[t, 2]
        u3, u4, u5 = py * dz - pz * dy, pz * dx - px * dz, px * dy - py * dx
        w3, w4, w5 = oy * dz - oz * dy, oz * dx - ox * dz, ox * dy - oy * dx
        ja, jb = near_joint[t], near_other_joint[t]
        for c in range(nv):
            j0, j1, j2 = jac[0, c], jac[1, c], jac[2, c]
            j3, j4, j5 = jac[3, c], jac[4, c], jac[5, c]
            lin = dx * j0 + dy * j1 + dz * j2
            first = (lin + u3 * j3 + u4 * j4 + u5 * j5) * support[ja, c]
            second = (lin + w3 * j3 + w4 * j4 + w5 * j5) * support[jb, c]
            rows[r, c] = first - second
        rhs[r] = safe - near_dist[t]
        r += 1
    e_sq = 0.0
    for i in range(n):
        e_sq += rhs[i] * rhs[i]
    jtj = rows.T @ rows
    jte = rows.T @ rhs
    if w_post > 1e-5:
        w2 = w_post * w_post
        for j in range(6, nv):
            e_post = q0_fingers[j - 6] - q[j + 1]
            jtj[j, j] += w2
            jte[j] += w2 * e_post
            e_sq += w2 * e_post * e_post
    lam = damping + damping_error * e_sq
    for j in range(nv):
        jtj[j, j] += lam
    step = _solve(jtj, jte)
    # Freeze joints that would be pushed through a limit, and re-solve.
    blocked = False
    for j in range(6, nv):
        qj = q[j + 1]
        if (qj <= lower_in[j - 6] and step[j] < 0.0) or (qj >= upper_in[j - 6] and step[j] > 0.0):
            blocked = True
            for c in range(nv):
                jtj[j, c] = 0.0
                jtj[c, j] = 0.0
            jtj[j, j] = 1.0
            jte[j] = 0.0
    if blocked:
        step = _solve(jtj, jte)
    joint_max = 0.0
    for j in range(6, nv):
        joint_max = max(joint_max, abs(step[j]))
    palm_lin = math.sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2])
    palm_ang = math.sqrt(step[3] * step[3] + step[4] * step[4] + step[5] * step[5])
    scale = max(
        1.0, joint_max / max_joint_step, palm_lin / max_palm_step, palm_ang / max_joint_step
    )
    for j in range(nv):
        dq[j] = step[j] / scale if scale > 1.0 else step[j]
