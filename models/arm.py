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

Loading (names, files, curated metadata) is ``models.loading``, the inertia
check at load ``models.inertia``, and the model as the compiled kernels read
it ``models.compiled`` (``Arm.compiled``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from armstack.models import urdf as urdf_mod
from armstack.models.arm_dynamics import ArmDynamics
from armstack.models.checks import expect_vector
from armstack.models.compiled import CompiledModel
from armstack.models.errors import ActuationError, LimitError, NonFiniteError, ShapeError, UnknownNameError


_NO_PLAN = object()  # a tuple of frames ``frames_along`` has not planned yet


class Arm:
    """A loaded arm: its Pinocchio model, limits and metadata.

    Use ``load_arm`` (``models.loading``) to make one.

    Attributes:
        name: the robot name it was loaded by, or the URDF file's stem.
        urdf_path: the URDF file the arm was loaded from.
        srdf_path: the robot's SRDF (disabled collision pairs, postures), or None.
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
        compiled: the model as the compiled kernels read it (``CompiledModel``).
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
        srdf_path=None,
    ):
        self.name = name
        self.urdf_path = Path(urdf_path)
        self.srdf_path = None if srdf_path is None else Path(srdf_path)
        self.model = model
        self.data = model.createData()
        self.nq, self.nv = model.nq, model.nv
        self.joint_names = tuple(model.names[i] for i in range(1, model.njoints))
        self.actuated_joints = check_actuated(self.joint_names, actuated_joints, name)
        self.actuated_index = np.array([self.joint_names.index(j) for j in self.actuated_joints], dtype=np.int64)
        self.nu = len(self.actuated_joints)
        self.actuation_matrix = np.zeros((self.nv, self.nu))
        self.actuation_matrix[self.actuated_index, np.arange(self.nu)] = 1.0
        self.damping = np.zeros(self.nv) if damping is None else np.array(damping, dtype=float).reshape(self.nv)
        self.fully_actuated = self.nu == self.nv
        self._compiled = None  # ``compiled``, made on first use
        self._plans = {}  # frame names -> ``compiled.plan`` of their ids (``frames_along``)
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

    def actuated_gravity_along(self, qs) -> np.ndarray:
        """[K, nu] B' g(q_k): the actuated joints' gravity torques at the K postures qs [K, nq] (N·m);
        one compiled loop (``CompiledModel.gravity_along``) where the kernels take the model."""
        qs = np.asarray(qs, dtype=float)
        if self.compiled.rigid_body is not None and qs.ndim == 2 and qs.shape[1] == self.nq:
            return self.compiled.gravity_along(qs, self.actuated_index)
        model, data, act = self.model, self.data, self.actuated_index
        return np.array([pin.computeGeneralizedGravity(model, data, q)[act] for q in qs])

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

    def gravity_and_derivative(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(g(q) [nv] (N·m), dg/dq [nv, nv]), the analytic derivative
        (``computeGeneralizedGravityDerivatives``)."""
        q = self._q(q)
        dg = pin.computeGeneralizedGravityDerivatives(self.model, self.data, q)
        return self.data.g.copy(), np.array(dg, dtype=float)

    # --------------------------------------------------------------- kinematics
    def frame_position(self, q, frames=None, *, jacobian: bool = False, rotation: bool = False):
        """World position of frames at one posture.

        Args:
            q: [nq] joint positions.
            frames: one frame name (default: the end-effector frame), or a
                sequence of names (``frame_names``: every frame).
            jacobian: also give dp_WF/dq, the translational rows of the frame's
                LOCAL_WORLD_ALIGNED Jacobian (Pinocchio), so ``J @ v`` is dp_WF/dt.
            rotation: also give R_WF, and with ``jacobian`` the angular rows
                of that Jacobian below the translational ones.

        Returns:
            p_WF [3] (m) for one name, [n, 3] for n names; with ``jacobian``
            (p_WF, J), J [3, nv] ([n, 3, nv]), or [6, nv] ([n, 6, nv]) rows
            [linear; angular] with ``rotation``; with ``rotation`` R_WF [3, 3]
            ([n, 3, 3]) comes last: (p_WF, R_WF) or (p_WF, J, R_WF).

        Raises:
            UnknownNameError: a frame the arm does not have.
        """
        if frames is None or isinstance(frames, str):
            fid = self.frame_id(frames)
            q, model, data = self._q(q), self.model, self.data
            if not jacobian:
                pin.framesForwardKinematics(model, data, q)
                X = data.oMf[fid]
                return (X.translation.copy(), np.array(X.rotation)) if rotation else X.translation.copy()
            # nv = 1: Pinocchio returns the Jacobian as a [6] vector
            J = np.array(pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED),
                         dtype=float).reshape(6, self.nv)
            if rotation:  # computeFrameJacobian has placed the frame
                X = data.oMf[fid]
                return np.array(X.translation), J, np.array(X.rotation)
            return np.array(pin.updateFramePlacement(model, data, fid).translation, dtype=float), J[:3]
        ids = [self.frame_id(f) for f in frames]
        return self._frames_at(self._q(q), ids, jacobian, rotation, self.data)

    def _frames_at(self, q, ids, jacobian: bool, rotation: bool, data):
        """``frame_position`` of the frames ``ids`` in one kinematics pass on
        ``data`` (with ``jacobian``: ``computeJointJacobians`` places the
        joints, and each frame's Jacobian is read, not recomputed)."""
        model, n = self.model, len(ids)
        if jacobian:
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
        else:
            pin.framesForwardKinematics(model, data, q)
        out = [np.array([data.oMf[i].translation for i in ids], dtype=float).reshape(n, 3)]
        if jacobian:
            lwa, rows = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, 6 if rotation else 3
            out.append(np.array([np.asarray(pin.getFrameJacobian(model, data, i, lwa)).reshape(6, self.nv)[:rows]
                                 for i in ids], dtype=float).reshape(n, rows, self.nv))
        if rotation:
            out.append(np.array([data.oMf[i].rotation for i in ids], dtype=float).reshape(n, 3, 3))
        return out[0] if len(out) == 1 else tuple(out)

    def frame_rotations_along(self, qs, frame: str | None = None):
        """(R_WF [K, 3, 3], J_w [K, 3, nv]): the frame's orientation and the angular rows of its
        LOCAL_WORLD_ALIGNED Jacobian (``frame_position``) at the K postures qs [K, nq]."""
        fid, model, data = self.frame_id(frame), self.model, self.data
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        qs = np.asarray(qs, dtype=float)
        R, J = np.empty((len(qs), 3, 3)), np.empty((len(qs), 3, self.nv))
        for k, q in enumerate(qs):
            J[k] = np.asarray(pin.computeFrameJacobian(model, data, q, fid, lwa)).reshape(6, self.nv)[3:]
            R[k] = data.oMf[fid].rotation
        return R, J

    def frames_along(self, qs, frames, *, jacobian: bool = False):
        """World positions of ``frames`` at each of K postures.

        One compiled loop (``CompiledModel.frames_along``: the joints'
        placements, then p = oR_i p_JF + op_i and the columns
        (oR_i a_i) x (p - op_i)); for a model with a joint the kernels do not
        take, ``frame_position`` knot by knot.

        Args:
            qs: [K, nq] postures.
            frames: a sequence of frame names.
            jacobian: also give dp/dq (as ``frame_position``).

        Returns:
            P [K, n, 3] (m), or with ``jacobian`` (P, J [K, n, 3, nv]).

        Raises:
            ShapeError, NonFiniteError: qs not [K, nq], or not finite.
            UnknownNameError: a frame the arm does not have.
        """
        qs = np.ascontiguousarray(np.asarray(qs, dtype=float))
        if qs.ndim != 2 or qs.shape[1] != self.nq:
            raise ShapeError(f"qs: expected shape (K, {self.nq}), got {np.shape(qs)}")
        if not np.all(np.isfinite(qs)):
            raise NonFiniteError(f"qs: expected finite joint positions, got {qs[~np.isfinite(qs).all(1)][0].tolist()!r}")
        frames = tuple(frames)
        plan = self._plans.get(frames, _NO_PLAN)
        if plan is _NO_PLAN:
            plan = self._plans[frames] = self.compiled.plan(tuple(self.frame_id(f) for f in frames))
        if plan is not None:
            P, J = self.compiled.frames_along(qs, plan, jacobian)
            return (P, J) if jacobian else P
        ids, data = [self.frame_id(f) for f in frames], self.make_data()  # Pinocchio, knot by knot
        K, n = len(qs), len(frames)
        P, J = np.zeros((K, n, 3)), (np.zeros((K, n, 3, self.nv)) if jacobian else None)
        for k, q in enumerate(qs):
            if jacobian:
                P[k], J[k] = self._frames_at(q, ids, True, False, data)
            else:
                P[k] = self._frames_at(q, ids, False, False, data)
        return (P, J) if jacobian else P

    @property
    def compiled(self) -> CompiledModel:
        """The model as the compiled kernels read it (made on first use)."""
        if self._compiled is None:
            self._compiled = CompiledModel(self.model)
        return self._compiled

    def make_data(self):
        """A fresh Pinocchio data of this arm's model (scratch space for a user
        that must not disturb the arm's own)."""
        return self.model.createData()

    # ------------------------------------------------------------- discretising
    def discretize(self, dt: float, integrator: str = "semi_implicit_euler"):
        """x+ = f(x, u) with x = [q, v], u [nu] the actuator torques, by
        ``integrator`` ("semi_implicit_euler" or "rk4"): an ``ArmDynamicsEuler``
        or ``ArmDynamicsRK4`` (``models.arm_dynamics``)."""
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
        limits = check_torque_limits(self.model, torque_limits, source, self.urdf_path, self.actuated_index)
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
            srdf_path=self.srdf_path,
        )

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


def check_actuated(joint_names, actuated, arm_name) -> tuple[str, ...]:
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


def check_torque_limits(model: pin.Model, limits, source: str, path: Path, act_index=None) -> np.ndarray:
    """[nu] torque limits (N·m) of the joints ``act_index`` (default every
    joint) from ``limits``, [nu] values or one number for all.

    Raises:
        LimitError: wrong length, negative, zero (``source`` "urdf": a hint) or NaN.
    """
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
