"""The discretised arm: x+ = f(x, u) with x = [q, v] and its exact Jacobians.

u [nu] are the actuator torques, and the joint torque is B u - D v (the arm's
actuation matrix B [nv, nu] and URDF damping D, ``models.arm``); see
``models.discrete`` for the two integrators and the trajectory interface.

``ArmDynamicsEuler`` (semi-implicit Euler, the default),
``ArmDynamicsConstantAcceleration`` (the acceleration held over the step) and
``ArmDynamicsRK4`` (classic RK4) share ``ArmDynamicsBase``: the model, the joint torque and the
continuous dynamics F(x, u) = [v, ABA(q, v, B u - D v)] with its Jacobians.
The Euler arm has fast single-knot paths and fused trajectory passes (a
compiled rollout, ``models._rbd_kernels.rollout_policy``, on the arm's
``CompiledModel``; per-knot Pinocchio loops with compiled knot kernels,
``models._kernels``); the RK4 arm uses the generic knot-by-knot passes of
``DiscreteDynamicsBase``.  ``ArmDynamics(arm, dt, integrator)`` (and
``Arm.discretize``) makes the one the integrator names.
"""

from __future__ import annotations


import numpy as np
import pinocchio as pin

from armstack.models import _kernels, _numerics, _rbd_derivatives, _rbd_kernels
from armstack.models.checks import expect_finite, expect_option, expect_positive, expect_vector
from armstack.models.discrete import INTEGRATORS, DiscreteDynamicsBase, EulerScratch, Trajectory
from armstack.models.damping import check_damping_step, damping_rate

__all__ = ["ArmDynamics", "ArmDynamicsBase", "ArmDynamicsConstantAcceleration", "ArmDynamicsEuler", "ArmDynamicsRK4", "EulerScratch",
           "check_damping_step", "damping_rate"]


class ArmDynamicsBase(DiscreteDynamicsBase):
    """What the discretised arms share: x = [q, v], u [nu] the actuator
    torques (joint torque B u - D v: actuation matrix and URDF damping), the
    continuous model and its Jacobians.  A dt too coarse for the damping
    (``check_damping_step``) warns with a ``DampingWarning``.

    Holds its own Pinocchio ``Data`` (not shared with the ``Arm``), so one
    instance per thread.

    Args:
        arm: a ``models.Arm``.
        dt: time step (s), finite and > 0.
        integrator: the subclass's own (``integrator``), or None.
    """

    integrator: str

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

    def __repr__(self) -> str:
        return f"ArmDynamics({self.arm.name!r}, dt={self.dt}, integrator={self.integrator!r})"

    def _tau(self, x, u):
        """The joint torque [nv] = B u - D v (u itself for a plain arm); a
        scratch array that the next call overwrites."""
        if self._plain:
            return u
        _kernels.joint_torque(self._act, self._damping, x[self.nq:], u, self._tau_buf)
        return self._tau_buf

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



