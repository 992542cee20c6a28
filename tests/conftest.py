"""Test-session settings shared by every test module."""

from __future__ import annotations

import os
import tempfile

import pytest

# Convex decompositions are cached on disk (handgrasp.ik.collision.CACHE_ENV); the tests
# keep theirs in a folder of their own instead of the user's cache.
os.environ.setdefault("HANDGRASP_CACHE_DIR", tempfile.mkdtemp(prefix="handgrasp-test-cache-"))


@pytest.fixture(autouse=True)
def _default_kernels(monkeypatch):
    """Every test starts with the default kernels (compiled where numba is installed).

    ``handgrasp.cli.main`` switches the compiled kernels off for its one command; a test
    that wants the NumPy paths sets ``HANDGRASP_JIT=0`` itself.
    """
    monkeypatch.delenv("HANDGRASP_JIT", raising=False)
