"""The public API: every exported name resolves, and the export list stays sorted."""

from __future__ import annotations

import handgrasp


def test_all_names_resolve():
    for name in handgrasp.__all__:
        assert getattr(handgrasp, name) is not None, name


def test_all_is_sorted_and_unique():
    names = [n for n in handgrasp.__all__ if n != "__version__"]
    assert names == sorted(names, key=lambda n: (n[0].islower(), n))
    assert len(set(handgrasp.__all__)) == len(handgrasp.__all__)


def test_exceptions_share_a_root():
    for name in handgrasp.__all__:
        obj = getattr(handgrasp, name)
        if isinstance(obj, type) and issubclass(obj, Exception):
            assert issubclass(obj, handgrasp.HandGraspError), name
