"""An arm's model as the compiled (numba) kernels read it.

``CompiledModel`` holds, for one Pinocchio model that is never modified, what
``models._rbd_kernels`` and ``models._kernels`` take instead of a
``pinocchio.Model``: the rigid-body parameters (``rigid_body``, a
``_rbd_kernels.RigidBodyArrays``; None when the model has a joint the kernels
do not take, and callers then keep Pinocchio), where each frame sits on the
kinematic tree (``anchor``), and the batched frame kinematics along postures
(``frames_along``: p_WF = oR_i p_JF + op_i and the columns (oR_i a_i) x (p - op_i)
of dp_WF/dq, from the joint placements).

Users: ``Arm.frames_along`` (and through it ``stack.constraints.ConstraintSet``),
``ArmDynamicsEuler``'s compiled rollouts and its trajectories' frame anchors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from armstack.models import _rbd_kernels

__all__ = ["CompiledModel", "FrameAnchor", "FramesPlan"]


@dataclass(frozen=True)
class FrameAnchor:
    """Where a frame sits on the kinematic tree.

    Attributes:
        joint: id of its parent joint.
        offset: p_JF [3], its fixed offset in the parent joint's frame (m).
        support: [nv] bool, the velocity coordinates that move it.
    """

    joint: int
    offset: np.ndarray
    support: np.ndarray


@dataclass(frozen=True)
class FramesPlan:
    """The kernel's arrays for one tuple of frames (``frame_points_along``).

    Attributes:
        joint: [n] parent joint ids; offset: [n, 3] p_JF (m); support: [n, nv] bool.
        scratch: the kernel's per-joint work arrays (oR, op and two more, [nj, ...]).
    """

    joint: np.ndarray
    offset: np.ndarray
    support: np.ndarray
    scratch: tuple


class CompiledModel:
    """The compiled kernels' view of one Pinocchio model (see the module docstring).

    Args:
        model: a Pinocchio model with 1-dof joints, never modified afterwards.

    Attributes:
        model: that model; nv: its velocity dimension.
        rigid_body: its ``_rbd_kernels.RigidBodyArrays``, or None when a joint
            is not a 1-dof revolute or prismatic joint.
    """

    def __init__(self, model: pin.Model):
        self.model = model
        self.nv = model.nv
        self.rigid_body = _rbd_kernels.RigidBodyArrays.of(model)
        self._anchors: dict[int, FrameAnchor] = {}  # frame id -> anchor (the tree does not change)
        self._plans: dict[tuple, FramesPlan | None] = {}  # frame ids -> plan

    def anchor(self, frame_id: int) -> FrameAnchor:
        """Where frame ``frame_id`` sits: its parent joint, fixed offset and
        support.  Its arrays are fresh copies (a caller may write to them)."""
        cached = self._anchors.get(frame_id)
        if cached is None:
            model = self.model
            f = model.frames[frame_id]
            support = np.zeros(self.nv, dtype=bool)
            for j in model.supports[f.parentJoint]:
                if j > 0:
                    jm = model.joints[j]
                    support[jm.idx_v: jm.idx_v + jm.nv] = True
            cached = self._anchors[frame_id] = FrameAnchor(
                int(f.parentJoint), np.array(f.placement.translation, dtype=float), support)
        return FrameAnchor(cached.joint, cached.offset.copy(), cached.support.copy())

    def plan(self, frame_ids: tuple) -> FramesPlan | None:
        """The kernel's arrays for the frames ``frame_ids`` (cached per tuple),
        or None when the model has a joint the kernels do not take."""
        cache = self._plans
        if frame_ids not in cache:
            cache[frame_ids] = (None if self.rigid_body is None
                                else self.plan_of_anchors([self.anchor(i) for i in frame_ids]))
        return cache[frame_ids]

    def plan_of_anchors(self, anchors) -> FramesPlan:
        """The kernels' arrays for points given by their ``FrameAnchor`` s (a
        frame's, or any point's: a joint, an offset in it and its support),
        with fresh scratch; not cached."""
        n, nj = len(anchors), self.model.njoints
        return FramesPlan(
            np.array([a.joint for a in anchors], dtype=np.int64),
            np.array([a.offset for a in anchors], dtype=float).reshape(n, 3),
            np.array([a.support for a in anchors], dtype=np.bool_).reshape(n, self.nv),
            (np.zeros((nj, 3, 3)), np.zeros((nj, 3)), np.zeros((nj, 3, 3)), np.zeros((nj, 3))))

    def frames_along(self, qs: np.ndarray, plan: FramesPlan, jacobian: bool):
        """(P [K, n, 3] (m), J [K, n, 3, nv] or None) of the plan's frames at
        the K postures qs [K, nq] (C-contiguous float64, already checked), in
        one compiled loop (``_rbd_kernels.frame_points_along``)."""
        rb, K, n = self.rigid_body, len(qs), len(plan.joint)
        P = np.empty((n, K, 3))  # the kernels' frame-major layout
        J = np.empty((K, n, 3, self.nv)) if jacobian else np.empty((1, 1, 3, self.nv))
        _rbd_kernels.frame_points_along(rb.parent, rb.R_place, rb.p_place, rb.axis, rb.kind, plan.joint, plan.offset,
                                        plan.support, qs, jacobian, *plan.scratch, P, J)
        return np.ascontiguousarray(P.transpose(1, 0, 2)), (J if jacobian else None)

    def point_velocities_along(self, qs: np.ndarray, vs: np.ndarray, plan: FramesPlan):
        """(P [K, n, 3] (m), J [K, n, 3, nv], Pdot [K, n, 3] (m/s), dPdot/dq
        [K, n, 3, nv]) of the plan's points (frames, or any points given by a
        joint and an offset in it) at the states (qs, vs) [K, nv] (C-contiguous
        float64, already checked), in one compiled loop
        (``_rbd_kernels.point_velocities_along``)."""
        rb, K, n = self.rigid_body, len(qs), len(plan.joint)
        P = np.empty((n, K, 3))
        J, Pd, dPd = np.empty((K, n, 3, self.nv)), np.empty((K, n, 3)), np.empty((K, n, 3, self.nv))
        _rbd_kernels.point_velocities_along(rb.parent, rb.R_place, rb.p_place, rb.axis, rb.kind, plan.joint,
                                            plan.offset, plan.support, qs, vs, *plan.scratch, P, J, Pd, dPd)
        return np.ascontiguousarray(P.transpose(1, 0, 2)), J, Pd, dPd

    def gravity_along(self, qs: np.ndarray, actuated) -> np.ndarray:
        """[K, nu] the actuated joints' gravity torques g(q_k)[actuated] at the
        postures qs [K, nq] (N·m), in one compiled loop (``_rbd_kernels.gravity_along``)."""
        rb = self.rigid_body
        act = np.array(actuated, dtype=np.int64)  # a writable copy: one kernel signature
        G = np.empty((len(qs), len(act)))
        _rbd_kernels.gravity_along(rb.parent, rb.R_place, rb.p_place, rb.axis, rb.kind, rb.inertia, rb.gravity, act,
                                   np.ascontiguousarray(qs, dtype=float), G)
        return G

