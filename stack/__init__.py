"""armstack.stack: control algorithms (numpy, scipy, osqp; never pydrake).

Conventions, shared by every public API:

* State ``x = [q, v]`` [nx], control ``u = tau`` [nu] (N·m).
* Arrays are time-first: ``xs [N+1, nx]``, ``us [N, nu]``, gains ``Ks [N, nu, nx]``.
* One feedback convention: ``u = u_ref - K @ (x - x_ref)`` (as Drake and
  python-control).  iLQR works with ``du = k + K dx`` inside and converts at its
  boundary.

The face: PID/PD (``PID``), LQR (``lqr``, ``dlqr``, ``finite_horizon``,
``tvlqr``, ``Stabiliser``), iLQR (``solve_ilqr``, which is ``stack.ilqr.solve``,
on a ``Problem`` from ``load_problem`` or the builders), MPC (``MPC``) and
nonlinear MPC (``NonlinearMPC``), the constraint descriptions they take
(``VelocityBounds``, ``HalfSpace``, ``SphereClearance`` of ``Sphere``
obstacles, on points ``ArmPoint``; ``Clearance`` between the arm's collision
geometry and a ``models.scene.Scene``; stacked by ``ConstraintSet``), the
diagonal cost ``Weights``, the MPC's task-space objective ``FrameTarget``,
its joint acceleration bounds ``AccelerationBounds`` and the unicycle's ``DriveToGoal``.  Cost terms,
QP backends and metrics are imported from their modules (``stack.costs``,
``stack.qp``, ``stack.metrics``); the receding-horizon problem record and
protocol (``HorizonProblem``, ``horizon_problem``, ``RecedingHorizon``) are here.
"""

from armstack.stack.acceleration import AccelerationBounds
from armstack.stack.constraints import ArmPoint, Clearance, ConstraintSet, HalfSpace, Sphere, SphereClearance, VelocityBounds, arm_points
from armstack.stack.drive import DriveToGoal, wrap_angle
from armstack.stack.horizon import HorizonProblem, RecedingHorizon, horizon_problem
from armstack.stack.ilqr import ILQRResult
from armstack.stack.ilqr import solve as solve_ilqr
from armstack.stack.lqr import Stabiliser, TrackingPolicy, dlqr, finite_horizon, lqr, tvlqr
from armstack.stack.mpc import MPC, MPCInfo
from armstack.stack.nmpc import NMPCInfo, NonlinearMPC
from armstack.stack.pid import PID, PIDState, gains_for_bandwidth
from armstack.stack.problem import Problem, load_problem, reach_problem, state_goal_problem, swingup_problem, unicycle_problem
from armstack.stack.task import FrameTarget
from armstack.stack.weights import Weights

__all__ = [
    "MPC",
    "PID",
    "AccelerationBounds",
    "ArmPoint",
    "Clearance",
    "ConstraintSet",
    "DriveToGoal",
    "FrameTarget",
    "HalfSpace",
    "HorizonProblem",
    "ILQRResult",
    "MPCInfo",
    "NMPCInfo",
    "NonlinearMPC",
    "PIDState",
    "RecedingHorizon",
    "Problem",
    "Sphere",
    "SphereClearance",
    "Stabiliser",
    "TrackingPolicy",
    "VelocityBounds",
    "Weights",
    "arm_points",
    "dlqr",
    "finite_horizon",
    "gains_for_bandwidth",
    "horizon_problem",
    "load_problem",
    "lqr",
    "reach_problem",
    "solve_ilqr",
    "state_goal_problem",
    "swingup_problem",
    "tvlqr",
    "unicycle_problem",
    "wrap_angle",
]
