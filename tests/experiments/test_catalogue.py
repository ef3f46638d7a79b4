"""The catalogue of controllers: the standard recipes, built the same way for
every task."""

import numpy as np
import pytest

from armstack import models
from armstack.experiments import catalogue
from armstack.experiments.catalogue import ARM, ARM_HOLD, CONTROLLERS, MOTION, PENDULUM, Entry, blocks_for
from armstack.models.errors import UnknownNameError
from armstack.stack.lqr import Stabiliser

pytestmark = pytest.mark.drake


def test_weights_are_diagonal_in_q_v_and_u(ur5):
    Q, R = MOTION.Q(ur5), MOTION.R(ur5)
    np.testing.assert_array_equal(np.diag(Q), np.r_[1e3 * np.ones(6), np.ones(6)])
    np.testing.assert_array_equal(R, 1e-3 * np.eye(6))
    assert np.count_nonzero(Q - np.diag(np.diag(Q))) == 0


def test_blocks_for_gives_every_controller_with_the_reference_it_needs(ur5):
    x_goal, u_goal = ur5.equilibrium(ur5.reference_q + 0.1)
    blocks = blocks_for(ur5, x_goal, ARM)
    assert list(blocks) == list(CONTROLLERS)
    assert all(isinstance(e, Entry) for e in blocks.values())
    periods = {name: e.block.period for name, e in blocks.items()}
    assert periods == {"PD": 0.001, "PID": 0.001, "LQR": 0.001, "MPC": 0.01, "iLQR+TVLQR": 0.001}
    for name, (block, reference) in blocks.items():
        assert block.needs_reference == (reference is not None), name
    np.testing.assert_array_equal(blocks["PD"].reference, x_goal)
    assert not np.any(blocks["PD"].block.pid.ki) and np.all(blocks["PID"].block.pid.ki > 0)
    # LQR: the stabiliser of the stated weights, about the gravity torque of the goal.
    lqr = blocks["LQR"].block.stabiliser
    expected = Stabiliser(ur5.discretize(0.001), x_goal, u_goal, MOTION.Q(ur5), MOTION.R(ur5))
    np.testing.assert_array_equal(lqr.K, expected.K)
    np.testing.assert_array_equal(lqr.u_goal, u_goal)


def test_tvlqr_tracks_a_plan_at_its_rate_or_holds_the_goal(ur5):
    x_goal, u_goal = ur5.equilibrium(ur5.reference_q)
    hold = blocks_for(ur5, x_goal, ARM_HOLD, names=("iLQR+TVLQR",))["iLQR+TVLQR"].block
    assert hold.period == ARM_HOLD.lqr_dt and hold.policy.horizon == ARM_HOLD.hold_knots
    np.testing.assert_array_equal(hold.policy.xs, np.tile(x_goal, (ARM_HOLD.hold_knots + 1, 1)))
    N = 5
    plan = (np.tile(x_goal, (N + 1, 1)), np.tile(u_goal, (N, 1)))
    tracker = blocks_for(ur5, x_goal, ARM, names=("iLQR+TVLQR",), plan=plan)["iLQR+TVLQR"].block
    assert tracker.period == ARM.mpc_dt and tracker.policy.horizon == N


def test_pendulum_tuning_runs_lqr_at_100_hz():
    arm = models.load_arm("double_pendulum", torque_limits=[0.3, 0.3])
    blocks = blocks_for(arm, np.zeros(4), PENDULUM, names=("LQR", "PD"))
    assert list(blocks) == ["LQR", "PD"] and blocks["LQR"].block.period == 0.01
    np.testing.assert_allclose(blocks["PD"].block.pid.kp, np.diag(arm.mass_matrix(np.zeros(2))) * 15.0**2)


def test_unknown_controller_lists_the_catalogue(ur5):
    with pytest.raises(UnknownNameError, match="controller 'PDD': expected one of PD, PID, LQR, MPC, iLQR"):
        blocks_for(ur5, np.zeros(12), names=("PD", "PDD"))


def test_torque_pulse_alternates_in_sign_from_joint_to_joint(ur5):
    pulse = catalogue.torque_pulse(ur5, 0.3, start=1.0, duration=0.2)
    assert (pulse.start, pulse.duration) == (1.0, 0.2)
    np.testing.assert_allclose(pulse.tau, 0.3 * ur5.torque_limits * np.array([1, -1, 1, -1, 1, -1]))


def test_the_catalogue_weights_are_those_of_stack():
    from armstack.stack import weights

    assert catalogue.Weights is weights.Weights
    assert (catalogue.MOTION, catalogue.STIFF, catalogue.UPRIGHT, catalogue.SWING) == (
        weights.MOTION, weights.STIFF, weights.UPRIGHT, weights.SWING)
