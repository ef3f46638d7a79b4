"""The problem builders take the dynamics: one dt, one set of torque bounds,
which a problem may narrow with ``dataclasses.replace``."""

from dataclasses import replace

import numpy as np
import pytest

from armstack import models
from armstack.stack import solve_ilqr
from armstack.stack.problem import reach_problem, state_goal_problem, swingup_problem


def test_builders_use_the_dynamics_dt_and_bounds(arms):
    pendulum, ur5 = arms["double_pendulum"], arms["ur5"]
    dyn = pendulum.discretize(0.02)
    problem = swingup_problem(dyn, N=50)
    assert problem.dynamics is dyn and problem.dt == 0.02 and problem.running.scale == 0.02
    np.testing.assert_array_equal(problem.u_upper, pendulum.torque_limits)
    dyn = ur5.discretize(0.005)
    reach = reach_problem(dyn, ur5.frame_position(ur5.reference_q) + [0.0, 0.0, 0.05], N=20)
    goal = state_goal_problem(dyn, *(np.r_[ur5.reference_q, np.zeros(6)],) * 2, N=20)
    for p in (reach, goal):
        assert p.dynamics is dyn and p.dt == 0.005 and p.arm is ur5
        np.testing.assert_array_equal(p.u_lower, -ur5.torque_limits)


def test_bounds_narrowed_on_the_problem_bound_the_plan():
    arm = models.load_arm("double_pendulum", torque_limits=[1.5, 1.5])
    dyn = arm.discretize(0.01)
    problem = replace(swingup_problem(dyn, N=80, x0=[0.8, 0.0, 0.0, 0.0]), u_lower=np.full(2, -0.5),
                      u_upper=np.full(2, 0.5))
    plan = solve_ilqr(problem, maxiter=30)
    assert np.max(np.abs(plan.us)) <= 0.5 + 1e-12 < np.max(arm.torque_limits)
    assert problem.max_abs_u_over_limit(np.full((80, 2), 0.7)) == pytest.approx(0.2)


def test_builders_refuse_a_model_that_is_not_an_arm():
    with pytest.raises(TypeError, match=r"reach_problem: expected the discretised dynamics of an arm \(arm.discretize\(dt\)\)"):
        reach_problem(models.load_arm("ur5"), [0.0, 0.0, 0.5])
    with pytest.raises(TypeError, match="swingup_problem: expected the discretised dynamics of an arm"):
        swingup_problem(models.Unicycle(0.05))
