"""Shared pytest configuration."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


def require_or_skip(module: str, env_var: str, why: str):
    """Import ``module``; skip when absent, unless ``env_var`` is set (CI), then fail."""
    try:
        return __import__(module)
    except ImportError as err:
        if os.environ.get(env_var):
            pytest.fail(f"{module} is required here ({env_var} is set): {err}")
        pytest.skip(f"{module} not installed: {why}")
