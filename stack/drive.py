"""Drive-to-goal for a unicycle: the proportional controller of the seed.

With the robot at (p, theta) and the goal point g:

    r       = |g - p|                                 (distance, m)
    theta_d = atan2(g_y - p_y, g_x - p_x)             (desired heading)
    e       = wrap(theta_d - theta) in [-pi, pi)      (heading error)
    omega   = clip(K_theta e, -omega_max, omega_max)
    v       = clip(K_r r max(0, cos e), 0, v_max)

The speed rule ``max(0, cos e)`` drives at full proportional speed when
facing the goal, slows as the heading error grows, and turns on the spot
when the goal is 90 degrees or more off the heading (so the robot never
backs away from the goal).  Within ``r_stop`` of the goal it stops: v = omega = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.checks import expect_positive, expect_vector


def wrap_angle(a):
    """a wrapped into [-pi, pi) (pi maps to -pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class DriveToGoal:
    """Proportional drive-to-goal (see the module docstring).

    Attributes:
        goal: [2] goal point (m).
        k_r: speed gain (1/s); k_theta: turn gain (1/s).
        v_max, omega_max: limits (m/s, rad/s).
        r_stop: stop radius (m).
    """

    goal: tuple
    k_r: float = 1.0
    k_theta: float = 3.0
    v_max: float = 1.0
    omega_max: float = 2.0
    r_stop: float = 0.01

    def __post_init__(self):
        expect_vector(self.goal, 2, "goal")
        for name in ("k_r", "k_theta", "v_max", "omega_max", "r_stop"):
            expect_positive(getattr(self, name), name)

    def control(self, x) -> np.ndarray:
        """u = [v, omega] for x = [p_x, p_y, theta]."""
        x = expect_vector(x, 3, "x")
        d = np.asarray(self.goal, dtype=float) - x[:2]
        r = float(np.hypot(*d))
        if r < self.r_stop:
            return np.zeros(2)
        e = float(wrap_angle(np.arctan2(d[1], d[0]) - x[2]))
        omega = float(np.clip(self.k_theta * e, -self.omega_max, self.omega_max))
        v = float(np.clip(self.k_r * r * max(0.0, np.cos(e)), 0.0, self.v_max))
        return np.array([v, omega])

    def arrived(self, x) -> bool:
        return float(np.hypot(*(np.asarray(self.goal) - np.asarray(x)[:2]))) < self.r_stop
