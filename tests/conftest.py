"""Shared fixtures."""

import pytest

from ikbench import Arm


@pytest.fixture(scope="session")
def arm() -> Arm:
    return Arm.load()


@pytest.fixture(autouse=True, scope="session")
def _private_reference_cache(tmp_path_factory):
    """Reference optima computed by the tests go to a private cache, not the user's."""
    import os

    path = tmp_path_factory.mktemp("reference-cache")
    previous = os.environ.get("IKBENCH_CACHE")
    os.environ["IKBENCH_CACHE"] = str(path)
    yield path
    if previous is None:
        os.environ.pop("IKBENCH_CACHE", None)
    else:
        os.environ["IKBENCH_CACHE"] = previous