class ArmDynamicsEuler(ArmDynamicsBase):
    """The arm discretised by semi-implicit Euler (Crocoddyl's
    IntegratedActionModelEuler): v+ = v + dt a, q+ = q + dt v+, with its exact
    Jacobians, fast single-knot paths and fused trajectory passes."""

    integrator = "semi_implicit_euler"
    #: q+ = q + dt (blend v+ + (1 - blend) v) in the compiled rollout.
    _blend = 1.0

    def __init__(self, arm, dt: float, integrator: str | None = None):
        super().__init__(arm, dt, integrator)
        # Scratch of the fused trajectory passes: one Data for ABA (and its
        # derivatives), one for the gravity torque.
        self._tdata = arm.model.createData()
        self._gdata = arm.model.createData()
        # The model's parameters for the compiled rollout (None: a joint it
        # does not handle, and rollouts call Pinocchio knot by knot).
        self._rb = arm.compiled.rigid_body
        self._nsub = None if self._rb is None else _rbd_derivatives.subtree_sizes(self._rb.parent)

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
        accelerations, in one compiled call (``models._rbd_derivatives``, what
        ``computeABADerivatives`` gives knot by knot), or, for a model the
        kernels do not take or a knot they cannot (a mass matrix not positive
        definite, a non-finite result), Pinocchio's knot by knot."""
        n, N = self.nq, len(us)
        taus = us if self._plain else self._taus(xs, us)
        compiled = self._compiled_derivatives(xs, taus)
        if compiled is not None:
            return (*self._sie_jacobians(*compiled[:3], xs, us), compiled[3])
        A, B, C, a = np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n))
        cabd, model, data = pin.computeABADerivatives, self.model, self.data
        dq, dv, du = self._da_dq, self._da_dv, self._da_du
        for k, (q, v, u) in enumerate(zip(xs[:, :n], xs[:, n:], taus)):
            cabd(model, data, q, v, u)
            A[k] = dq
            B[k] = dv
            C[k] = du
            a[k] = data.ddq
        return (*self._sie_jacobians(A, B, C, xs, us), a)

    def _sie_jacobians(self, A, B, C, xs, us):
        """(fxs, fus, finite) of the step from the ABA derivatives A, B, C [N, n, n] (new arrays)."""
        N, nx = len(A), self.nx
        fxs, fus = np.empty((N, nx, nx)), np.empty((N, nx, self.nu))
        finite = _kernels.sie_jacobians_along(A, B, C, self._act, self._damping, self.dt, xs, us, fxs, fus)
        return fxs, fus, finite

    def _compiled_derivatives(self, xs, taus, qdd=None):
        """(dqdd/dq, dqdd/dv, M^-1 [K, n, n], qdd [K, n]) at the K states xs and
        joint torques taus [K, n] in one compiled call (``_rbd_derivatives``;
        ``qdd``: their accelerations, already known, e.g. a rollout's), or
        None: a model the kernels do not take, or a knot they cannot."""
        rb, n, K = self._rb, self.nq, len(taus)
        if rb is None:
            return None
        A, B, C = np.empty((K, n, n)), np.empty((K, n, n)), np.empty((K, n, n))
        a = np.empty((K, n)) if qdd is None else qdd
        ok = _rbd_derivatives.aba_derivatives_along(
            rb.parent, rb.R_place, rb.p_place, rb.axis, rb.kind, rb.inertia, rb.armature, rb.gravity, self._nsub,
            np.ascontiguousarray(xs[:K, :n]), np.ascontiguousarray(xs[:K, n:]), np.ascontiguousarray(taus, dtype=float),
            qdd is not None, a, A, B, C)
        return (A, B, C, a) if ok else None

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
        traj.scratch = self._scratch(traj)
        return traj

    def _scratch(self, traj: Trajectory) -> EulerScratch:
        N, n, nv = traj.N, self.nq, self.nv
        # Each frame is placed from its parent joint's placement oMi (which
        # ABA writes in the WORLD convention, and the ABA derivatives too) and
        # its fixed offset; its Jacobian from the joint Jacobians data.J and
        # its position.  R^T is kept: a C-ordered view of Pinocchio's rotation.
        anchors = []
        for f in traj.frames:
            a = self.arm.compiled.anchor(self.arm.frame_id(f))
            X = self._tdata.oMi[a.joint]
            anchors.append((X.rotation.T, X.translation, a.offset, a.support, a.joint))
        u = [traj.us[k] for k in range(N)]
        taus = np.zeros((N, nv))
        if anchors:  # the first frame goes through the knot kernels themselves
            first = anchors[0][:4] + (traj.p[0], traj.J[0])
        else:
            first = (np.eye(3), np.zeros(3), np.zeros(3), np.zeros(nv, dtype=bool), np.zeros((0, 3)),
                     np.zeros((0, 3, nv)))
        return EulerScratch(
            q=[traj.xs[k, :n] for k in range(N + 1)],
            v=[traj.xs[k, n:] for k in range(N + 1)],
            u=u,
            taus=taus,
            tau=u if self._plain else [taus[k] for k in range(N)],
            anchors=[a[:4] for a in anchors],
            p_rows=[[traj.p[j, k] for k in range(N + 1)] for j in range(len(traj.frames))],
            first=first,
            supports=np.array([a[3] for a in anchors], dtype=bool).reshape(len(anchors), nv),
            dg=np.zeros((nv, nv)),
            frame_joint=np.array([a[4] for a in anchors], dtype=np.int64),
            frame_offset=np.array([a[2] for a in anchors], dtype=float).reshape(len(anchors), 3),
            qdd=np.zeros((N, nv)),
            rolled_xs=np.zeros_like(traj.xs),
            rolled_us=np.zeros_like(traj.us),
            rolled=np.zeros(1, dtype=bool),
        )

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
        sc = out.scratch
        n = _rbd_kernels.rollout_policy(
            *self._rb, sc.frame_joint, sc.frame_offset, out.xs[0], us_ff, xs_ref, Ks,
            np.array(lower, dtype=float), np.array(upper, dtype=float), self.dt,
            out.gravity, out.xs, out.us, out.p, out.g, self._act, self._damping, self._blend, sc.qdd)
        out.finite = n == out.N
        sc.rolled[0] = out.finite
        if out.finite:
            sc.rolled_xs[...] = out.xs
            sc.rolled_us[...] = out.us
        if not out.finite:
            out.mark_unfinished(n - 1)
        return out.finite

    def _rollout_policy_pinocchio(self, x0, us_ff, xs_ref, Ks, lower, upper, out: Trajectory) -> bool:
        """``rollout_policy`` calling Pinocchio per knot: ABA in the WORLD
        convention (which also places the joints: the tracked frames'
        positions) and the gravity torque, then a knot kernel."""
        N, model, data, gdata = out.N, self.model, self._tdata, self._gdata
        xs, us, g = out.xs, out.us, out.g
        out.linearized = False
        out.scratch.rolled[0] = False
        xs[0] = x0
        R0, t0, o0, _, p0, _ = out.scratch.first
        lower = np.array(lower, dtype=float)
        upper = np.array(upper, dtype=float)
        knot, point = _kernels.policy_knot, _kernels.frame_point
        ddq, gq, dt = data.ddq, gdata.g, self.dt
        aba, world, grav = pin.aba, pin.Convention.WORLD, pin.computeGeneralizedGravity
        qs, vs, uvs, gravity = out.scratch.q, out.scratch.v, out.scratch.tau, out.gravity
        act, damping, taus = self._act, self._damping, out.scratch.taus
        extra = [(a, out.scratch.p_rows[j]) for j, a in enumerate(out.scratch.anchors) if j > 0]
        ok = knot(-1, ddq, gq, R0, t0, o0, xs, us, p0, g, xs_ref, us_ff, Ks, lower, upper, dt, act, damping, taus)
        k = -1
        for k in range(N):
            if not ok:
                out.mark_unfinished(k - 1)
                break
            aba(model, data, qs[k], vs[k], uvs[k], world)
            if gravity:
                grav(model, gdata, qs[k])
            for (R, t, o, _), rows in extra:
                point(R, t, o, rows[k])
            ok = knot(k, ddq, gq, R0, t0, o0, xs, us, p0, g, xs_ref, us_ff, Ks, lower, upper, dt, act, damping,
                      taus)
        if not ok and k == N - 1:
            out.mark_unfinished(k)
        if ok and out.frames:
            pin.forwardKinematics(model, data, qs[N])
            for (R, t, o, _), rows in zip(out.scratch.anchors, out.scratch.p_rows):
                point(R, t, o, rows[N])
        out.finite = bool(ok)
        return out.finite

    def linearize(self, traj: Trajectory) -> None:
        """See ``DiscreteDynamicsBase.linearize``: in compiled calls over all
        knots (``_linearize_compiled``) where the kernels take the model; else
        one loop, per knot Pinocchio's ABA derivatives (which also give the
        joint Jacobians) and gravity derivatives.  The frame positions and
        gravity torques of the rollout are reused."""
        if self._rb is not None and self._linearize_compiled(traj):
            return
        N, model, data, gdata = traj.N, self.model, self._tdata, self._gdata
        cabd, ggd = pin.computeABADerivatives, pin.computeGeneralizedGravityDerivatives
        dq, dv, Minv, JT = data.ddq_dq, data.ddq_dv, data.Minv, data.J.T
        if JT.ndim == 1:  # nv = 1: Pinocchio hands the [6, 1] Jacobian over as a [6] vector (a view still)
            JT = JT.reshape(1, 6)
        _, _, _, s0, p0, J0 = traj.scratch.first
        knot, jacs = _kernels.derivative_knot, _kernels.frame_jacobians_knot
        qs, vs, uvs, gravity = traj.scratch.q, traj.scratch.v, traj.scratch.tau, traj.gravity
        act, damping = self._act, self._damping
        if not self._plain:  # the joint torques of the current xs, us (however they were written)
            traj.scratch.taus[...] = self._taus(traj.xs, traj.us)
        dg, dgs, dt = traj.scratch.dg, traj.dg, self.dt
        extra = len(traj.scratch.anchors) > 1  # the frames after the first: one compiled call a knot
        P, supports, Jall = traj.p, traj.scratch.supports, traj.J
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

    def _linearize_compiled(self, traj: Trajectory) -> bool:
        """``linearize`` in compiled calls: on a rolled-out trajectory one
        (``_rbd_derivatives.sie_linearize_along``: the ABA derivatives of every
        knot at the rollout's accelerations, the step's Jacobians and the
        tracked frames'), else three (``_compiled_derivatives``,
        ``_kernels.sie_jacobians_along``, ``Arm.frames_along``); then the gravity
        derivatives (``_rbd_derivatives.gravity_derivatives_along``).  False
        (traj not marked linearized) where the ABA-derivative kernel cannot take a knot."""
        N, n, rb = traj.N, self.nq, self._rb
        xs, us, sc = traj.xs, traj.us, traj.scratch
        # the rollout's accelerations, where xs and us are still what it rolled out
        same = _kernels.same_entries
        qdd = sc.qdd if sc.rolled[0] and same(sc.rolled_xs, xs) and same(sc.rolled_us, us) else None
        taus = us if self._plain else self._taus(xs, us)
        qs = np.ascontiguousarray(xs[:, :n])
        if qdd is not None:  # the usual case, in one call: the step's Jacobians and the frames' together
            if not _rbd_derivatives.sie_linearize_along(
                    *rb, self._nsub, qs, np.ascontiguousarray(xs[:N, n:]), np.ascontiguousarray(taus, dtype=float),
                    qdd, self._act, self._damping, self.dt, sc.frame_joint, sc.frame_offset, sc.supports, traj.fxs,
                    traj.fus, traj.J):
                return False
        else:
            compiled = self._compiled_derivatives(xs[:N], taus)
            if compiled is None:
                return False
            A, B, C, _ = compiled
            _kernels.sie_jacobians_along(A, B, C, self._act, self._damping, self.dt, xs[:N], us, traj.fxs, traj.fus)
            if traj.frames:
                traj.J[...] = self.arm.frames_along(qs, traj.frames, jacobian=True)[1].transpose(1, 0, 2, 3)
        if traj.gravity:
            _rbd_derivatives.gravity_derivatives_along(rb.parent, rb.R_place, rb.p_place, rb.axis, rb.kind, rb.inertia,
                                                       rb.gravity, self._nsub, qs[:N], traj.dg)
        traj.linearized = True
        return True

    def linearize_along(self, xs, us) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As ``DiscreteDynamicsBase.linearize_along``, in one ABA-derivative
        pass: the next states use the accelerations ``computeABADerivatives``
        leaves in ``data.ddq`` (equal to ``pin.aba``'s to rounding, ~1e-12
        relative), so no separate ``step`` is taken."""
        us = self._check_us(us)
        N = len(us)
        xs = np.asarray(xs, dtype=float)
        bad_shape = N == 0 or xs.ndim != 2 or xs.shape[1] != self.nx or xs.shape[0] not in (N, N + 1)
        if bad_shape:
            return super().linearize_along(xs, us)  # the checked path, which names the bad shape
        xs = np.ascontiguousarray(expect_finite(xs[:N], "xs"))  # one kernel signature (C rows)
        n = self.nq
        if N == 1 and self._rb is None:  # one knot (an MPC window moved by one): the single-knot kernels on the Data views
            x, u = xs[0], us[0]
            pin.computeABADerivatives(self.model, self.data, x[:n], x[n:], self._tau(x, u))
            fx, fu, _ = _kernels.sie_jacobians(self._da_dq, self._da_dv, self._da_du, self._act, self._damping,
                                               self.dt, x, u)
            return fx[None], fu[None], _kernels.sie_update(x, self.data.ddq, self.dt)[0][None]
        fxs, fus, _, a = self._sie_along(xs, us)
        return fxs, fus, _numerics.sie_step_along(xs, a, self.dt)


class ArmDynamicsConstantAcceleration(ArmDynamicsEuler):
    """The arm discretised with its acceleration held over the step:

        v+ = v + dt a,    q+ = q + dt (v + v+) / 2 = q + dt v + dt²/2 a,

    a = ABA(q, v, B u - D v) at the start of the step: the exact step of a
    held acceleration, where semi-implicit Euler (q+ = q + dt v+) puts the
    whole velocity change into the position and so leads it by dt²/2 a every
    step.  Under a zero-order-held torque on a finely integrated plant the
    predicted positions are off by O(dt³) a step instead of O(dt²): a braking
    plan of an MPC at dt = 10 ms stops where it says (``docs/mpc.md``).  Same
    cost as semi-implicit Euler: its step, Jacobians and batched passes with a
    linear correction (q+ = q+_SIE - dt/2 (v+ - v), and the same on the
    Jacobians' position rows), the compiled policy rollout with its position
    update; iLQR's backward pass is the generic one (the structured one is
    semi-implicit Euler's)."""

    integrator = "constant_acceleration"
    _blend = 0.5

    def _correct(self, fx, fu):
        """Semi-implicit Euler Jacobians [(K,) nx, nx], [(K,) nx, nu] (fresh
        C-contiguous arrays) -> this step's, in place
        (``_kernels.constant_acceleration_jacobians``)."""
        if fx.ndim == 2:
            _kernels.constant_acceleration_jacobians(fx[None], fu[None], self.dt)
        else:
            _kernels.constant_acceleration_jacobians(fx, fu, self.dt)
        return fx, fu

    def _held_positions(self, x_next, x):
        """Semi-implicit Euler's next states x_next [(K,) nx] from x -> this
        step's, in place: q+ -= dt/2 (v+ - v)."""
        n = self.nq
        x_next[..., :n] -= 0.5 * self.dt * (x_next[..., n:] - x[..., n:])
        return x_next

    def _step_checked(self, x, u):
        x_next, finite = super()._step_checked(x, u)
        return self._held_positions(x_next, x), finite

    def derivatives(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        return self._correct(*super().derivatives(x, u))

    def _derivatives(self, x, u):
        return self._correct(*super()._derivatives(x, u))

    def _sie_along(self, xs, us):
        fxs, fus, finite, a = super()._sie_along(xs, us)
        self._correct(fxs, fus)
        return fxs, fus, finite, a

    def linearize_along(self, xs, us) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        us = self._check_us(us)
        N = len(us)
        xs = np.asarray(xs, dtype=float)
        if N == 0 or xs.ndim != 2 or xs.shape[1] != self.nx or xs.shape[0] not in (N, N + 1):
            return DiscreteDynamicsBase.linearize_along(self, xs, us)  # the checked path, which names the bad shape
        xs = np.ascontiguousarray(expect_finite(xs[:N], "xs"))
        fxs, fus, _, a = self._sie_along(xs, us)
        return fxs, fus, self._held_positions(_numerics.sie_step_along(xs, a, self.dt), xs)

    def rollout_policy(self, x0, us_ff, xs_ref, Ks, lower, upper, out: Trajectory) -> bool:
        """The compiled rollout with this step; the generic knot-by-knot one for
        a model the compiled kernels do not take."""
        if self._rb is None:
            return DiscreteDynamicsBase.rollout_policy(self, x0, us_ff, xs_ref, Ks, lower, upper, out)
        return super().rollout_policy(x0, us_ff, xs_ref, Ks, lower, upper, out)

    def linearize(self, traj: Trajectory) -> None:
        """The fused pass of semi-implicit Euler, its Jacobians then corrected."""
        super().linearize(traj)
        _kernels.constant_acceleration_jacobians(traj.fxs, traj.fus, self.dt)


class ArmDynamicsRK4(ArmDynamicsBase):
    """The arm discretised by classic RK4 (zero-order hold on u), with the
    exact Jacobians of the RK4 map; same interface as ``ArmDynamicsEuler``.
    Its trajectory passes are the generic knot-by-knot ones."""

    integrator = "rk4"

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


def ArmDynamics(arm, dt: float, integrator: str = "semi_implicit_euler") -> ArmDynamicsBase:
    """The arm discretised with time step dt (s) by ``integrator``:
    "semi_implicit_euler" (``ArmDynamicsEuler``), "constant_acceleration"
    (``ArmDynamicsConstantAcceleration``) or "rk4" (``ArmDynamicsRK4``).

    Raises:
        UnknownNameError: another integrator, listing the valid ones.
    """
    kind = {"semi_implicit_euler": ArmDynamicsEuler, "constant_acceleration": ArmDynamicsConstantAcceleration,
            "rk4": ArmDynamicsRK4}
    return kind[expect_option(integrator, INTEGRATORS, "integrator")](arm, dt)
