"""Fixtures shared by the test files."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def mi():
    """The ``mitsuba`` module with the project's variant set and plugins registered."""
    from hazestudy.infra.mitsuba_env import mitsuba

    return mitsuba()


@pytest.fixture(scope="session")
def ctx():
    """The offscreen OpenGL context the shader tests run on (llvmpipe); a machine without
    one fails the test with the runner's reason, never skips it."""
    from analysis.glsl.runner import context

    try:
        return context()
    except RuntimeError as exc:
        pytest.fail(str(exc))
