"""Fixtures shared by the Drake systems tests."""

import pytest


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    """One mesh/URDF cache for the session, outside the user's home."""
    return tmp_path_factory.mktemp("armstack_cache")
