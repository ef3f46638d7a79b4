"""Discrete-time dynamics x+ = f(x, u) and their exact Jacobians.

For an arm, x = [q, v] [nx = nq + nv], u [nu] the actuator torques, and
a = ABA(q, v, B u - D v) with the arm's actuation matrix B [nv, nu] and joint
damping D (``models.arm``): nu < nv for an underactuated arm, and the
URDF's damping is in the dynamics, their Jacobians and the compiled rollouts.

semi_implicit_euler (default; Crocoddyl's IntegratedActionModelEuler)::

    v+ = v + dt a,    q+ = q + dt v+

constant_acceleration (the acceleration held over the step: exact for a
held acceleration, where semi-implicit Euler's position leads by dt²/2 a)::

    v+ = v + dt a,    q+ = q + dt v + dt²/2 a

rk4: classic 4-stage Runge-Kutta on xdot = F(x, u) =
[v, a(q, v, u)], with u held constant over the step (zero-order hold).

Jacobians fx = df/dx [nx, nx] and fu = df/du [nx, nu] are the exact derivatives
of the discrete map, by the chain rule through the integrator from Pinocchio's
analytic ABA derivatives (``computeABADerivatives``); finite differences are for
tests only.  Trajectories are time-first: xs [N+1, nx], us [N, nu],
fxs [N, nx, nx], fus [N, nx, nu].

Trajectory optimisers roll out an affine feedback policy and linearise along
the result many times per solve; ``rollout_policy`` and ``linearize`` do that
on a ``Trajectory`` (the data, allocated once by ``trajectory``), together
with what the costs read at every knot (frame positions p_WF(q_k), gravity
torques g(q_k) and their derivatives).  For the semi-implicit Euler arm each is
one loop over the knots with one Pinocchio pass per knot: ABA (which also
places the joints) and the gravity torque in a rollout; the ABA derivatives
(which also give the joint Jacobians) and the gravity derivatives in a
linearisation, which reuses the rollout's frame positions and gravity torques.

This module holds the interface (``DiscreteDynamics``), the trajectory data
and the generic loops (``DiscreteDynamicsBase``); the arm's two
discretisations are in ``models.arm_dynamics``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from armstack.models.checks import expect_finite, expect_shape, expect_vector
from armstack.models.errors import ShapeError

INTEGRATORS = ("semi_implicit_euler", "constant_acceleration", "rk4")


@runtime_checkable
class DiscreteDynamics(Protocol):
    """What the solvers in ``stack`` need from a model.

    Attributes:
        nx, nu: state and control dimensions.
        dt: time step (s).
        u_lower, u_upper: [nu] control bounds (-inf/inf where none).
    """

    nx: int
    nu: int
    dt: float
    u_lower: np.ndarray
    u_upper: np.ndarray

    def step(self, x, u) -> np.ndarray:
        """x+ [nx]."""

    def derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(fx [nx, nx], fu [nx, nu]) at (x, u)."""

    def rollout(self, x0, us) -> np.ndarray:
        """xs [N+1, nx] from x0 [nx] under us [N, nu]."""

    def derivatives_along(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        """(fxs [N, nx, nx], fus [N, nx, nu]) at (xs[k], us[k]), k < N."""


class Trajectory:
    """The data of one trajectory of a model: states, controls, Jacobians and
    the knot quantities costs read, written in place by ``rollout_policy`` and
    ``linearize`` of the model that made it (``model.trajectory``).

    Attributes:
        N: horizon.
        xs: [N+1, nx] states, us: [N, nu] controls.
        fxs: [N, nx, nx], fus: [N, nx, nu] Jacobians (after ``linearize``).
        frames: names of the frames whose position is tracked.
        p: [len(frames), N+1, 3] world positions p_WF(q_k) (m).
        J: [len(frames), N+1, 3, nv] their derivatives dp_WF/dq (after ``linearize``).
        gravity: whether g is tracked.
        g: [N, nv] gravity torques g(q_k), k < N (N·m); [0, nv] when not tracked.
        dg: [N, nv, nv] dg/dq (after ``linearize``).
        finite: the last rollout stayed finite.
        linearized: fxs, fus, J, dg belong to the current xs, us.
        scratch: what the model that made it keeps per trajectory for its
            fused passes (``arm_dynamics.EulerScratch``), or None.
    """

    def __init__(self, N: int, nx: int, nu: int, nv: int, frames=(), gravity: bool = False):
        self.N, self.frames, self.gravity = int(N), tuple(frames), bool(gravity)
        nf = len(self.frames)
        self.xs = np.zeros((N + 1, nx))
        self.us = np.zeros((N, nu))
        self.fxs = np.zeros((N, nx, nx))
        self.fus = np.zeros((N, nx, nu))
        self.p = np.zeros((nf, N + 1, 3))
        self.J = np.zeros((nf, N + 1, 3, nv))
        self.g = np.zeros((N if gravity else 0, nv))
        self.dg = np.zeros((N if gravity else 0, nv, nv))
        self.finite = False
        self.linearized = False
        self.scratch = None

    def frame_index(self, frame: str) -> int:
        """Row of ``frame`` in p and J."""
        return self.frames.index(frame)

    def mark_unfinished(self, k: int) -> None:
        """Mark a rollout that stopped at knot k as non-finite from there on."""
        self.xs[k + 2:] = np.nan
        self.us[k + 1:] = np.nan


class DiscreteDynamicsBase:
    """Shared checks and trajectory loops for ``DiscreteDynamics`` models.

    Subclasses set ``nx, nu, dt, u_lower, u_upper`` and implement the unchecked
    kernels ``_step(x, u)`` and ``_derivatives(x, u)``; they may override
    ``_derivatives_along`` with a faster batched version, and
    ``rollout_policy``/``linearize`` with fused ones.  A model with an ``arm``
    attribute can track frame positions and gravity torques in its
    trajectories.
    """

    nx: int
    nu: int
    dt: float
    arm = None

    def step(self, x, u) -> np.ndarray:
        return self._step(expect_vector(x, self.nx, "x"), expect_vector(u, self.nu, "u"))

    def derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        return self._derivatives(expect_vector(x, self.nx, "x"), expect_vector(u, self.nu, "u"))

    def rollout(self, x0, us) -> np.ndarray:
        x0 = expect_vector(x0, self.nx, "x0")
        us = self._check_us(us)
        xs = np.empty((len(us) + 1, self.nx))
        xs[0] = x0
        for k, u in enumerate(us):
            xs[k + 1] = self._step(xs[k], u)
        return xs

    def derivatives_along(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        us = self._check_us(us)
        N = len(us)
        if N == 0:
            raise ShapeError(f"us: expected at least one control (N >= 1), got shape {us.shape}")
        xs = np.asarray(xs, dtype=float)
        if xs.ndim != 2 or xs.shape[1] != self.nx or xs.shape[0] not in (N, N + 1):
            raise ShapeError(f"xs: expected ({N + 1}, {self.nx}) or ({N}, {self.nx}), got {xs.shape}")
        expect_finite(xs[:N], "xs")
        return self._derivatives_along(xs[:N], us)

    def _check_us(self, us) -> np.ndarray:
        us = np.asarray(us, dtype=float)
        if us.ndim != 2 or us.shape[1] != self.nu:
            expect_shape(us, (len(us) if us.ndim else 0, self.nu), "us")
        return expect_finite(us, "us")

    def _derivatives_along(self, xs, us):
        N = len(us)
        fxs, fus = np.empty((N, self.nx, self.nx)), np.empty((N, self.nx, self.nu))
        for k in range(N):
            fxs[k], fus[k] = self._derivatives(xs[k], us[k])
        return fxs, fus

    # ------------------------------------------------------------ trajectories
    def trajectory(self, N: int, frames=(), gravity: bool = False) -> Trajectory:
        """Data for ``rollout_policy``/``linearize`` over N knots, tracking the
        world positions of ``frames`` and (with ``gravity``) g(q_k).

        Raises:
            UnknownNameError: a frame the arm does not have.
            ValueError: frames or gravity asked of a model without an arm.
        """
        frames = tuple(frames)
        if (frames or gravity) and self.arm is None:
            raise ValueError(f"{self!r} has no arm: it cannot track frames {frames} or gravity torques")
        for f in frames:
            self.arm.frame_id(f)
        nv = self.arm.nv if self.arm is not None else 0
        return Trajectory(N, self.nx, self.nu, nv, frames, gravity)

    def rollout_policy(self, x0, us_ff, xs_ref, Ks, lower, upper, out: Trajectory) -> bool:
        """Roll out u_k = clip(us_ff[k] + Ks[k] (x_k - xs_ref[k]), lower, upper)
        from x0 into ``out`` (xs, us and the tracked knot quantities).

        Args:
            x0: [nx]; us_ff: [N, nu]; xs_ref: [N(+1), nx]; Ks: [N, nu, nx];
            lower, upper: [nu] (may be -inf/inf).

        Returns:
            Whether the rollout stayed finite (``out.finite``); when it did
            not, ``out`` holds a partial rollout.
        """
        xs, us = out.xs, out.us
        xs[0] = x0
        out.linearized = False
        out.finite = False
        x = xs[0]
        for k in range(out.N):
            u = np.minimum(np.maximum(us_ff[k] + Ks[k] @ (x - xs_ref[k]), lower), upper)
            us[k] = u
            try:
                x = self._step(x, u)
            except ValueError:  # a non-finite state or control, named by the model
                out.mark_unfinished(k)
                return False
            xs[k + 1] = x
        if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
            return False
        self._knot_quantities(out, derivatives=False)
        out.finite = True
        return True

    def linearize(self, traj: Trajectory) -> None:
        """Jacobians (and the derivatives of the tracked knot quantities) along
        ``traj``'s rollout, written into it."""
        traj.fxs[...], traj.fus[...] = self._derivatives_along(traj.xs[: traj.N], traj.us)
        self._knot_quantities(traj, derivatives=True)
        traj.linearized = True

    def _knot_quantities(self, traj: Trajectory, derivatives: bool) -> None:
        """Frame positions and gravity torques (with derivatives) from the arm, knot by knot."""
        arm = self.arm
        if arm is None:
            return
        nq = arm.nq
        for j, frame in enumerate(traj.frames):
            for k in range(traj.N + 1):
                if derivatives:
                    traj.p[j, k], traj.J[j, k] = arm.frame_position(traj.xs[k, :nq], frame, jacobian=True)
                else:
                    traj.p[j, k] = arm.frame_position(traj.xs[k, :nq], frame)
        if traj.gravity:
            for k in range(traj.N):
                if derivatives:
                    traj.g[k], traj.dg[k] = arm.gravity_and_derivative(traj.xs[k, :nq])
                else:
                    traj.g[k] = arm.gravity(traj.xs[k, :nq])

    def linearize_along(self, xs, us) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(fxs [N, nx, nx], fus [N, nx, nu], xs_next [N, nx]): the Jacobians
        and the next states f(xs[k], us[k]), k < N (checked as ``derivatives_along``)."""
        fxs, fus = self.derivatives_along(xs, us)
        xs, us = np.asarray(xs, dtype=float), np.asarray(us, dtype=float)
        return fxs, fus, np.array([self._step(xs[k], us[k]) for k in range(len(us))])


@dataclass(frozen=True)
class EulerScratch:
    """What ``ArmDynamicsEuler``'s trajectory passes keep per trajectory
    (``Trajectory.scratch``): per-knot views made once, which the loops pass
    to Pinocchio, and the tracked frames' anchors.

    Attributes:
        q, v: [N+1] views xs[k, :nq], xs[k, nq:]; u: [N] views us[k].
        taus: [N, nv] joint torques B u_k - D v_k, written by the rollouts
            (``_kernels.policy_knot``); tau: [N] the joint torques Pinocchio
            takes (the views u for a plain arm, else rows of taus).
        anchors: per frame (R^T [3, 3] and t [3] views of its parent joint's
            placement in the passes' Data, offset p_JF [3], support [nv]).
        p_rows: per frame, [N+1] views of p[j, k].
        first: the first frame's (R^T, t, offset, support, p [N+1, 3], J [N+1, 3, nv])
            for the knot kernels (empty arrays without frames).
        supports: [nf, nv] the frames' supports; dg: [nv, nv] zeros (no gravity tracked).
        frame_joint: [nf] parent joint ids; frame_offset: [nf, 3] (the compiled rollout's).
        qdd: [N, nv] the accelerations of the last compiled rollout, of the
            states and controls rolled_xs [N+1, nx], rolled_us [N, nu]
            (rolled[0]: whether they are there); the fused linearisation
            takes them where xs, us are still those.
    """

    q: list
    v: list
    u: list
    taus: np.ndarray
    tau: list
    anchors: list
    p_rows: list
    first: tuple
    supports: np.ndarray
    dg: np.ndarray
    frame_joint: np.ndarray
    frame_offset: np.ndarray
    qdd: np.ndarray
    rolled_xs: np.ndarray
    rolled_us: np.ndarray
    rolled: np.ndarray
