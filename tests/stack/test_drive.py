"""Drive-to-goal (the seed's controller), and the unchanged iLQR and MPC
driving the unicycle."""

import numpy as np
import pytest

from armstack.models import Unicycle
from armstack.stack.drive import DriveToGoal, wrap_angle
from armstack.stack import solve_ilqr
from armstack.stack.mpc import MPC
from armstack.stack.problem import unicycle_problem

GOAL = np.array([1.0, 0.5])


def drive(ctrl, uni, x0, steps=600):
    x = np.asarray(x0, dtype=float)
    for _ in range(steps):
        u = ctrl.control(x)
        assert abs(u[0]) <= ctrl.v_max + 1e-12 and abs(u[1]) <= ctrl.omega_max + 1e-12
        assert u[0] >= 0, "the proportional controller never backs away"
        x = uni.step(x, u)
    return x


def test_wrap_angle_edge_cases():
    np.testing.assert_allclose(wrap_angle([np.pi, -np.pi, 3 * np.pi, 0.0, -0.5, 2 * np.pi - 1e-9]),
                               [-np.pi, -np.pi, -np.pi, 0.0, -0.5, -1e-9], atol=1e-12)
    assert np.all(wrap_angle(np.linspace(-20, 20, 1001)) < np.pi)
    assert np.all(wrap_angle(np.linspace(-20, 20, 1001)) >= -np.pi)


@pytest.mark.parametrize("heading", [-np.pi, -np.pi / 2, 0.0, np.pi / 2, np.pi, 2.5])
@pytest.mark.parametrize("start", [(0.0, 0.0), (2.0, 2.0), (-1.0, 0.5), (1.0, -1.5)])
def test_reaches_goal_from_a_grid_of_starts_and_all_headings(start, heading):
    uni = Unicycle(0.05)
    ctrl = DriveToGoal(tuple(GOAL), v_max=1.0, omega_max=2.0)
    x = drive(ctrl, uni, [*start, heading])
    assert ctrl.arrived(x), f"from {start}, heading {heading:.2f}: ended at {x}"


def test_goal_exactly_behind_turns_on_the_spot_first():
    uni = Unicycle(0.05)
    ctrl = DriveToGoal((-1.0, 0.0))
    u = ctrl.control([0.0, 0.0, 0.0])  # goal at heading error pi
    assert u[0] == 0.0 and abs(u[1]) == ctrl.omega_max
    assert ctrl.arrived(drive(ctrl, uni, [0.0, 0.0, 0.0]))


def test_goal_at_start_stops():
    ctrl = DriveToGoal((0.3, 0.3))
    np.testing.assert_array_equal(ctrl.control([0.3, 0.3, 1.0]), [0.0, 0.0])


@pytest.mark.parametrize("x0", [[0.0, 0.0, 0.0], [0.0, 0.0, np.pi], [2.0, -1.0, 1.0]])
def test_ilqr_drives_the_unicycle_within_bounds(x0):
    uni = Unicycle(0.05, v_max=1.0, omega_max=2.0)
    goal = np.array([1.0, 1.0, 0.0])
    problem = unicycle_problem(uni, x0, goal, N=100)
    result = solve_ilqr(problem)
    assert result.converged, result.reason
    assert problem.goal_error(result.xs) < 5e-3
    assert np.all(np.abs(result.us) <= uni.u_upper + 1e-12)


@pytest.mark.parametrize("x0", [[0.0, 0.0, 0.0], [0.0, 0.0, np.pi], [1.0, 0.0, np.pi / 2]])
def test_mpc_drives_the_unicycle_within_bounds(x0):
    uni = Unicycle(0.05)
    goal = np.array([1.0, 1.0, 0.0])
    mpc = MPC(uni, N=40, Q=np.diag([10.0, 10.0, 0.01]), R=0.1 * np.eye(2), P=np.diag([1e3, 1e3, 1.0]),
              mode="ltv", linearize_about="previous", x_goal=goal)
    x = np.array(x0, dtype=float)
    xs_ref, us_ref = np.tile(goal, (41, 1)), np.zeros((40, 2))
    for _ in range(300):
        u, info = mpc.control(x, xs_ref, us_ref)
        assert not info.fallback and np.all(np.abs(u) <= uni.u_upper + 1e-12)
        x = uni.step(x, u)
    assert np.hypot(*(x[:2] - goal[:2])) < 1e-2


def test_bad_drive_parameters():
    with pytest.raises(ValueError, match="k_r"):
        DriveToGoal((0, 0), k_r=-1)
    with pytest.raises(Exception, match="goal"):
        DriveToGoal((0, 0, 0))
