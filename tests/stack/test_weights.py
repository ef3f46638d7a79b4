"""stack.weights: Q = diag(q on positions, v on velocities), R = r I."""

import numpy as np

from armstack.stack import Weights
from armstack.stack.weights import MOTION, STIFF, SWING, UPRIGHT


def test_weights_give_diagonal_state_and_torque_weights(ur5):
    w = Weights(q=2.0, v=3.0, r=0.5)
    np.testing.assert_array_equal(w.Q(ur5), np.diag(np.r_[np.full(ur5.nq, 2.0), np.full(ur5.nv, 3.0)]))
    np.testing.assert_array_equal(w.R(ur5), 0.5 * np.eye(ur5.nu))
    assert w.Q(ur5.discretize(0.01)).shape == (ur5.nq + ur5.nv,) * 2  # the dynamics will do as well


def test_standard_sets():
    assert (MOTION, STIFF) == (Weights(1e3, 1.0, 1e-3), Weights(1e4, 10.0, 1e-2))
    assert SWING.q == 10 * UPRIGHT.q and SWING.v == 10 * UPRIGHT.v and SWING.r == UPRIGHT.r
