"""Rigid-body dynamics of a fixed-base URDF arm, from Pinocchio.

Notation (shapes in brackets, units in parentheses):
    q [nq] joint positions (rad or m), v [nv] joint velocities, tau [nv] joint
    torques (N·m or N), a [nv] joint accelerations.  Full actuation, nu = nv.

    M(q) a + C(q, v) v + g(q) = tau        (manipulator equation)
    a = ABA(q, v, tau) = M(q)^-1 (tau - C(q, v) v - g(q))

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

from armstack.models import registry, urdf
from armstack.models._validate import expect_vector
from armstack.models.errors import LimitError, URDFError, UnknownNameError


class Arm:
    """A loaded arm: its Pinocchio model, limits and metadata.

    Use ``load_arm`` to make one.

    Attributes:
        name: registry name, or the URDF file's stem.
        urdf_path: the URDF file the arm was loaded from.
        model: the Pinocchio model (locked joints removed).
        nq, nv, nu: dimensions (nu = nv: full actuation).
        joint_names: names of the movable joints, in q order.
        locked_joints: joint name -> value of the joints welded at load time.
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
    ):
        self.name = name
        self.urdf_path = Path(urdf_path)
        self.model = model
        self.data = model.createData()
        self.nq, self.nv = model.nq, model.nv
        self.nu = model.nv
        self.joint_names = tuple(model.names[i] for i in range(1, model.njoints))
        self.locked_joints = dict(locked_joints)
        self.torque_limits = np.array(torque_limits, dtype=float)
        self.torque_limits.setflags(write=False)
        self.torque_limit_source = torque_limit_source
        lo = np.array(model.lowerPositionLimit, dtype=float)
        hi = np.array(model.upperPositionLimit, dtype=float)
        # lower >= upper (the double pendulum's 0/0) and the UNBOUNDED marker of
        # continuous joints both mean "no position limit".
        none = (lo >= hi) | (np.abs(lo) >= urdf.UNBOUNDED) | (np.abs(hi) >= urdf.UNBOUNDED)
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
        return f"Arm({self.name!r}, nq={self.nq}, nv={self.nv}, ee_frame={self.ee_frame!r})"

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
        """C(q, v) v + g(q) [nv] (RNEA with zero acceleration)."""
        return pin.nonLinearEffects(self.model, self.data, self._q(q), self._v(v)).copy()

    def forward_dynamics(self, q, v, tau) -> np.ndarray:
        """a = ABA(q, v, tau) [nv] (rad/s²)."""
        return pin.aba(self.model, self.data, self._q(q), self._v(v), self._v(tau, "tau")).copy()

    def inverse_dynamics(self, q, v, a) -> np.ndarray:
        """tau = RNEA(q, v, a) [nv] (N·m)."""
        return pin.rnea(self.model, self.data, self._q(q), self._v(v), self._v(a, "a")).copy()

    def forward_dynamics_derivatives(self, q, v, tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Analytic partial derivatives of ABA.

        Returns:
            (da_dq [nv, nv], da_dv [nv, nv], da_dtau [nv, nv] = M(q)^-1).
        """
        dq, dv, dtau = pin.computeABADerivatives(
            self.model, self.data, self._q(q), self._v(v), self._v(tau, "tau")
        )
        return dq.copy(), dv.copy(), dtau.copy()

    # --------------------------------------------------------------- kinematics
    def frame_position(self, q, frame: str | None = None) -> np.ndarray:
        """p_WF [3]: world position of ``frame`` (default: ee frame) at q (m)."""
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.data.oMf[fid].translation.copy()

    def frame_pose(self, q, frame: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(R_WF [3, 3], p_WF [3]): world pose of ``frame`` at q."""
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        X_WF = self.data.oMf[fid]
        return X_WF.rotation.copy(), X_WF.translation.copy()

    def frame_jacobian(self, q, frame: str | None = None) -> np.ndarray:
        """J [6, nv]: spatial Jacobian of ``frame`` at q, rows [linear; angular],
        expressed in a frame at the frame's origin aligned with the world
        (Pinocchio LOCAL_WORLD_ALIGNED), so ``J[:3] @ v`` is dp_WF/dt."""
        fid = self.frame_id(frame)
        J = pin.computeFrameJacobian(
            self.model, self.data, self._q(q), fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return J.copy()

    # ------------------------------------------------------------- discretising
    def discretize(self, dt: float, integrator: str = "semi_implicit_euler"):
        """x+ = f(x, u) with x = [q, v], u = tau; see ``models.discrete``."""
        from armstack.models.discrete import ArmDynamics

        return ArmDynamics(self, dt, integrator)

    def clip_torque(self, tau) -> np.ndarray:
        """tau clipped into [-torque_limits, torque_limits]."""
        return np.clip(tau, -self.torque_limits, self.torque_limits)


def _looks_like_path(s: str) -> bool:
    return s.endswith(".urdf") or "/" in s or "\\" in s or Path(s).exists()


def load_arm(
    name_or_urdf_path: str | Path,
    *,
    locked_joints: dict[str, float] | None = None,
    torque_limits=None,
    ee_frame: str | None = None,
) -> Arm:
    """Load a registered arm (``models.ARMS``) or any fixed-base URDF.

    Args:
        name_or_urdf_path: a registry name ("ur5", "panda", ...) or a URDF path.
        locked_joints: joint name -> value to weld; default the registry's
            (Panda fingers, Z1 gripper), none for a plain URDF.
        torque_limits: [nu] torque limits (N·m) overriding the URDF's; default
            the registry's curated limits, else the URDF effort limits.
        ee_frame: end-effector frame; default the registry's, else the last
            frame of the URDF.

    Raises:
        UnknownNameError: unknown arm name, locked joint or frame.
        URDFError: missing or malformed file, no movable joint, unsupported joints.
        LimitError: torque limits of the wrong length, negative, zero or NaN.
    """
    key = str(name_or_urdf_path)
    spec = registry.ARMS.get(key) if not isinstance(name_or_urdf_path, Path) else None
    if spec is not None:
        path = registry.robots_dir() / spec.urdf
        name = spec.name
    elif _looks_like_path(key):
        path = Path(key)
        name = path.stem
    else:
        raise UnknownNameError(
            f"unknown arm {key!r}; known arms: {', '.join(registry.registered_names())} "
            "(or pass a path to a .urdf file)"
        )
    root = urdf.read_urdf(path)
    urdf.check_arm_urdf(root, repr(str(path)))
    locked = dict(spec.locked_joints if (spec and locked_joints is None) else (locked_joints or {}))
    for jname, val in locked.items():
        if not np.isfinite(val):
            raise LimitError(f"locked joint {jname!r}: expected a finite value, got {val!r}")
    full_root = urdf.normalized(root)
    reduced_root = urdf.normalized(root, locked)
    try:
        model = pin.buildModelFromXML(urdf.to_string(reduced_root))
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"Pinocchio could not build a model from {str(path)!r}: {exc}") from exc
    if model.nq != model.nv:  # pragma: no cover - guarded by check_arm_urdf
        raise URDFError(f"{str(path)!r}: expected 1-dof joints only (nq == nv)")

    source = "urdf"
    if torque_limits is None and spec is not None and spec.torque_limits is not None:
        torque_limits, source = spec.torque_limits, f"armstack registry ({name})"
    elif torque_limits is not None:
        source = "override"
    limits = _check_torque_limits(
        model, model.effortLimit if torque_limits is None else torque_limits, source, path
    )

    frame = ee_frame or (spec.ee_frame if spec else model.frames[len(model.frames) - 1].name)
    ref = _reference_q(spec, model, full_root, locked)
    return Arm(
        name=name,
        urdf_path=path,
        model=model,
        locked_joints=locked,
        torque_limits=limits,
        torque_limit_source=source,
        ee_frame=frame,
        reference_q=ref,
    )


def _check_torque_limits(model: pin.Model, limits, source: str, path: Path) -> np.ndarray:
    names = [model.names[i] for i in range(1, model.njoints)]
    try:
        arr = np.asarray(limits, dtype=float).reshape(-1) if np.ndim(limits) <= 1 else None
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (model.nv,):
        got = np.shape(limits) if arr is None else arr.shape
        raise LimitError(
            f"torque_limits: expected {model.nv} values (one per joint: {', '.join(names)}), got shape {got}"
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


def _reference_q(spec, model: pin.Model, full_root, locked) -> np.ndarray:
    names = [model.names[i] for i in range(1, model.njoints)]
    if spec is not None and spec.reference_q is not None:
        return np.array(spec.reference_q, dtype=float)
    if spec is not None and spec.srdf and spec.posture:
        full = pin.buildModelFromXML(urdf.to_string(full_root))
        pin.loadReferenceConfigurations(full, str(registry.robots_dir() / spec.srdf), False)
        q_full = full.referenceConfigurations[spec.posture]
        by_name = {}
        for jid in range(1, full.njoints):
            by_name[full.names[jid]] = q_full[full.joints[jid].idx_q]
        return np.array([by_name[n] for n in names], dtype=float)
    # Neutral posture, moved inside the position limits where needed.
    q = pin.neutral(model)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    ok = lo < hi
    q[ok] = np.clip(q[ok], lo[ok], hi[ok])
    return np.array(q, dtype=float)


__all__ = ["Arm", "load_arm"]


def with_scaled_link(arm: Arm, link: str, factor: float, *, cache_dir=None) -> Arm:
    """The same arm with one link's mass and inertia scaled by ``factor``
    (e.g. 1.1: 10 % heavier), for a plant that differs from the controller's
    model.  The modified URDF is written beside the cache; locked joints,
    torque limits, ee frame and reference posture are kept.
    """
    import hashlib
    import os
    import tempfile

    if not (np.isfinite(factor) and factor > 0):
        raise ValueError(f"factor: expected a finite number > 0, got {factor!r}")
    root = urdf.scaled_link_inertia(urdf.read_urdf(arm.urdf_path), link, float(factor))
    text = urdf.to_string(root)
    folder = Path(cache_dir) if cache_dir else Path.home() / ".cache" / "armstack" / "variants"
    folder.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = folder / f"{arm.name}_{link}_x{factor:g}_{digest}.urdf"
    if not path.exists():
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    variant = load_arm(path, locked_joints=arm.locked_joints, torque_limits=arm.torque_limits, ee_frame=arm.ee_frame)
    variant.name = f"{arm.name} ({link} x{factor:g})"
    variant.reference_q = arm.reference_q
    return variant
