"""The unicycle model: exact Jacobians against finite differences, the
DiscreteDynamics interface, bounds."""

import numpy as np
import pytest

from armstack import models
from armstack.models import Unicycle


def test_jacobians_match_finite_differences(rng):
    uni = Unicycle(0.05)
    for _ in range(10):
        x = rng.uniform(-3, 3, 3)
        u = rng.uniform(-1, 1, 2)
        fx, fu = uni.derivatives(x, u)
        h = 1e-6
        fd_x = np.stack([(uni.step(x + h * e, u) - uni.step(x - h * e, u)) / (2 * h) for e in np.eye(3)], axis=1)
        fd_u = np.stack([(uni.step(x, u + h * e) - uni.step(x, u - h * e)) / (2 * h) for e in np.eye(2)], axis=1)
        np.testing.assert_allclose(fx, fd_x, atol=1e-8)
        np.testing.assert_allclose(fu, fd_u, atol=1e-8)


def test_interface_and_bounds():
    uni = Unicycle(0.1, v_max=0.5, omega_max=1.5)
    assert isinstance(uni, models.DiscreteDynamics)
    assert (uni.nx, uni.nu, uni.dt) == (3, 2, 0.1)
    np.testing.assert_array_equal(uni.u_upper, [0.5, 1.5])
    np.testing.assert_array_equal(uni.u_lower, [-0.5, -1.5])
    xs = uni.rollout([0, 0, 0], np.tile([0.5, 0.0], (10, 1)))
    np.testing.assert_allclose(xs[-1], [0.5, 0, 0])
    fxs, fus = uni.derivatives_along(xs, np.tile([0.5, 0.0], (10, 1)))
    assert fxs.shape == (10, 3, 3) and fus.shape == (10, 3, 2)


@pytest.mark.parametrize("kwargs, match", [(dict(dt=0.0), "dt"), (dict(v_max=-1), "v_max"), (dict(omega_max=0), "omega_max")])
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Unicycle(**{"dt": 0.05, **kwargs})
