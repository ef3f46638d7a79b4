"""models: ``linearize_along`` -- the Jacobians and next states of a
trajectory in one pass -- equals ``derivatives_along`` and ``step``."""

import numpy as np
import pytest

from armstack.models import ShapeError
from armstack.models.linear import LinearDynamics


@pytest.mark.parametrize("integrator", ["semi_implicit_euler", "rk4"])
@pytest.mark.parametrize("name", ["ur5", "panda", "double_pendulum"])
@pytest.mark.parametrize("knots", [1, 6])
def test_linearize_along_equals_derivatives_and_steps(arms, rng, name, integrator, knots):
    arm = arms[name]
    dyn = arm.discretize(0.01, integrator=integrator)
    xs = np.c_[arm.reference_q + rng.standard_normal((knots + 1, arm.nq)), rng.standard_normal((knots + 1, arm.nv))]
    us = 2.0 * rng.standard_normal((knots, arm.nu))
    fxs, fus, nxt = dyn.linearize_along(xs, us)
    fxs0, fus0 = dyn.derivatives_along(xs, us)
    np.testing.assert_array_equal(fxs, fxs0)
    np.testing.assert_array_equal(fus, fus0)
    steps = np.array([dyn.step(xs[k], us[k]) for k in range(knots)])
    # Semi-implicit Euler takes the accelerations of the ABA-derivative pass
    # (M^-1 (tau - b) in Pinocchio), equal to ABA's to rounding.
    np.testing.assert_allclose(nxt, steps, rtol=1e-12, atol=1e-12 * dyn.dt)
    assert nxt.shape == (knots, arm.nq + arm.nv)
    np.testing.assert_array_equal(dyn.linearize_along(xs[:knots], us)[2], nxt)  # xs [N] or [N+1]


def test_linearize_along_of_a_linear_model_and_bad_shapes(arms):
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]])
    dyn = LinearDynamics(A, B, 0.1)
    xs, us = np.array([[1.0, 2.0], [0.5, 0.0]]), np.array([[3.0]])
    fxs, fus, nxt = dyn.linearize_along(xs, us)
    np.testing.assert_array_equal(fxs[0], A)
    np.testing.assert_array_equal(fus[0], B)
    np.testing.assert_allclose(nxt[0], A @ xs[0] + B @ us[0])
    arm_dyn = arms["ur5"].discretize(0.01)
    with pytest.raises(ShapeError, match=r"xs: expected \(3, 12\) or \(2, 12\)"):
        arm_dyn.linearize_along(np.zeros((5, 12)), np.zeros((2, 6)))
