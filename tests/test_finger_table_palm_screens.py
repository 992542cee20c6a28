"""PalmScreens' shared far_from mask: one mask per contact set, the same as far_from's.

Every free-finger screen of one initial grasp (the hint, its alternates, the
settled configurations) keeps the points at least the finger spacing from the
same initial contacts; ``PalmScreens._far_mask`` computes that mask once per
``accept`` call and contact set, and ``FreeFingerScreen.screen`` takes it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from test_screening import _box_held

from handgrasp.screening import FreeFingerScreen, PalmScreens, far_from


def _screens():
    poly, req, held, regions = _box_held()
    screens = PalmScreens(
        poly, req.hand, req.mu, held.hints[0], tuple(held.hints[1:]), req.spacing, 8,
        np.random.default_rng(2),
    )  # fmt: skip
    return poly, req, held, regions, screens


def test_far_mask_is_far_from_and_shared_by_one_contact_set():
    _poly, req, held, _regions, screens = _screens()
    rng = np.random.default_rng(3)
    hint = held.hints[0]
    points = hint.contacts[rng.integers(3, size=400)] + rng.normal(0.0, 0.02, (400, 3))
    free = screens.frees[0]
    mask = screens._far_mask(free, points)
    np.testing.assert_array_equal(mask, far_from(points, hint.contacts, req.spacing))
    assert 0 < mask.sum() < len(points)
    # The same contacts in another order: the same mask, not computed again.
    turned = FreeFingerScreen(
        req.hand, replace(hint, contacts=hint.contacts[::-1].copy()), req.mu, req.spacing
    )
    assert screens._far_mask(turned, points) is mask
    # Other contacts, or other points: their own mask.
    moved = FreeFingerScreen(
        req.hand, replace(hint, contacts=hint.contacts + 0.01), req.mu, req.spacing
    )
    other = screens._far_mask(moved, points)
    np.testing.assert_array_equal(other, far_from(points, hint.contacts + 0.01, req.spacing))
    assert not np.array_equal(other, mask)
    copy = points.copy()
    again = screens._far_mask(free, copy)
    assert again is not mask
    np.testing.assert_array_equal(again, mask)


def test_screen_with_the_callers_mask_equals_the_screen_without_it():
    _poly, _req, _held, regions, screens = _screens()
    from handgrasp.selection import select_candidates

    seen = []

    def accept(points, normals):
        seen.append((points, normals))
        return screens.accept(points, normals)

    select_candidates(regions, 16, rng=np.random.default_rng(1), accept=accept)
    ((points, normals),) = seen
    for free in screens.frees:
        far = far_from(points, free.hint.contacts, free.spacing)
        with_mask = free.screen(points, normals, far)
        without = free.screen(points, normals)
        for a, b in zip(with_mask, without, strict=True):
            assert a.tobytes() == b.tobytes()
    assert any(free.screen(points, normals)[0].any() for free in screens.frees)
