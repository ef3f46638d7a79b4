import functools

import numpy as np
import pytest


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``make test`` runs ``pytest -n auto``), the tests marked
    ``slow`` go first, so that the long ones are spread over the workers and the
    many short ones fill in behind them, rather than one long test starting last
    while the other workers sit idle.  A run on one process keeps the file order."""
    if getattr(config.option, "numprocesses", None) or hasattr(config, "workerinput"):
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable: file order within each


@pytest.fixture
def rng():
    """Seeded generator: every random test is reproducible."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def arms():
    """Every registered arm, loaded once per session."""
    from armstack import models
    return {name: models.load_arm(name) for name in models.registered_names()}


@functools.cache
def _arm(name):
    """``models.load_arm(name)``, once per session (the fixtures below share it)."""
    from armstack import models
    return models.load_arm(name)


@pytest.fixture(scope="session")
def ur5():
    """UR5 as loaded by ``models.load_arm("ur5")`` (its URDF limits and damping), once per session."""
    return _arm("ur5")


@pytest.fixture(scope="session")
def double_pendulum():
    """The curated double pendulum (2 N·m per joint, undamped), once per session."""
    return _arm("double_pendulum")


@pytest.fixture(scope="session")
def ur5_regulation():
    """The UR5 regulation problem the MPC tests share: dynamics at dt = 0.01 s, the
    goal equilibrium at the reference posture, Q = diag(100 I, I), R = 0.01 I (torque
    bounds: the arm's), and a start x0 0.3 rad off the goal on every joint, at rest.

    Returns a dict: arm, dyn, x_g, u_g, Q, R, x0, and spec (the keyword arguments
    N=10, Q, R, x_goal, u_goal of ``MPC`` / ``NonlinearMPC``).  Read-only: copy before changing.
    """
    arm = _arm("ur5")
    dyn = arm.discretize(0.01)
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[100 * np.ones(arm.nq), np.ones(arm.nv)])
    R = 0.01 * np.eye(arm.nu)
    for a in (x_g, u_g, Q, R):
        a.setflags(write=False)
    x0 = x_g + np.r_[0.3 * np.ones(arm.nq), np.zeros(arm.nv)]
    x0.setflags(write=False)
    return dict(arm=arm, dyn=dyn, x_g=x_g, u_g=u_g, Q=Q, R=R, x0=x0,
                spec=dict(N=10, Q=Q, R=R, x_goal=x_g, u_goal=u_g))
