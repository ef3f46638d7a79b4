"""The controllers every task compares, with their standard tunings.

The tasks pit one family against itself on every arm: joint PD and PID with
gravity compensation, the LQR stabiliser, torque-limited MPC and, where a
plan exists, iLQR + TVLQR tracking.  About a goal x_g = [q_g, 0] with
u_g = g(q_g) (``Arm.equilibrium``) they are

    PD / PID    u = g(q) + Kp (q_g - q) - Kd v [+ Ki ∫ (q_g - q) dt], per joint,
                Kp = M_ii(q_g) ω², Kd = 2 ζ M_ii ω, Ki = ki_ratio ω Kp
    LQR         u = u_g - K (x - x_g), K the discrete LQR gain of (Q, R)
    MPC         min Σ_k |x_k - x_g|²_Q + |u_k - u_g|²_R  s.t. the linearised
                model and |u_k| <= the torque limits, over N steps
    TVLQR       u = u_k - K_k (x - x_k) along a plan (xs, us), K_k from the
                running weights (Q dt, R dt) and the terminal weight 10 Q

with Q = diag(w_q on every position, w_v on every velocity) and R = r I
(``Weights`` and the standard sets ``MOTION``, ``STIFF``, ``UPRIGHT``,
``SWING``, from ``stack.weights``).  A ``Tuning`` fixes the weights, the
PD/PID bandwidth and the rates: PD, PID, LQR and TVLQR at 1 kHz, MPC at 100 Hz (the pendulum's LQR and
TVLQR at 100 Hz).  ``blocks_for`` gives the blocks as
``{name: Entry(block, reference)}``, where the reference is what
``systems.diagram.build_closed_loop`` needs for that block (a PID's desired
state; None for a block that carries its goal).

Also here: ``torque_pulse``, the disturbance of the pulse tasks (every joint
pushed by a fraction of its limit, alternating in sign from joint to joint).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from armstack.errors import UnknownNameError
from armstack.stack import MPC, PID, Stabiliser, Weights, gains_for_bandwidth, tvlqr
from armstack.stack.weights import MOTION, STIFF, SWING, UPRIGHT
from armstack.systems import LQRController, MPCController, PIDController, TorquePulse, TrackingController

__all__ = ["ARM", "ARM_HOLD", "CONTROLLERS", "MOTION", "PENDULUM", "STIFF", "SWING", "UPRIGHT", "Entry", "Tuning",
           "Weights",
           "blocks_for", "mpc_tracker", "pid_block", "stabiliser", "torque_pulse", "tvlqr_policy", "tvlqr_tracker"]

CONTROLLERS = ("PD", "PID", "LQR", "MPC", "iLQR+TVLQR")


@dataclass(frozen=True)
class Tuning:
    """The weights and rates of one family of blocks.

    Attributes:
        weights: Q and R of LQR, MPC and TVLQR.
        omega: PD/PID closed-loop bandwidth (rad/s).
        ki_ratio: PID integral gain, Ki = ki_ratio omega Kp.
        pid_period: PD/PID period (s).
        lqr_dt: LQR design step and period (s); also the period of TVLQR
            holding a goal without a plan.
        mpc_dt: MPC step and period (s); also the step of a plan.
        mpc_horizon: MPC horizon (steps).
        mpc_backend: the MPC's QP backend ("osqp", "dense" or "auto", ``stack.mpc``).
        hold_knots: knots of the stay-put plan TVLQR tracks when there is no plan.
    """

    weights: Weights = MOTION
    omega: float = 30.0
    ki_ratio: float = 0.3
    pid_period: float = 0.001
    lqr_dt: float = 0.001
    mpc_dt: float = 0.01
    mpc_horizon: int = 20
    mpc_backend: str = "auto"
    hold_knots: int = 200


#: The arm tasks of compare.py.
ARM = Tuning()
#: An arm holding its posture (balance.py's pulse test, robustness campaigns).
ARM_HOLD = Tuning(weights=STIFF, hold_knots=300)
#: The 0.3 N·m double pendulum upright (slower PD, LQR at the plan's 100 Hz).
PENDULUM = Tuning(weights=UPRIGHT, omega=15.0, lqr_dt=0.01, hold_knots=300)


class Entry(NamedTuple):
    """A block of the catalogue and the reference ``build_closed_loop`` needs for it (or None)."""

    block: object
    reference: object


def torque_pulse(arm, fraction: float, *, start: float = 0.5, duration: float = 0.1) -> TorquePulse:
    """The pulse of the pulse tasks: joint i pushed by fraction x its torque
    limit, + on even joints and - on odd ones, over [start, start + duration) (s)."""
    signs = np.where(np.arange(arm.nv) % 2 == 0, 1.0, -1.0)
    return TorquePulse(start, duration, tuple(fraction * arm.torque_limits * signs))


def pid_block(arm, q_goal=None, *, omega: float = 30.0, zeta: float = 1.0, ki_ratio: float = 0.0,
              period: float = 0.001, name: str = "pid", **pid_options) -> PIDController:
    """Joint PD (``ki_ratio`` 0) or PID + gravity compensation, gains for the
    bandwidth ``omega`` (rad/s) from the inertia at ``q_goal`` (default the
    arm's reference posture), saturating at the arm's limits.

    ``pid_options`` go to ``stack.pid.PID`` (anti_windup, derivative, ...).
    """
    kp, ki, kd = gains_for_bandwidth(arm, q_goal, omega=omega, zeta=zeta, ki_ratio=ki_ratio)
    if ki_ratio:
        pid_options["ki"] = ki
    return PIDController(PID.for_arm(arm, period, kp=kp, kd=kd, **pid_options), name=name)


def stabiliser(dyn, q_goal, weights: Weights) -> Stabiliser:
    """LQR about the equilibrium at ``q_goal`` ([nq] rad) of the arm of ``dyn``,
    designed on (and run at the step of) ``dyn``."""
    x_g, u_g = dyn.arm.equilibrium(q_goal)
    return Stabiliser(dyn, x_g, u_g, weights.Q(dyn), weights.R(dyn))


def tvlqr_policy(dyn, xs, us, weights: Weights):
    """TVLQR along the plan (xs [N+1, nx], us [N, nu]) at the step of ``dyn``:
    running weights (Q dt, R dt), terminal weight 10 Q."""
    Q = weights.Q(dyn)
    return tvlqr(dyn, xs, us, Q * dyn.dt, weights.R(dyn) * dyn.dt, 10 * Q)


def tvlqr_tracker(dyn, xs, us, weights: Weights, **block_options) -> TrackingController:
    """A ``TrackingController`` of ``tvlqr_policy`` (period: the plan's step
    unless ``period=`` is given; ``catch=`` a stabiliser to hand over to)."""
    return TrackingController(tvlqr_policy(dyn, xs, us, weights), **block_options)


def mpc_tracker(dyn, reference, weights: Weights, *, N: int = 20,
                osqp_settings: dict | None = None, backend: str = "auto") -> MPCController:
    """Linear time-varying MPC (terminal weight 10 Q) tracking ``reference``
    = (xs [M+1, nx], us [M, nu]) at the step of ``dyn``, over N steps
    (``osqp_settings``: overrides of the MPC's OSQP settings; ``backend``: its QP backend)."""
    Q = weights.Q(dyn)
    mpc = MPC(dyn, N=N, Q=Q, R=weights.R(dyn), P=10 * Q, mode="ltv", osqp_settings=osqp_settings,
              backend=backend)
    return MPCController(mpc, reference=reference)


def blocks_for(arm, x_goal, tuning: Tuning = ARM, *, names=CONTROLLERS, plan=None) -> dict[str, Entry]:
    """The catalogue's blocks bringing ``arm`` to (and holding it at) ``x_goal``.

    Args:
        arm: the controller's ``models.Arm``.
        x_goal: [nx] goal state; its positions set the equilibrium
            (x_g, u_g) = ``arm.equilibrium(x_goal[:nq])``.
        tuning: weights and rates (``ARM``, ``ARM_HOLD``, ``PENDULUM`` or your own).
        names: which blocks, in this order, from ``CONTROLLERS``.
        plan: (xs [N+1, nx], us [N, nu]) at ``tuning.mpc_dt`` for
            "iLQR+TVLQR" to track at the plan's rate; None: TVLQR holds x_g
            along a stay-put plan of ``tuning.hold_knots`` knots, at the LQR's rate.

    Returns:
        {name: Entry(block, reference)}: PD and PID take x_g as their
        reference; LQR, MPC and TVLQR carry their goal (reference None).

    Raises:
        UnknownNameError: a name that is not in ``CONTROLLERS``.
    """
    unknown = [n for n in names if n not in CONTROLLERS]
    if unknown:
        raise UnknownNameError(f"controller {unknown[0]!r}: expected one of {', '.join(CONTROLLERS)}")
    t, w = tuning, tuning.weights
    q_goal = np.asarray(x_goal, dtype=float)[: arm.nq]
    x_g, u_g = arm.equilibrium(q_goal)
    q_g = x_g[: arm.nq]
    dyns = {}

    def dyn(dt):  # one dynamics object per step
        return dyns.setdefault(dt, arm.discretize(dt))

    def make(name):
        if name == "PD":
            return Entry(pid_block(arm, q_g, omega=t.omega, period=t.pid_period), x_g)
        if name == "PID":
            return Entry(pid_block(arm, q_g, omega=t.omega, ki_ratio=t.ki_ratio, period=t.pid_period), x_g)
        if name == "LQR":
            return Entry(LQRController(Stabiliser(dyn(t.lqr_dt), x_g, u_g, w.Q(arm), w.R(arm))), None)
        if name == "MPC":
            mpc = MPC(dyn(t.mpc_dt), N=t.mpc_horizon, Q=w.Q(arm), R=w.R(arm), x_goal=x_g, u_goal=u_g,
                      backend=t.mpc_backend)
            return Entry(MPCController(mpc), None)
        if plan is not None:
            return Entry(tvlqr_tracker(dyn(t.mpc_dt), *plan, w), None)
        N = t.hold_knots
        stay = (np.tile(x_g, (N + 1, 1)), np.tile(u_g, (N, 1)))
        return Entry(tvlqr_tracker(dyn(t.mpc_dt), *stay, w, period=t.lqr_dt), None)

    return {name: make(name) for name in names}
