"""The batched set-up of a regions construction against the per-item code it replaced."""

from __future__ import annotations

import math

import numpy as np

from handgrasp import region_sets as rs
from handgrasp import regions as reg
from handgrasp.cones import direction_in_cone


def _unit_rows(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_pair_tests_match_the_pairwise_cone_tests():
    """inside / orientation of the batched tests equal one direction_in_cone call per
    direction (the former code), bit for bit, on random contacts and near-boundary ones."""
    rng = np.random.default_rng(7)
    seen_inside = {True: 0, False: 0}
    seen_orient = {1: 0, -1: 0, 0: 0}
    for trial in range(400):
        pts = rng.standard_normal((3, 3)) * 0.05
        u = _unit_rows(rng, 3)
        if trial % 3:  # axes towards (or away from) the others, so that every outcome occurs
            u = (pts.mean(axis=0) - pts) * (-1.0) ** trial + 0.02 * rng.standard_normal((3, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
        alpha = math.atan(rng.uniform(0.1, 1.2))
        inside, orient = reg._pair_tests(pts, u, alpha)
        for a in range(3):
            for b in range(3):
                if a == b:
                    continue
                want = bool(
                    direction_in_cone(pts[a] - pts[b], u[b], alpha)
                    or direction_in_cone(pts[b] - pts[a], u[b], alpha)
                )
                assert inside[(a, b)] is want
                seen_inside[want] += 1
                if a < b:
                    d = pts[b] - pts[a]
                    if direction_in_cone(d, u[a], alpha) and direction_in_cone(-d, u[b], alpha):
                        o = 1
                    elif direction_in_cone(-d, u[a], alpha) and direction_in_cone(d, u[b], alpha):
                        o = -1
                    else:
                        o = 0
                    assert orient[(a, b)] == o
                    seen_orient[o] += 1
    assert min(seen_inside.values()) > 10, seen_inside
    assert min(seen_orient.values()) > 10, seen_orient


def _chain_row(cones, t_min, t_max, n):
    """The chain rows as the set-up packed them before the templates, one cone block of
    11 columns after another (broadcast over n rows), void blocks after the cones."""
    row = np.zeros((n, rs.CHAIN_WIDTH))
    for j in range(3):
        blk = row[:, 11 * j : 11 * (j + 1)]
        if j < len(cones):
            c, sc, d, g, k = cones[j]
            blk[:, 0:3], blk[:, 3], blk[:, 4:7], blk[:, 7], blk[:, 8:11] = c, sc, d, g, k
        else:
            blk[:, 2], blk[:, 10] = 1.0, 1.0
    row[:, -2], row[:, -1] = t_min, t_max
    return row


def test_chain_template_is_a_row_of_chain_row():
    """The same numbers in the same places as the per-row packing (_chain_row), for one
    to three cones; the axis negation equals the packing of the negated axes."""
    rng = np.random.default_rng(11)
    for trial in range(200):
        k = 1 + trial % 3
        cones = [
            (
                rng.standard_normal(3),
                float(rng.choice([0.0, 1.0, -1.0])),
                rng.standard_normal(3),
                float(rng.standard_normal()),
                _unit_rows(rng, 1)[0],
            )
            for _ in range(k)
        ]
        t0, t1 = float(rng.uniform(-1, 1)), float(rng.choice([1.0, np.inf]))
        row = rs.chain_template(cones, t0, t1)
        want = _chain_row(cones, t0, t1, 1)[0]
        assert row.shape == (rs.CHAIN_WIDTH,)
        assert row.tobytes() == want.tobytes()
        if k == 3:
            negated = [(c, s, d, g, -1.0 * ax) for c, s, d, g, ax in cones]
            want_neg = _chain_row(negated, t0, t1, 1)[0]
            assert (row * rs.CHAIN_NEGATE_AXES).tobytes() == want_neg.tobytes()
