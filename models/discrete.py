"""Discrete-time dynamics x+ = f(x, u) and their exact Jacobians.

For an arm, x = [q, v] [nx = nq + nv], u [nu] the actuator torques, and
a = ABA(q, v, B u - D v) with the arm's actuation matrix B [nv, nu] and joint
damping D (``models.arm``): nu < nv for an underactuated arm, and the
URDF's damping is in the dynamics, their Jacobians and the compiled rollouts.

semi_implicit_euler (default; Crocoddyl's IntegratedActionModelEuler)::

    v+ = v + dt a,    q+ = q + dt v+

rk4 (``ArmDynamicsRK4``): classic 4-stage Runge-Kutta on xdot = F(x, u) =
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
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from armstack.models import _kernels, _numerics, _rbd_kernels
from armstack.models.checks import expect_finite, expect_option, expect_positive, expect_shape, expect_vector
from armstack.models.errors import ShapeError

INTEGRATORS = ("semi_implicit_euler", "rk4")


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

    def frame_index(self, frame: str) -> int:
        """Row of ``frame`` in p and J."""
        return self.frames.index(frame)


def _unfinished(traj: Trajectory, k: int) -> None:
    """Mark a rollout that stopped at knot k as non-finite from there on."""
    traj.xs[k + 2:] = np.nan
    traj.us[k + 1:] = np.nan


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
                _unfinished(out, k)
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
                    traj.p[j, k], traj.J[j, k] = arm.frame_translation_and_jacobian(traj.xs[k, :nq], frame)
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


# Largest dt·lambda on the negative real axis for which each integrator is
# stable: semi-implicit Euler v+ = (1 - dt lambda) v on a pure damping mode;
# classic RK4's stability region reaches -2.785.
_DAMPING_STABILITY = {"semi_implicit_euler": 2.0, "rk4": 2.785}


def damping_rate(arm, q=None) -> tuple[float, np.ndarray]:
    """(lambda [1/s], eigenvector [nv]): the fastest decay rate of the joint
    damping, the largest eigenvalue of M(q)^-1 D (q default the reference posture)."""
    import scipy.linalg

    M = arm.mass_matrix(arm.reference_q if q is None else q)
    lam, vec = scipy.linalg.eigh(np.diag(arm.damping), M)
    return float(lam[-1]), vec[:, -1]


def check_damping_step(arm, dt: float, integrator: str) -> None:
    """Warn (``DampingWarning``) when the arm's joint damping makes the
    explicit step unstable: dt times the fastest damping rate (``damping_rate``,
    at the reference posture) beyond the integrator's stability limit on the
    negative real axis.  The warning names the joints of that mode."""
    import warnings

    from armstack.models.errors import DampingWarning

    lam, vec = damping_rate(arm)
    limit = _DAMPING_STABILITY[integrator]
    if dt * lam < limit:
        return
    weight = np.abs(vec) * np.sqrt(arm.damping)
    joints = [arm.joint_names[i] for i in np.argsort(-weight) if weight[i] >= 0.1 * weight.max()]
    warnings.warn(
        f"{arm.name}: dt = {dt!r} s is too coarse for its URDF joint damping: the damping of "
        + ", ".join(f"{j!r} ({arm.damping[arm.joint_names.index(j)]:g} N·m·s/rad)" for j in joints)
        + f" decays at {lam:.4g} 1/s, and {integrator} is unstable for dt·lambda >= {limit:g} "
        f"(here {dt * lam:.3g}); use dt < {limit / lam:.3g} s, or load the arm with joint_damping=False "
        "(on the plant too)", DampingWarning, stacklevel=4)


class ArmDynamics(DiscreteDynamicsBase):
    """The discretised arm: x = [q, v], u [nu] the actuator torques (joint
    torque B u - D v: actuation matrix and URDF damping), semi-implicit Euler
    (``integrator="rk4"`` gives an ``ArmDynamicsRK4``).  A dt too coarse for
    the damping (``check_damping_step``) warns with a ``DampingWarning``.

    Holds its own Pinocchio ``Data`` (not shared with the ``Arm``), so one
    instance per thread.

    Args:
        arm: a ``models.Arm``.
        dt: time step (s), finite and > 0.
        integrator: "semi_implicit_euler" or "rk4".
    """

    integrator = "semi_implicit_euler"

    def __new__(cls, arm=None, dt: float = 0.01, integrator: str = "semi_implicit_euler"):
        if cls is ArmDynamics and expect_option(integrator, INTEGRATORS, "integrator") == "rk4":
            cls = ArmDynamicsRK4
        return super().__new__(cls)

    def __init__(self, arm, dt: float, integrator: str | None = None):
        expect_option(self.integrator if integrator is None else integrator, (self.integrator,), "integrator")
        self.arm = arm
        self.dt = expect_positive(dt, "dt")
        self.model = arm.model
        self.data = arm.model.createData()
        n = arm.nv
        self.nq, self.nv, self.nx, self.nu = arm.nq, n, arm.nq + n, arm.nu
        self.u_lower = -arm.torque_limits
        self.u_upper = arm.torque_limits
        # tau = B u - D v (``_kernels.joint_torque``); "plain": tau = u.
        self._act = np.array(arm.actuated_index, dtype=np.int64)
        self._damping = np.array(arm.damping, dtype=float)
        self._plain = arm.nu == n and not self._damping.any()
        self._tau_buf = np.zeros(n)
        if self._damping.any():
            check_damping_step(arm, self.dt, self.integrator)
        # Views into the Data fields computeABADerivatives writes; they stay
        # valid for the life of self.data, and are copied before being kept.
        self._da_dq, self._da_dv, self._da_du = self.data.ddq_dq, self.data.ddq_dv, self.data.Minv
        self._x_shape, self._u_shape = (self.nx,), (self.nu,)
        self._eye = np.eye(n)
        # Scratch of the fused trajectory passes: one Data for ABA (and its
        # derivatives), one for the gravity torque.
        self._tdata = arm.model.createData()
        self._gdata = arm.model.createData()
        # The model's parameters for the compiled rollout (None: a joint it
        # does not handle, and rollouts call Pinocchio knot by knot).
        self._rb = arm._rigid_body_arrays()

    def __repr__(self) -> str:
        return f"ArmDynamics({self.arm.name!r}, dt={self.dt}, integrator={self.integrator!r})"

    # ---------------------------------------------------- semi-implicit Euler
    def _tau(self, x, u):
        """The joint torque [nv] = B u - D v (u itself for a plain arm); a
        scratch array that the next call overwrites."""
        if self._plain:
            return u
        _kernels.joint_torque(self._act, self._damping, x[self.nq:], u, self._tau_buf)
        return self._tau_buf

    def _fast(self, x, u) -> bool:
        """True when x, u are float64 vectors of the right length (the common
        case; anything else takes the checked path, which converts or raises)."""
        return (
            x.__class__ is np.ndarray
            and u.__class__ is np.ndarray
            and x.shape == self._x_shape
            and u.shape == self._u_shape
            and x.dtype == np.float64
            and u.dtype == np.float64
        )

    def step(self, x, u) -> np.ndarray:
        if not self._fast(x, u):
            return super().step(x, u)
        x_next, finite = self._step_checked(x, u)
        if not finite:
            expect_finite(x, "x")
            expect_finite(u, "u")
        return x_next

    def derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        # _fast inlined: this is the hottest call of the single-knot API.
        if not (
            x.__class__ is np.ndarray
            and u.__class__ is np.ndarray
            and x.shape == self._x_shape
            and u.shape == self._u_shape
            and x.dtype == np.float64
            and u.dtype == np.float64
        ):
            return super().derivatives(x, u)
        n = self.nq
        pin.computeABADerivatives(self.model, self.data, x[:n], x[n:], self._tau(x, u))
        fx, fu, finite = _kernels.sie_jacobians(self._da_dq, self._da_dv, self._da_du, self._act, self._damping,
                                                self.dt, x, u)
        if not finite:
            expect_finite(x, "x")
            expect_finite(u, "u")
        return fx, fu

    def _step_checked(self, x, u):
        n = self.nq
        return _kernels.sie_update(x, pin.aba(self.model, self.data, x[:n], x[n:], self._tau(x, u)), self.dt)

    def _step(self, x, u):
        return self._step_checked(x, u)[0]

    def _derivatives(self, x, u):
        n = self.nq
        pin.computeABADerivatives(self.model, self.data, x[:n], x[n:], self._tau(x, u))
        fx, fu, _ = _kernels.sie_jacobians(self._da_dq, self._da_dv, self._da_du, self._act, self._damping,
                                           self.dt, x, u)
        return fx, fu

    def derivatives_along(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        fast = (
            xs.__class__ is np.ndarray
            and us.__class__ is np.ndarray
            and xs.dtype == np.float64
            and us.dtype == np.float64
            and us.ndim == 2
            and us.shape[1] == self.nu
            and us.shape[0] > 0
            and xs.ndim == 2
            and xs.shape[1] == self.nx
            and xs.shape[0] in (len(us), len(us) + 1)
        )
        if not fast:
            return super().derivatives_along(xs, us)
        fxs, fus, finite, _ = self._sie_along(xs[: len(us)], us)
        if not finite:
            expect_finite(xs[: len(us)], "xs")
            expect_finite(us, "us")
        return fxs, fus

    def _sie_along(self, xs, us):
        """(fxs, fus, finite, a [N, nv]): the Jacobians along the knots and the
        accelerations ``computeABADerivatives`` leaves in ``data.ddq``."""
        n, N = self.nq, len(us)
        A, B, C, a = np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n))
        cabd, model, data = pin.computeABADerivatives, self.model, self.data
        dq, dv, du = self._da_dq, self._da_dv, self._da_du
        taus = us if self._plain else self._taus(xs, us)
        for k, (q, v, u) in enumerate(zip(xs[:, :n], xs[:, n:], taus)):
            cabd(model, data, q, v, u)
            A[k] = dq
            B[k] = dv
            C[k] = du
            a[k] = data.ddq
        return (*_kernels.sie_jacobians_along(A, B, C, self._act, self._damping, self.dt, xs, us), a)

    def _taus(self, xs, us):
        """[N, nv] joint torques B u_k - D v_k (N·m) at the knots k < N = len(us)."""
        N = len(us)
        taus = -self._damping * xs[:N, self.nq:]
        taus[:, self._act] += us
        return taus

    def _derivatives_along(self, xs, us):
        fxs, fus, _, _ = self._sie_along(xs, us)
        return fxs, fus

    # ------------------------------------------------ fused trajectory passes
    def trajectory(self, N: int, frames=(), gravity: bool = False) -> Trajectory:
        traj = super().trajectory(N, frames, gravity)
        n = self.nq
        # Per-knot views, made once: the loops below pass them to Pinocchio.
        traj._q = [traj.xs[k, :n] for k in range(N + 1)]
        traj._v = [traj.xs[k, n:] for k in range(N + 1)]
        traj._u = [traj.us[k] for k in range(N)]
        # Joint torques B u_k - D v_k, written by the rollouts (``policy_knot``).
        traj._taus = np.zeros((N, self.nv))
        traj._tau = traj._u if self._plain else [traj._taus[k] for k in range(N)]
        # Each frame is placed from its parent joint's placement oMi (which
        # ABA writes in the WORLD convention, and the ABA derivatives too) and
        # its fixed offset; its Jacobian from the joint Jacobians data.J and
        # its position.  R^T is kept: a C-ordered view of Pinocchio's rotation.
        traj._anchors, joints, offsets = [], [], []
        for f in traj.frames:
            joint, offset, support = self.arm.frame_anchor(f)
            X = self._tdata.oMi[joint]
            traj._anchors.append((X.rotation.T, X.translation, offset, support))
            joints.append(joint)
            offsets.append(offset)
        traj._p_rows = [[traj.p[j, k] for k in range(N + 1)] for j in range(len(traj.frames))]
        if traj.frames:  # the first frame goes through the knot kernels themselves
            traj._first = traj._anchors[0] + (traj.p[0], traj.J[0])
        else:
            traj._first = (np.eye(3), np.zeros(3), np.zeros(3), np.zeros(self.nv, dtype=bool), np.zeros((0, 3)),
                           np.zeros((0, 3, self.nv)))
        traj._supports = np.array([a[3] for a in traj._anchors], dtype=bool).reshape(len(traj._anchors), self.nv)
        traj._dg = np.zeros((self.nv, self.nv))
        traj._frame_joint = np.array(joints, dtype=np.int64)
        traj._frame_offset = np.array(offsets, dtype=float).reshape(len(offsets), 3)
        return traj

    def rollout_policy(self, x0, us_ff, xs_ref, Ks, lower, upper, out: Trajectory) -> bool:
        """See ``DiscreteDynamicsBase.rollout_policy``: one compiled loop over
        the knots (``models._rbd_kernels.rollout_policy``): per knot the control
        law, ABA, the gravity torque and the tracked frames' positions, from
        the Pinocchio model's parameters; or, for a model with joints that
        kernel does not handle, the same loop calling Pinocchio per knot."""
        if self._rb is None:
            return self._rollout_policy_pinocchio(x0, us_ff, xs_ref, Ks, lower, upper, out)
        out.linearized = False
        out.xs[0] = x0
        n = _rbd_kernels.rollout_policy(
            *self._rb, out._frame_joint, out._frame_offset, out.xs[0], us_ff, xs_ref, Ks,
            np.array(lower, dtype=float), np.array(upper, dtype=float), self.dt,
            out.gravity, out.xs, out.us, out.p, out.g, self._act, self._damping)
        out.finite = n == out.N
        if not out.finite:
            _unfinished(out, n - 1)
        return out.finite

    def _rollout_policy_pinocchio(self, x0, us_ff, xs_ref, Ks, lower, upper, out: Trajectory) -> bool:
        """``rollout_policy`` calling Pinocchio per knot: ABA in the WORLD
        convention (which also places the joints: the tracked frames'
        positions) and the gravity torque, then a knot kernel."""
        N, model, data, gdata = out.N, self.model, self._tdata, self._gdata
        xs, us, g = out.xs, out.us, out.g
        out.linearized = False
        xs[0] = x0
        R0, t0, o0, _, p0, _ = out._first
        lower = np.array(lower, dtype=float)
        upper = np.array(upper, dtype=float)
        knot, point = _kernels.policy_knot, _kernels.frame_point
        ddq, gq, dt = data.ddq, gdata.g, self.dt
        aba, world, grav = pin.aba, pin.Convention.WORLD, pin.computeGeneralizedGravity
        qs, vs, uvs, gravity = out._q, out._v, out._tau, out.gravity
        act, damping, taus = self._act, self._damping, out._taus
        extra = [(a, out._p_rows[j]) for j, a in enumerate(out._anchors) if j > 0]
        ok = knot(-1, ddq, gq, R0, t0, o0, xs, us, p0, g, xs_ref, us_ff, Ks, lower, upper, dt, act, damping, taus)
        k = -1
        for k in range(N):
            if not ok:
                _unfinished(out, k - 1)
                break
            aba(model, data, qs[k], vs[k], uvs[k], world)
            if gravity:
                grav(model, gdata, qs[k])
            for (R, t, o, _), rows in extra:
                point(R, t, o, rows[k])
            ok = knot(k, ddq, gq, R0, t0, o0, xs, us, p0, g, xs_ref, us_ff, Ks, lower, upper, dt, act, damping,
                      taus)
        if not ok and k == N - 1:
            _unfinished(out, k)
        if ok and out.frames:
            pin.forwardKinematics(model, data, qs[N])
            for (R, t, o, _), rows in zip(out._anchors, out._p_rows):
                point(R, t, o, rows[N])
        out.finite = bool(ok)
        return out.finite

    def linearize(self, traj: Trajectory) -> None:
        """See ``DiscreteDynamicsBase.linearize``: one loop, per knot the ABA
        derivatives (which also give the joint Jacobians) and the gravity
        derivatives; the frame positions and gravity torques of the rollout
        are reused."""
        N, model, data, gdata = traj.N, self.model, self._tdata, self._gdata
        cabd, ggd = pin.computeABADerivatives, pin.computeGeneralizedGravityDerivatives
        dq, dv, Minv, JT = data.ddq_dq, data.ddq_dv, data.Minv, data.J.T
        if JT.ndim == 1:  # nv = 1: Pinocchio hands the [6, 1] Jacobian over as a [6] vector (a view still)
            JT = JT.reshape(1, 6)
        _, _, _, s0, p0, J0 = traj._first
        knot, jacs = _kernels.derivative_knot, _kernels.frame_jacobians_knot
        qs, vs, uvs, gravity = traj._q, traj._v, traj._tau, traj.gravity
        act, damping = self._act, self._damping
        if not self._plain:  # the joint torques of the current xs, us (however they were written)
            traj._taus[...] = self._taus(traj.xs, traj.us)
        dg, dgs, dt = traj._dg, traj.dg, self.dt
        extra = len(traj._anchors) > 1  # the frames after the first: one compiled call a knot
        P, supports, Jall = traj.p, traj._supports, traj.J
        if not (gravity or traj.frames):
            plain, fxs, fus = _kernels.sie_knot, traj.fxs, traj.fus
            for k in range(N):
                cabd(model, data, qs[k], vs[k], uvs[k])
                plain(k, dq, dv, Minv, act, damping, fxs, fus, dt)
        for k in range(N if (gravity or traj.frames) else 0):
            cabd(model, data, qs[k], vs[k], uvs[k])
            if gravity:
                dg = ggd(model, gdata, qs[k])
            if extra:
                jacs(JT, k, P, supports, 1, Jall)
            knot(k, dq, dv, Minv, act, damping, dg, JT, p0, s0, traj.fxs, traj.fus, J0, dgs, dt)
        if traj.frames:
            pin.computeJointJacobians(model, data, qs[N])
            jacs(JT, N, P, supports, 0, Jall)
        traj.linearized = True

    def linearize_along(self, xs, us) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As ``DiscreteDynamicsBase.linearize_along``, in one ABA-derivative
        pass: the next states use the accelerations ``computeABADerivatives``
        leaves in ``data.ddq`` (equal to ``pin.aba``'s to rounding, ~1e-12
        relative), so no separate ``step`` is taken."""
        us = self._check_us(us)
        N = len(us)
        xs = np.asarray(xs, dtype=float)
        bad_shape = N == 0 or xs.ndim != 2 or xs.shape[1] != self.nx or xs.shape[0] not in (N, N + 1)
        if self.integrator == "rk4" or bad_shape:
            return super().linearize_along(xs, us)  # RK4, or the checked path that names the bad shape
        xs = np.ascontiguousarray(expect_finite(xs[:N], "xs"))  # one kernel signature (C rows)
        n = self.nq
        if N == 1:  # one knot (an MPC window moved by one): the single-knot kernels on the Data views
            x, u = xs[0], us[0]
            pin.computeABADerivatives(self.model, self.data, x[:n], x[n:], self._tau(x, u))
            fx, fu, _ = _kernels.sie_jacobians(self._da_dq, self._da_dv, self._da_du, self._act, self._damping,
                                               self.dt, x, u)
            return fx[None], fu[None], _kernels.sie_update(x, self.data.ddq, self.dt)[0][None]
        fxs, fus, _, a = self._sie_along(xs, us)
        return fxs, fus, _numerics.sie_step_along(xs, a, self.dt)

    # ------------------------------------------------------ continuous model
    def _F(self, x, u):
        n = self.nq
        return np.concatenate((x[n:], pin.aba(self.model, self.data, x[:n], x[n:], self._tau(x, u))))

    def _F_derivatives(self, x, u):
        """Continuous Jacobians Fx [nx, nx], Fu [nx, nu] and F(x, u)."""
        n = self.nq
        dq, dv, du = pin.computeABADerivatives(self.model, self.data, x[:n], x[n:], self._tau(x, u))
        Fx = np.zeros((2 * n, 2 * n))
        Fx[:n, n:] = self._eye
        Fx[n:, :n] = dq
        Fx[n:, n:] = dv - du * self._damping
        Fu = np.zeros((2 * n, self.nu))
        Fu[n:] = du[:, self._act]
        F = np.concatenate((x[n:], self.data.ddq))
        return F, Fx, Fu

    def continuous_derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(A [nx, nx], B [nx, nu]) of xdot = F(x, u) = [v, ABA(q, v, u)]."""
        _, Fx, Fu = self._F_derivatives(expect_vector(x, self.nx, "x"), expect_vector(u, self.nu, "u"))
        return Fx, Fu


class ArmDynamicsRK4(ArmDynamics):
    """The arm discretised by classic RK4 (zero-order hold on u), with the
    exact Jacobians of the RK4 map; same interface as ``ArmDynamics``.  Its
    trajectory passes are the generic knot-by-knot ones."""

    integrator = "rk4"

    def step(self, x, u) -> np.ndarray:
        return DiscreteDynamicsBase.step(self, x, u)

    def derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        return DiscreteDynamicsBase.derivatives(self, x, u)

    def derivatives_along(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        return DiscreteDynamicsBase.derivatives_along(self, xs, us)

    _derivatives_along = DiscreteDynamicsBase._derivatives_along
    trajectory = DiscreteDynamicsBase.trajectory
    rollout_policy = DiscreteDynamicsBase.rollout_policy
    linearize = DiscreteDynamicsBase.linearize

    def _step(self, x, u):
        h = self.dt
        k1 = self._F(x, u)
        k2 = self._F(x + 0.5 * h * k1, u)
        k3 = self._F(x + 0.5 * h * k2, u)
        k4 = self._F(x + h * k3, u)
        return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)

    def _derivatives(self, x, u):
        h, I = self.dt, np.eye(self.nx)
        k1, A1, B1 = self._F_derivatives(x, u)
        dk1x, dk1u = A1, B1
        k2, A2, B2 = self._F_derivatives(x + 0.5 * h * k1, u)
        dk2x, dk2u = A2 @ (I + 0.5 * h * dk1x), A2 @ (0.5 * h * dk1u) + B2
        k3, A3, B3 = self._F_derivatives(x + 0.5 * h * k2, u)
        dk3x, dk3u = A3 @ (I + 0.5 * h * dk2x), A3 @ (0.5 * h * dk2u) + B3
        _, A4, B4 = self._F_derivatives(x + h * k3, u)
        dk4x, dk4u = A4 @ (I + h * dk3x), A4 @ (h * dk3u) + B4
        fx = I + (h / 6.0) * (dk1x + 2 * dk2x + 2 * dk3x + dk4x)
        fu = (h / 6.0) * (dk1u + 2 * dk2u + 2 * dk3u + dk4u)
        return fx, fu
