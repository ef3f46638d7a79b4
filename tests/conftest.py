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


@pytest.fixture(scope="session")
def ur5():
    """UR5 as loaded by ``models.load_arm("ur5")`` (its URDF limits and damping), once per session."""
    from armstack import models
    return models.load_arm("ur5")


@pytest.fixture(scope="session")
def double_pendulum():
    """The curated double pendulum (2 N·m per joint, undamped), once per session."""
    from armstack import models
    return models.load_arm("double_pendulum")
