import numpy as np
import pytest


@pytest.fixture
def rng():
    """Seeded generator: every random test is reproducible."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def arms():
    """Every registered arm, loaded once per session."""
    from armstack import models
    return {name: models.load_arm(name) for name in models.registered_names()}
