"""Test-session settings shared by every test module."""

from __future__ import annotations

import os
import tempfile

# Convex decompositions are cached on disk (handgrasp.ik.collision.CACHE_ENV); the tests
# keep theirs in a folder of their own instead of the user's cache.
os.environ.setdefault("HANDGRASP_CACHE_DIR", tempfile.mkdtemp(prefix="handgrasp-test-cache-"))
