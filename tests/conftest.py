"""Shared pytest configuration."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

# The perception and elastica caches of this test session (and of the CLIs it starts) live in a
# folder of its own: tests never read a user's cache nor leave anything in it.
_CACHE = tempfile.mkdtemp(prefix="assistdlo-test-cache-")
os.environ["ASSISTDLO_CACHE"] = _CACHE
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)


def require_or_skip(module: str, env_var: str, why: str):
    """Import ``module``; skip when absent, unless ``env_var`` is set (CI), then fail."""
    try:
        return __import__(module)
    except ImportError as err:
        if os.environ.get(env_var):
            pytest.fail(f"{module} is required here ({env_var} is set): {err}")
        pytest.skip(f"{module} not installed: {why}")
