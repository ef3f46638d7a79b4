"""armstack.stack: control algorithms (numpy, scipy, osqp; never pydrake).

Conventions, shared by every public API:

* State ``x = [q, v]`` [nx], control ``u = tau`` [nu] (N·m).
* Arrays are time-first: ``xs [N+1, nx]``, ``us [N, nu]``, gains ``Ks [N, nu, nx]``.
* One feedback convention: ``u = u_ref - K @ (x - x_ref)`` (as Drake and
  python-control).  iLQR works with ``du = k + K dx`` inside and converts at its
  boundary.
"""

from armstack.stack.drive import DriveToGoal, wrap_angle
from armstack.stack.horizon import HorizonProblem, RecedingHorizon, horizon_problem
from armstack.stack.ilqr import ILQRResult, solve
from armstack.stack.lqr import Stabiliser, TrackingPolicy, dlqr, finite_horizon, lqr, tvlqr
from armstack.stack.mpc import MPC, MPCInfo
from armstack.stack.pid import PID, PIDState, gains_for_bandwidth
from armstack.stack.problem import Problem, load_problem, reach_problem, state_goal_problem, swingup_problem, unicycle_problem

__all__ = [
    "MPC",
    "PID",
    "DriveToGoal",
    "HorizonProblem",
    "ILQRResult",
    "MPCInfo",
    "PIDState",
    "RecedingHorizon",
    "Problem",
    "Stabiliser",
    "TrackingPolicy",
    "dlqr",
    "finite_horizon",
    "gains_for_bandwidth",
    "horizon_problem",
    "load_problem",
    "lqr",
    "reach_problem",
    "solve",
    "state_goal_problem",
    "swingup_problem",
    "tvlqr",
    "unicycle_problem",
    "wrap_angle",
]
