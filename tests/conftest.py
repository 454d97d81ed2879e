"""Fixtures shared by the test files."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def mi():
    """The ``mitsuba`` module with the project's variant set and plugins registered."""
    from hazestudy.infra.mitsuba_env import mitsuba

    return mitsuba()
