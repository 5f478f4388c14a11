"""Shared fixtures."""

import pytest

from ikbench import Arm


@pytest.fixture(scope="session")
def arm() -> Arm:
    return Arm.load()
