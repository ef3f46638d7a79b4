"""Rigid-body dynamics of a fixed-base URDF arm, from Pinocchio.

Notation (shapes in brackets, units in parentheses):
    q [nq] joint positions (rad or m), v [nv] joint velocities, u [nu] actuator
    torques (N·m or N) on the actuated joints, a [nv] joint accelerations.

    M(q) a + C(q, v) v + g(q) = B u - D v          (manipulator equation)
    a = ABA(q, v, B u - D v)

B = ``actuation_matrix`` [nv, nu] has one unit column per actuated joint
(``actuated_joints``; default the joints the URDF's ``<transmission>`` elements
drive, or every joint when it has none), so nu < nv for an underactuated arm
(Drake's acrobot: the elbow only).  D = diag(``damping``) [nv] is the URDF's
viscous joint damping ``<dynamics damping>`` (N·m·s/rad), honoured by default,
as Drake's parser honours it in the plant (``load_arm(joint_damping=False)``
drops it on both sides, with a ``DampingWarning`` naming the joints).
Pinocchio's ``aba`` ignores ``model.damping``, so D v is subtracted from the
torque here, and its derivative -M^-1 D is added to da/dv.

armstack arms have 1-dof joints only (revolute, prismatic; continuous joints are
unbounded revolute joints), so ``nq == nv`` and ``q ⊕ dq = q + dq``.

The ``Arm`` owns one Pinocchio ``Model``, never modified after loading, and one
``Data`` as scratch for its convenience methods.  Every array it returns is a
copy: nothing aliases Pinocchio's ``data``.  Algorithms that need their own
scratch (discretised dynamics, costs) call ``arm.model.createData()``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from armstack.models import registry
from armstack.models import urdf as urdf_mod
from armstack.models.checks import expect_vector
from armstack.models.errors import (ActuationError, DampingWarning, LimitError, NonFiniteError, ShapeError,
                                    URDFError, UnknownNameError)


# URDFs shipped with armstack (models/robots/): name -> (file, torque limits of
# the actuated joints N·m, end-effector frame).  Loaded by name like a curated arm,
# kept out of ``registry.ARMS`` (they are not arms of the tuned catalogue).
BUNDLED = {
    # Drake's examples/acrobot/Acrobot.urdf (BSD-3-Clause, see robots/acrobot/LICENSE.txt):
    # the elbow alone is actuated (its <transmission>); the file gives no effort
    # limit, 20 N·m is armstack's choice for the swing-up task.
    "acrobot": ("acrobot/Acrobot.urdf", (20.0,), "lower_link"),
    # Drake's examples/pendulum/Pendulum.urdf (same licence): damping 0.1 N·m·s/rad.
    "pendulum": ("pendulum/Pendulum.urdf", (5.0,), "arm"),
}


def bundled_path(name: str) -> Path:
    """Path of a URDF armstack ships (``BUNDLED``)."""
    return Path(__file__).resolve().parent / "robots" / BUNDLED[name][0]


_UNSET = object()  # a lazily made attribute not made yet


class Arm:
    """A loaded arm: its Pinocchio model, limits and metadata.

    Use ``load_arm`` to make one.

    Attributes:
        name: the robot name it was loaded by, or the URDF file's stem.
        urdf_path: the URDF file the arm was loaded from.
        model: the Pinocchio model (locked joints removed).
        nq, nv, nu: dimensions (nu <= nv: the actuated joints).
        joint_names: names of the movable joints, in q order.
        actuated_joints: names of the actuated joints, in q order (u order).
        actuated_index: [nu] their velocity indices.
        actuation_matrix: B [nv, nu], tau = B u (one unit column per actuated joint).
        damping: [nv] viscous joint damping D (N·m·s/rad), tau_damping = -D v.
        locked_joints: joint name -> value of the joints welded at load time (those
            requested and those locked to resolve mimic couplings).
        torque_limits: [nu] symmetric limits |tau_i| <= torque_limits[i] (N·m).
        position_lower, position_upper: [nq] position limits (inf where none).
        velocity_limits: [nv] |v_i| limits (inf where none).
        ee_frame: end-effector frame name.
        reference_q: [nq] a reference posture (SRDF or curated).
        torque_limit_source: "urdf" or where the override came from.
    """

    def __init__(
        self,
        *,
        name: str,
        urdf_path: Path,
        model: pin.Model,
        locked_joints: dict[str, float],
        torque_limits: np.ndarray,
        torque_limit_source: str,
        ee_frame: str,
        reference_q: np.ndarray,
        actuated_joints=None,
        damping=None,
    ):
        self.name = name
        self.urdf_path = Path(urdf_path)
        self.model = model
        self.data = model.createData()
        self.nq, self.nv = model.nq, model.nv
        self.joint_names = tuple(model.names[i] for i in range(1, model.njoints))
        self.actuated_joints = _check_actuated(self.joint_names, actuated_joints, name)
        self.actuated_index = np.array([self.joint_names.index(j) for j in self.actuated_joints], dtype=np.int64)
        self.nu = len(self.actuated_joints)
        self.actuation_matrix = np.zeros((self.nv, self.nu))
        self.actuation_matrix[self.actuated_index, np.arange(self.nu)] = 1.0
        self.damping = np.zeros(self.nv) if damping is None else np.array(damping, dtype=float).reshape(self.nv)
        self.fully_actuated = self.nu == self.nv
        self._rb_arrays = _UNSET  # the compiled kernels' arrays of the model (``_rigid_body_arrays``)
        self._anchors = {}  # frame id -> ``frame_anchor`` (the model's tree does not change)
        self._frames_plans = {}  # frames -> the kernel's arrays for them (``_frames_plan``)
        for arr in (self.actuated_index, self.actuation_matrix, self.damping):
            arr.setflags(write=False)
        self.locked_joints = dict(locked_joints)
        self.torque_limits = np.array(torque_limits, dtype=float)
        self.torque_limits.setflags(write=False)
        self.torque_limit_source = torque_limit_source
        lo = np.array(model.lowerPositionLimit, dtype=float)
        hi = np.array(model.upperPositionLimit, dtype=float)
        # lower >= upper (the double pendulum's 0/0) and the UNBOUNDED marker of
        # continuous joints both mean "no position limit".
        none = (lo >= hi) | (np.abs(lo) >= urdf_mod.UNBOUNDED) | (np.abs(hi) >= urdf_mod.UNBOUNDED)
        self.position_lower = np.where(none, -np.inf, lo)
        self.position_upper = np.where(none, np.inf, hi)
        vel = np.array(model.velocityLimit, dtype=float)
        self.velocity_limits = np.where(vel > 0, vel, np.inf)
        for arr in (self.position_lower, self.position_upper, self.velocity_limits):
            arr.setflags(write=False)
        # Frame name -> id.  A name may be shared by a joint frame and a body
        # frame (URDF allows a joint and a link of the same name); the body or
        # operational frame wins, as it is the one a user means.
        self._frame_ids: dict[str, int] = {}
        rank = {pin.FrameType.BODY: 0, pin.FrameType.OP_FRAME: 1}
        for fid, f in enumerate(model.frames):
            best = self._frame_ids.get(f.name)
            if best is None or rank.get(f.type, 2) < rank.get(model.frames[best].type, 2):
                self._frame_ids[f.name] = fid
        self.ee_frame = self._check_frame(ee_frame)
        self.reference_q = np.array(reference_q, dtype=float)
        self.reference_q.setflags(write=False)

    # ------------------------------------------------------------------ helpers
    def __repr__(self) -> str:
        nu = "" if self.fully_actuated else f", nu={self.nu}"
        return f"Arm({self.name!r}, nq={self.nq}, nv={self.nv}{nu}, ee_frame={self.ee_frame!r})"

    def joint_torque(self, v, u) -> np.ndarray:
        """tau [nv] = B u - D v: the actuator torques u [nu] (N·m) on their
        joints, less the viscous damping at v [nv]."""
        tau = -self.damping * self._v(v)
        tau[self.actuated_index] += expect_vector(u, self.nu, "u")
        return tau

    @property
    def frame_names(self) -> list[str]:
        """All frame names of the model, in model order."""
        return list(self._frame_ids)

    def _check_frame(self, frame: str) -> str:
        if not isinstance(frame, str) or frame not in self._frame_ids:
            raise UnknownNameError(
                f"unknown frame {frame!r} on arm {self.name!r}; available frames: "
                + ", ".join(self.frame_names)
            )
        return frame

    def frame_id(self, frame: str | None = None) -> int:
        """Pinocchio id of ``frame`` (default: the end-effector frame)."""
        return self._frame_ids[self._check_frame(self.ee_frame if frame is None else frame)]

    def _q(self, q) -> np.ndarray:
        return expect_vector(q, self.nq, "q")

    def _v(self, v, name: str = "v") -> np.ndarray:
        return expect_vector(v, self.nv, name)

    @property
    def gravity_vector(self) -> np.ndarray:
        """[3] gravity acceleration in the world frame (m/s²)."""
        return np.array(self.model.gravity.linear, dtype=float)

    # ----------------------------------------------------------------- dynamics
    def gravity(self, q) -> np.ndarray:
        """g(q) [nv]: the torque that holds the arm still at q (N·m)."""
        return pin.computeGeneralizedGravity(self.model, self.data, self._q(q)).copy()

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) [nv, nv], symmetric positive definite (CRBA)."""
        M = pin.crba(self.model, self.data, self._q(q))
        # CRBA fills the upper triangle; mirror it.
        return np.triu(M) + np.triu(M, 1).T

    def bias(self, q, v) -> np.ndarray:
        """C(q, v) v + g(q) [nv] (RNEA with zero acceleration; Drake's bias
        term plus gravity: the joint damping D v is not in it)."""
        return pin.nonLinearEffects(self.model, self.data, self._q(q), self._v(v)).copy()

    def forward_dynamics(self, q, v, tau) -> np.ndarray:
        """a = ABA(q, v, B tau - D v) [nv] (rad/s²), tau [nu] the actuator
        torques (N·m; every joint's, for a fully actuated arm)."""
        q, v = self._q(q), self._v(v)
        tau = expect_vector(tau, self.nu, "tau")
        return pin.aba(self.model, self.data, q, v, self.joint_torque(v, tau)).copy()

    def inverse_dynamics(self, q, v, a) -> np.ndarray:
        """tau [nv] = RNEA(q, v, a) + D v: the joint torques (N·m) that give the
        accelerations a, damping included (B u = tau for the u that does it,
        when one exists)."""
        v = self._v(v)
        return pin.rnea(self.model, self.data, self._q(q), v, self._v(a, "a")) + self.damping * v

    def forward_dynamics_derivatives(self, q, v, tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Analytic partial derivatives of ``forward_dynamics`` (ABA
        derivatives at the joint torque B tau - D v).

        Returns:
            (da_dq [nv, nv], da_dv [nv, nv] = ABA_v - M^-1 D, da_dtau [nv, nu] = M(q)^-1 B).
        """
        q, v = self._q(q), self._v(v)
        tau = expect_vector(tau, self.nu, "tau")
        dq, dv, Minv = pin.computeABADerivatives(self.model, self.data, q, v, self.joint_torque(v, tau))
        return dq.copy(), dv - Minv * self.damping, Minv[:, self.actuated_index].copy()

    # --------------------------------------------------------------- kinematics
    def frame_position(self, q, frame: str | None = None) -> np.ndarray:
        """p_WF [3]: world position of ``frame`` (default: ee frame) at q (m)."""
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.data.oMf[fid].translation.copy()

    def frame_jacobian(self, q, frame: str | None = None) -> np.ndarray:
        """J [6, nv]: spatial Jacobian of ``frame`` at q, rows [linear; angular],
        expressed in a frame at the frame's origin aligned with the world
        (Pinocchio LOCAL_WORLD_ALIGNED), so ``J[:3] @ v`` is dp_WF/dt."""
        fid = self.frame_id(frame)
        J = pin.computeFrameJacobian(
            self.model, self.data, self._q(q), fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return np.array(J, dtype=float).reshape(6, self.nv)  # nv = 1: Pinocchio returns a [6] vector

    def gravity_and_derivative(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(g(q) [nv] (N·m), dg/dq [nv, nv]), the analytic derivative
        (``computeGeneralizedGravityDerivatives``)."""
        q = self._q(q)
        dg = pin.computeGeneralizedGravityDerivatives(self.model, self.data, q)
        return self.data.g.copy(), np.array(dg, dtype=float)

    def frame_translation_and_jacobian(self, q, frame: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(p_WF [3] (m), dp_WF/dq [3, nv]) of ``frame`` (default: ee frame):
        its world position and the translational rows of its
        LOCAL_WORLD_ALIGNED Jacobian."""
        fid = self.frame_id(frame)
        J = pin.computeFrameJacobian(self.model, self.data, self._q(q), fid,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        p = pin.updateFramePlacement(self.model, self.data, fid).translation
        return np.array(p, dtype=float), np.array(J, dtype=float).reshape(6, self.nv)[:3]

    def frames_translations_and_jacobians(self, q, frames, *, data=None) -> tuple[np.ndarray, np.ndarray]:
        """(p [n, 3] (m), dp/dq [n, 3, nv]) of several ``frames`` (names) at q in
        one kinematics pass (``computeJointJacobians`` places the joints, each
        frame's LOCAL_WORLD_ALIGNED Jacobian is then read, not recomputed).
        ``data``: a Pinocchio data of this model to work in (from
        ``make_data()``; default the arm's own)."""
        ids = [self.frame_id(f) for f in frames]
        data = self.data if data is None else data
        q = self._q(q)
        pin.computeJointJacobians(self.model, data, q)
        pin.updateFramePlacements(self.model, data)
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        P = np.array([data.oMf[i].translation for i in ids], dtype=float).reshape(len(ids), 3)
        J = np.array([np.asarray(pin.getFrameJacobian(self.model, data, i, lwa)).reshape(6, self.nv)[:3]
                      for i in ids], dtype=float).reshape(len(ids), 3, self.nv)
        return P, J

    def frames_translations(self, q, frames, *, data=None) -> np.ndarray:
        """p [n, 3] (m): world positions of several ``frames`` (names) at q (one
        forward kinematics pass; ``data`` as in ``frames_translations_and_jacobians``)."""
        ids = [self.frame_id(f) for f in frames]
        data = self.data if data is None else data
        pin.framesForwardKinematics(self.model, data, self._q(q))
        return np.array([data.oMf[i].translation for i in ids], dtype=float).reshape(len(ids), 3)

    def frames_along(self, qs, frames, *, jacobians: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """(P [K, n, 3] (m), J [K, n, 3, nv] or None): world positions of the
        ``frames`` (names) at each of the K postures qs [K, nq], and with
        ``jacobians`` their translational Jacobians dp/dq (the linear rows of
        Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian), in one compiled loop
        (``models._rbd_kernels.frame_points_along``: the joints' placements,
        then p = oR_i p_JF + op_i and the columns (oR_i a_i) x (p - op_i));
        Pinocchio's ``frames_translations_and_jacobians`` knot by knot for a
        model with a joint the kernels do not take."""
        qs = np.ascontiguousarray(np.asarray(qs, dtype=float))
        if qs.ndim != 2 or qs.shape[1] != self.nq:
            raise ShapeError(f"qs: expected shape (K, {self.nq}), got {np.shape(qs)}")
        if not np.all(np.isfinite(qs)):
            raise NonFiniteError(f"qs: expected finite joint positions, got {qs[~np.isfinite(qs).all(1)][0].tolist()!r}")
        frames = tuple(frames)
        plan = self._frames_plan(frames)
        K, n = len(qs), len(frames)
        if plan is None:  # Pinocchio, knot by knot
            data = self.make_data()
            P, J = np.zeros((K, n, 3)), (np.zeros((K, n, 3, self.nv)) if jacobians else None)
            for k, q in enumerate(qs):
                if jacobians:
                    P[k], J[k] = self.frames_translations_and_jacobians(q, frames, data=data)
                else:
                    P[k] = self.frames_translations(q, frames, data=data)
            return P, J
        from armstack.models import _rbd_kernels

        rb, fj, fo, support, scratch = plan
        P = np.empty((n, K, 3))  # the kernels' frame-major layout
        J = np.empty((K, n, 3, self.nv)) if jacobians else np.empty((1, 1, 3, self.nv))
        _rbd_kernels.frame_points_along(rb.parent, rb.R_place, rb.p_place, rb.axis, rb.kind, fj, fo, support, qs,
                                        jacobians, *scratch, P, J)
        return np.ascontiguousarray(P.transpose(1, 0, 2)), (J if jacobians else None)

    def _rigid_body_arrays(self):
        """The model's parameters for the compiled kernels
        (``models._rbd_kernels.RigidBodyArrays``; made on first use), or None
        when the model has a joint the kernels do not take."""
        if self._rb_arrays is _UNSET:
            from armstack.models import _rbd_kernels

            self._rb_arrays = _rbd_kernels.RigidBodyArrays.of(self.model)
        return self._rb_arrays

    def _frames_plan(self, frames: tuple):
        """The compiled kernel's arrays for ``frames`` (cached per tuple of
        names), or None when the model has a joint the kernels do not take."""
        cache = self._frames_plans
        if frames not in cache:
            rb = self._rigid_body_arrays()
            if rb is None:
                cache[frames] = None
            else:
                anchors = [self.frame_anchor(f) for f in frames]
                fj = np.array([a[0] for a in anchors], dtype=np.int64)
                fo = np.array([a[1] for a in anchors], dtype=float).reshape(len(frames), 3)
                support = np.array([a[2] for a in anchors], dtype=np.bool_).reshape(len(frames), self.nv)
                nj = self.model.njoints
                scratch = (np.zeros((nj, 3, 3)), np.zeros((nj, 3)), np.zeros((nj, 3, 3)), np.zeros((nj, 3)))
                cache[frames] = (rb, fj, fo, support, scratch)
        return cache[frames]

    def make_data(self):
        """A fresh Pinocchio data of this arm's model (scratch space for a user
        that must not disturb the arm's own)."""
        return self.model.createData()

    def frame_anchor(self, frame: str | None = None) -> tuple[int, np.ndarray, np.ndarray]:
        """Where ``frame`` sits on the kinematic tree, for kernels that place it
        from the joint placements: (parent joint id, p_JF [3] its fixed offset
        in the parent joint's frame (m), support [nv] bool, the velocity
        coordinates that move it)."""
        fid = self.frame_id(frame)
        cached = self._anchors.get(fid)
        if cached is None:
            f = self.model.frames[fid]
            support = np.zeros(self.nv, dtype=bool)
            for j in self.model.supports[f.parentJoint]:
                if j > 0:
                    jm = self.model.joints[j]
                    support[jm.idx_v: jm.idx_v + jm.nv] = True
            cached = self._anchors[fid] = (int(f.parentJoint), np.array(f.placement.translation, dtype=float),
                                           support)
        joint, offset, support = cached
        return joint, offset.copy(), support.copy()  # (copies: the caller may write to them)

    # ------------------------------------------------------------- discretising
    def discretize(self, dt: float, integrator: str = "semi_implicit_euler"):
        """x+ = f(x, u) with x = [q, v], u = tau; see ``models.discrete``."""
        from armstack.models.discrete import ArmDynamics

        return ArmDynamics(self, dt, integrator)

    def with_torque_limits(self, torque_limits, source: str = "override") -> "Arm":
        """The same arm with other torque limits, without loading it again.

        The Pinocchio model is shared (it is never modified); the new arm has
        its own ``data``.

        Args:
            torque_limits: [nu] limits (N·m), or one number for every joint.
            source: recorded as ``torque_limit_source``.

        Raises:
            LimitError: wrong length, negative, zero or NaN.
        """
        limits = _check_torque_limits(self.model, torque_limits, source, self.urdf_path, self.actuated_index)
        return Arm(
            name=self.name,
            urdf_path=self.urdf_path,
            model=self.model,
            locked_joints=self.locked_joints,
            torque_limits=limits,
            torque_limit_source=source,
            ee_frame=self.ee_frame,
            reference_q=self.reference_q,
            actuated_joints=self.actuated_joints,
            damping=self.damping,
        )

    def frame_positions(self, q) -> np.ndarray:
        """p_WF [len(frame_names), 3]: world position of every frame at q (m),
        in ``frame_names`` order (one forward kinematics pass)."""
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return np.array([self.data.oMf[self._frame_ids[n]].translation for n in self._frame_ids])

    def body_origins_and_coms(self, q) -> tuple[np.ndarray, np.ndarray]:
        """World positions of each moving body's origin and centre of mass at q.

        The body of joint i is everything joint i moves directly: its child
        link and the links welded to it (Pinocchio merges their inertias).

        Returns:
            (p_WJ [nv, 3], p_WC [nv, 3]) in q order (m): the joint's origin and
            the body's centre of mass.
        """
        pin.forwardKinematics(self.model, self.data, self._q(q))
        joints = range(1, self.model.njoints)
        p_WJ = np.array([self.data.oMi[i].translation for i in joints])
        p_WC = np.array([self.data.oMi[i].act(self.model.inertias[i].lever) for i in joints])
        return p_WJ, p_WC

    def equilibrium(self, q) -> tuple[np.ndarray, np.ndarray]:
        """The equilibrium at posture q: (x_g [nx] = [q, 0], u_g [nu], the
        actuator torques that hold it, B u_g = g(q), N·m), the operating point
        of LQR and MPC.  For a fully actuated arm u_g = g(q).

        Raises:
            ActuationError: g(q) loads an unactuated joint (B u = g(q) has no
                solution), naming the joints and their torques.
        """
        q = self._q(q)
        g = self.gravity(q)
        rest = np.ones(self.nv, dtype=bool)
        rest[self.actuated_index] = False
        tol = 1e-9 * max(1.0, float(np.max(np.abs(g), initial=0.0)))
        bad = rest & (np.abs(g) > tol)
        if bad.any():
            joints = ", ".join(f"{self.joint_names[i]!r} ({g[i]:.4g} N·m)" for i in np.flatnonzero(bad))
            raise ActuationError(
                f"{self.name}: q = {np.round(q, 6).tolist()} is no equilibrium: gravity loads the unactuated "
                f"joints {joints}, which no torque of the actuated joints {list(self.actuated_joints)} can hold "
                f"(B u = g(q) has no solution)")
        return np.concatenate((q, np.zeros(self.nv))), g[self.actuated_index].copy()

    def actuated_part(self, tau) -> np.ndarray:
        """B' tau [nu]: the actuated joints' entries of a joint-space vector tau [nv]."""
        return self._v(tau, "tau")[self.actuated_index].copy()


def _check_actuated(joint_names, actuated, arm_name) -> tuple[str, ...]:
    """The actuated joints, in q order: every joint for None or "all"."""
    if actuated is None or (isinstance(actuated, str) and actuated == "all"):
        return tuple(joint_names)
    if isinstance(actuated, str):
        actuated = [actuated]
    names = [str(n) for n in actuated]
    unknown = [n for n in names if n not in joint_names]
    if unknown:
        raise UnknownNameError(
            f"actuated_joints: {unknown[0]!r} is not a movable joint of {arm_name!r}; movable joints: "
            + ", ".join(joint_names))
    if len(set(names)) != len(names):
        raise UnknownNameError(f"actuated_joints: {names!r} names a joint twice")
    if not names:
        raise UnknownNameError(f"actuated_joints: expected at least one of {', '.join(joint_names)}, got none")
    return tuple(j for j in joint_names if j in names)


def _looks_like_path(s: str) -> bool:
    return s.endswith(".urdf") or "/" in s or "\\" in s or Path(s).exists()


# Substrings of the frame names example-robot-data's arms give their end
# effector (kinova "j2s6s200_end_effector", UR "tool0", xArm "link_eef", ...).
_EE_HINTS = ("end_effector", "tcp", "tool", "eef", "ee_link", "grasp")


class _Source:
    """Where an arm comes from: its URDF, SRDF and curated metadata (if any)."""

    def __init__(self, name, path, *, spec=None, srdf=None, posture=None, curated=False):
        self.name, self.path, self.spec = name, Path(path), spec
        self.srdf, self.posture, self.curated = srdf, posture, curated


def _source(name_or_urdf_path, urdf_override) -> _Source:
    key = str(name_or_urdf_path)
    by_name = not isinstance(name_or_urdf_path, Path)
    if by_name and key in BUNDLED and urdf_override is None:
        return _Source(key, bundled_path(key), curated=True)
    spec = registry.ARMS.get(key) if by_name else None
    erd = registry.erd_robots().get(key) if by_name and spec is None else None
    if spec is not None:
        robots = registry.robots_dir()
        src = _Source(spec.name, robots / spec.urdf, spec=spec, srdf=robots / spec.srdf if spec.srdf else None,
                      posture=spec.posture, curated=True)
    elif erd is not None:
        if erd.free_flyer:
            raise URDFError(
                f"robot {key!r} has a floating base: example-robot-data's {erd.loader.__name__} adds a "
                "free-flyer root joint (free_flyer = True), and armstack arms are fixed-base; "
                f"fixed-base robots: {', '.join(registry.erd_fixed_base_names())}"
            )
        if erd.urdf is None:
            raise URDFError(f"robot {key!r} is described by an SDF file ({erd.loader.sdf_filename!r}); "
                            "armstack reads URDF")
        try:
            path = erd.urdf_path()
        except OSError as exc:
            raise URDFError(f"robot {key!r}: example-robot-data has no file {erd.urdf!r}") from exc
        src = _Source(key, path, srdf=erd.srdf_path(), posture=erd.posture)
    elif _looks_like_path(key):
        if urdf_override is not None:
            raise URDFError(f"urdf={str(urdf_override)!r} needs a robot name, got the path {key!r}")
        return _Source(Path(key).stem, Path(key))
    else:
        raise UnknownNameError(
            f"unknown arm {key!r}; known arms: {', '.join(registry.registered_names())}; "
            f"shipped with armstack: {', '.join(BUNDLED)}; "
            f"example-robot-data fixed-base robots: {', '.join(registry.erd_fixed_base_names())} "
            "(or pass a path to a .urdf file)"
        )
    if urdf_override is not None:
        if not registry.urdf_agrees(src.name, urdf_override):
            raise URDFError(
                f"robot {src.name!r} and URDF {str(urdf_override)!r} disagree: {src.name!r} is "
                f"{registry.name_urdf(src.name)!r} in example-robot-data's robots folder (a copy "
                "keeps its file name)"
            )
        path = Path(urdf_override)
        if not path.is_absolute() and not path.exists() and (registry.robots_dir() / path).is_file():
            path = registry.robots_dir() / path
        src.path = path
    return src


def load_arm(
    name_or_urdf_path: str | Path,
    *,
    urdf: str | Path | None = None,
    locked_joints: dict[str, float] | None = None,
    torque_limits=None,
    ee_frame: str | None = None,
    actuated_joints=None,
    joint_damping: bool | None = None,
) -> Arm:
    """Load an arm by name, or any fixed-base URDF.

    Names are the curated arms (``models.ARMS``: "ur5", "panda", ...) and every
    fixed-base robot of example-robot-data's loader list ("kinova",
    "talos_arm", ...; see ``models.registry``).  A curated arm brings its
    metadata; another example-robot-data robot gets defaults: the URDF effort
    limits, the first frame named like an end effector ("end_effector",
    "tcp", "tool", ...) or else the last frame, and its loader's SRDF
    reference posture when it has one.

    Mimic couplings are resolved by locking (``models.urdf.mimic_locks``): a
    joint that mimics another is welded with its leader, and the joints so
    locked are listed in ``Arm.locked_joints`` with the requested ones.

    Actuation: the actuated joints are ``actuated_joints``, else the joints the
    URDF's ``<transmission>`` elements drive (those of the model: locked or
    absent joints are skipped), else every joint; u [nu] drives them through
    ``Arm.actuation_matrix``.  The Drake plant gets actuators on those joints only.

    Damping: the URDF's viscous ``<dynamics damping>`` is honoured by default,
    in the dynamics, their derivatives and the compiled rollouts, as Drake's
    parser honours it in the plant; ``joint_damping=False`` drops it on both
    sides and warns (``DampingWarning``) naming the joints; the default is
    True, except for a curated arm whose ``ArmSpec.joint_damping`` is False
    (the double pendulum, undamped as the seed's tasks and problem specs
    are), which is dropped with the same warning.  Dry friction
    (``<dynamics friction>``) is modelled on neither side.

    Inertia is checked at load: a moving link whose inertia no rigid body can
    have (``models.urdf.check_inertials``), a joint whose subtree carries no
    inertia, or a mass matrix that is not positive definite at the reference
    posture (``check_inertia``) is a ``URDFError`` naming the link.

    Args:
        name_or_urdf_path: a robot name or a URDF path (a ``Path`` is always a path).
        urdf: with a robot name, a URDF file to load in place of the name's own
            (a copy or an edit of it, with the same file name, e.g.
            ``ur5_robot.urdf`` for "ur5"); the name's metadata is kept.
            A relative path is looked up from the working folder, then in
            example-robot-data's robots folder.
        locked_joints: joint name -> value to weld; default the registry's
            (Panda fingers, Z1 gripper), none otherwise.
        torque_limits: [nu] torque limits (N·m), or one number for every joint,
            overriding the URDF's; default the registry's curated limits, else
            the URDF effort limits.
        ee_frame: end-effector frame; default as above.
        actuated_joints: names of the actuated joints (any order; u follows q
            order), or "all"; default the URDF's transmissions, else all.
        joint_damping: honour the URDF's joint damping, or drop it; default
            True (the registry's ``joint_damping`` for a curated arm).

    Raises:
        UnknownNameError: unknown arm name, locked joint, frame or actuated joint.
        URDFError: missing or malformed file, floating-base robot, a name and a
            URDF that disagree, no movable joint, unsupported joints, a mimic of
            a missing joint, a moving link with a physically invalid inertia, a
            joint that moves no inertia, a mass matrix that is not positive
            definite.
        LimitError: torque limits of the wrong length, negative, zero or NaN.
    """
    src = _source(name_or_urdf_path, urdf)
    spec, path = src.spec, src.path
    root = urdf_mod.read_urdf(path)
    where = repr(str(path))
    urdf_mod.check_arm_urdf(root, where)
    locked = dict(spec.locked_joints if (spec and locked_joints is None) else (locked_joints or {}))
    for jname, val in locked.items():
        if not np.isfinite(val):
            raise LimitError(f"locked joint {jname!r}: expected a finite value, got {val!r}")
    posture = _posture(src, root)
    locked = urdf_mod.mimic_locks(root, locked, posture, where)
    reduced_root = urdf_mod.normalized(root, locked)
    try:
        model = pin.buildModelFromXML(urdf_mod.to_string(reduced_root))
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"Pinocchio could not build a model from {str(path)!r}: {exc}") from exc
    if model.nq != model.nv:  # pragma: no cover - guarded by check_arm_urdf
        raise URDFError(f"{str(path)!r}: expected 1-dof joints only (nq == nv)")

    ref = _reference_q(model, posture)
    urdf_mod.check_inertials(reduced_root, where)
    check_inertia(model, ref, urdf_mod.child_links(reduced_root), where)

    joint_names = tuple(model.names[i] for i in range(1, model.njoints))
    if actuated_joints is None:
        driven = [j for j in urdf_mod.transmission_joints(reduced_root) if j in joint_names]
        actuated_joints = driven or None
    actuated = _check_actuated(joint_names, actuated_joints, src.name)
    act_index = np.array([joint_names.index(j) for j in actuated], dtype=np.int64)
    damping_of = urdf_mod.joint_damping(reduced_root, where)
    damping = np.array([damping_of.get(j, 0.0) for j in joint_names])
    why = "joint_damping=False"
    if joint_damping is None:
        joint_damping = spec.joint_damping if spec is not None else True
        why = f"armstack registry ({src.name}: joint_damping=False)"
    if not joint_damping and damping.any():
        import warnings

        warnings.warn(f"{src.name}: URDF joint damping dropped ({why}) on the model and the plant: "
                      + ", ".join(f"{j!r} {damping_of[j]:g} N·m·s/rad" for j in joint_names if j in damping_of),
                      DampingWarning, stacklevel=2)
        damping = np.zeros(len(joint_names))

    source = "urdf"
    bundled = BUNDLED.get(src.name) if src.curated and spec is None else None
    if torque_limits is None and spec is not None and spec.torque_limits is not None:
        torque_limits, source = spec.torque_limits, f"armstack registry ({src.name})"
        if len(torque_limits) == len(joint_names) != len(actuated):  # curated per joint: the actuated ones
            torque_limits = [torque_limits[i] for i in act_index]
    elif torque_limits is None and bundled is not None:
        torque_limits, source = bundled[1], f"armstack bundled ({src.name})"
    elif torque_limits is not None:
        source = "override"
    limits = _check_torque_limits(
        model, model.effortLimit[act_index] if torque_limits is None else torque_limits, source, path, act_index
    )

    frame = ee_frame or (spec.ee_frame if spec else bundled[2] if bundled else _default_ee_frame(model))
    return Arm(
        name=src.name,
        urdf_path=path,
        model=model,
        locked_joints=locked,
        torque_limits=limits,
        torque_limit_source=source,
        ee_frame=frame,
        reference_q=ref,
        actuated_joints=actuated,
        damping=damping,
    )


def _check_torque_limits(model: pin.Model, limits, source: str, path: Path, act_index=None) -> np.ndarray:
    names = [model.names[i] for i in range(1, model.njoints)]
    if act_index is not None:
        names = [names[i] for i in act_index]
    nu = len(names)
    try:
        if np.ndim(limits) == 0:  # one number for every actuated joint
            arr = np.full(nu, float(limits))
        else:
            arr = np.asarray(limits, dtype=float).reshape(-1) if np.ndim(limits) == 1 else None
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (nu,):
        got = np.shape(limits) if arr is None else arr.shape
        raise LimitError(
            f"torque_limits: expected {nu} values (one per actuated joint: {', '.join(names)}), got shape {got}"
        )
    for i, val in enumerate(arr):
        if np.isnan(val) or val < 0:
            raise LimitError(
                f"torque_limits[{i}] ({names[i]}): expected a positive number, got {float(val)!r}"
            )
        if val == 0:
            hint = " (the URDF gives 0, i.e. none: pass torque_limits=...)" if source == "urdf" else ""
            raise LimitError(
                f"torque_limits[{i}] ({names[i]}): expected a positive limit, got 0{hint}"
            )
    return arr


def _posture(src: _Source, root) -> dict[str, float] | None:
    """Joint name -> value of the source's reference posture: the registry's
    explicit one, else its SRDF posture (read on the model without locks), or None."""
    spec = src.spec
    if spec is not None and spec.reference_q is not None:
        # Curated postures list the joints of the curated arm (its locks applied), in q order.
        names = [n for n in urdf_mod.movable_joint_names(root) if n not in spec.locked_joints]
        if len(names) != len(spec.reference_q):  # pragma: no cover - registry consistency
            raise URDFError(f"registry arm {spec.name!r}: reference_q has {len(spec.reference_q)} values "
                            f"for {len(names)} joints")
        return dict(zip(names, map(float, spec.reference_q)))
    if src.srdf is None or not src.posture:
        return None
    full = pin.buildModelFromXML(urdf_mod.to_string(urdf_mod.normalized(root)))
    try:
        pin.loadReferenceConfigurations(full, str(src.srdf), False)
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"cannot read the reference postures of {str(src.srdf)!r}: {exc}") from exc
    configs = {e.key(): np.array(e.data(), dtype=float) for e in full.referenceConfigurations}
    if src.posture not in configs:
        if src.curated:
            raise URDFError(f"{str(src.srdf)!r} has no posture {src.posture!r}; postures: {sorted(configs)}")
        return None  # an example-robot-data default (e.g. "half_sitting") the SRDF lacks: neutral posture
    q_full = configs[src.posture]
    return {full.names[j]: float(q_full[full.joints[j].idx_q]) for j in range(1, full.njoints)}


def _reference_q(model: pin.Model, posture: dict[str, float] | None) -> np.ndarray:
    """[nq] the posture's values by joint name; joints it lacks (or every joint,
    without a posture) at the neutral posture moved inside their position limits."""
    names = [model.names[i] for i in range(1, model.njoints)]
    q = pin.neutral(model)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    ok = lo < hi
    q[ok] = np.clip(q[ok], lo[ok], hi[ok])
    if posture is not None:
        q = np.array([posture.get(n, q[i]) for i, n in enumerate(names)], dtype=float)
    return np.array(q, dtype=float)


def _default_ee_frame(model: pin.Model) -> str:
    """The first body frame named like an end effector, else the last frame."""
    for f in model.frames:
        if f.type == pin.FrameType.BODY and any(h in f.name.lower() for h in _EE_HINTS):
            return f.name
    return model.frames[len(model.frames) - 1].name


def check_inertia(model: pin.Model, q, child_links: dict[str, str] | None = None, source: str = "model") -> None:
    """Check that every joint moves some inertia and M(q) is positive definite.

    Pinocchio's ABA divides by D_i = S_i^T I^A_i S_i, the articulated inertia
    of joint i's subtree about its axis; D_i > 0 for every i exactly when
    M(q) is positive definite.  Two checks, both from one CRBA at q:

    - a joint whose subtree (its child link and every link it carries) has
      no mass and no rotational inertia about the axis, i.e. M_ii = 0 (links
      without ``<inertial>``, or with mass 0), names that child link;
    - otherwise a failed Cholesky factorisation of M(q) names the child link
      of the joint at the first non-positive pivot (e.g. an inertia tensor
      that is not positive definite).

    Args:
        model: a Pinocchio model with 1-dof joints.
        q: [nq] the posture to check at (the reference posture).
        child_links: joint name -> URDF child link (default: the joint's first body frame).
        source: names the file in messages.

    Raises:
        URDFError: naming the link, its joint and what is wrong.
    """
    from scipy.linalg import lapack

    data = model.createData()
    M = pin.crba(model, data, np.asarray(q, dtype=float))
    M = np.triu(M) + np.triu(M, 1).T

    def link_of(j: int) -> str:
        name = model.names[j]
        if child_links and name in child_links:
            return child_links[name]
        for f in model.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint == j:
                return f.name
        return name

    diag = np.diag(M)
    tiny = np.finfo(float).eps * max(1.0, float(np.max(np.abs(diag), initial=0.0)))
    for j in range(1, model.njoints):
        i = model.joints[j].idx_v
        if not (diag[i] > tiny):
            mass = sum(model.inertias[k].mass for k in model.subtrees[j])
            what = ("neither it nor any link it carries has a mass (no <inertial>, or mass 0)"
                    if mass <= 0 else f"its subtree's mass ({mass:g} kg) lies on the joint axis, "
                    "with no rotational inertia about it")
            raise URDFError(
                f"{source}: link {link_of(j)!r} moves with joint {model.names[j]!r} but carries no "
                f"inertia: {what}, so M(q) is singular and forward dynamics (ABA) is undefined; "
                f"give {link_of(j)!r} an <inertial>, or lock {model.names[j]!r}"
            )
    _, info = lapack.dpotrf(M, lower=True)
    if info > 0:
        j = next(j for j in range(1, model.njoints) if model.joints[j].idx_v == info - 1)
        raise URDFError(
            f"{source}: the mass matrix M(q) is not positive definite at the reference posture: "
            f"the pivot of joint {model.names[j]!r} (link {link_of(j)!r}) is not positive; check the "
            f"<inertial> of {link_of(j)!r} and the links it carries (masses > 0, inertia tensors "
            "positive definite)"
        )


__all__ = ["Arm", "BUNDLED", "DampingWarning", "bundled_path", "check_inertia", "load_arm"]


def with_scaled_link(arm: Arm, link: str, factor: float, *, cache_dir=None) -> Arm:
    """The same arm with one link's mass and inertia scaled by ``factor``
    (e.g. 1.1: 10 % heavier), for a plant that differs from the controller's
    model.  The modified URDF is written beside the cache; locked joints,
    torque limits, ee frame and reference posture are kept.
    """
    import hashlib
    import warnings

    from armstack.models.files import atomic_write_text

    if not (np.isfinite(factor) and factor > 0):
        raise ValueError(f"factor: expected a finite number > 0, got {factor!r}")
    root = urdf_mod.scaled_link_inertia(urdf_mod.read_urdf(arm.urdf_path), link, float(factor))
    text = urdf_mod.to_string(root)
    folder = Path(cache_dir) if cache_dir else Path.home() / ".cache" / "armstack" / "variants"
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = folder / f"{arm.name}_{link}_x{factor:g}_{digest}.urdf"
    if not path.exists():
        atomic_write_text(path, text)
    with warnings.catch_warnings():  # the arm's own damping choice was warned about when it was loaded
        warnings.simplefilter("ignore", DampingWarning)
        variant = load_arm(path, locked_joints=arm.locked_joints, torque_limits=arm.torque_limits,
                           ee_frame=arm.ee_frame, actuated_joints=arm.actuated_joints,
                           joint_damping=bool(arm.damping.any()) or not urdf_mod.joint_damping(root))
    variant.name = f"{arm.name} ({link} x{factor:g})"
    variant.reference_q = arm.reference_q
    return variant
