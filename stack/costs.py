"""Quadratic cost terms with analytic derivatives, evaluated along trajectories.

Every term is  weight · ½ · Σ_j a_j r_j²  of a residual r (activation weights a,
all ones by default), as in Crocoddyl's CostModelResidual with a (weighted)
quadratic activation.  Residuals:

    state:              r = x - x_ref                         [nx]
    control:            r = u - u_ref                         [nu]
    control_gravity:    r = u - g(q)                          [nu]
    frame_translation:  r = p_WF(q) - p_target                [3]

Derivatives use the Gauss-Newton approximation of the Hessian (Rᵀ W R, the
residual's own second derivatives dropped), exactly as Crocoddyl does, so
both solvers see the same local model.

A ``CostSum`` of running terms gives, for a trajectory xs [N(+1), nx],
us [N, nu]: values l [N], and derivatives lx [N, nx], lu [N, nu],
lxx [N, nx, nx], luu [N, nu, nu], lux [N, nu, nx].  Terminal terms are
evaluated with u = None.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from armstack.models.errors import ShapeError, UnknownNameError
from armstack.stack._checks import expect_finite

COST_TYPES = ("state", "control", "control_gravity", "frame_translation")


def _activation(a, n, name):
    if a is None:
        return np.ones(n)
    a = np.asarray(a, dtype=float)
    if a.shape != (n,):
        raise ShapeError(f"{name}: activation_weights: expected ({n},), got {a.shape}")
    expect_finite(a, f"{name}: activation_weights")
    if np.any(a < 0):
        raise ValueError(f"{name}: activation_weights must be >= 0, got {a.tolist()}")
    return a


@dataclass
class Derivatives:
    """First and (Gauss-Newton) second derivatives along a trajectory."""

    lx: np.ndarray
    lu: np.ndarray
    lxx: np.ndarray
    luu: np.ndarray
    lux: np.ndarray

    @classmethod
    def zeros(cls, N, nx, nu):
        return cls(np.zeros((N, nx)), np.zeros((N, nu)), np.zeros((N, nx, nx)), np.zeros((N, nu, nu)),
                   np.zeros((N, nu, nx)))

    def scale(self, s: float) -> Derivatives:
        return Derivatives(self.lx * s, self.lu * s, self.lxx * s, self.luu * s, self.lux * s)


class CostTerm:
    """A residual cost ``weight · ½ · Σ a_j r_j²`` (subclasses define r)."""

    name: str
    weight: float
    a: np.ndarray

    def values(self, xs, us) -> np.ndarray:
        """[N] cost values."""
        r = self.residuals(xs, us)
        return 0.5 * self.weight * np.einsum("kj,j,kj->k", r, self.a, r)

    def add_derivatives(self, d: Derivatives, xs, us) -> None:
        raise NotImplementedError


class StateCost(CostTerm):
    def __init__(self, nx, reference, weight=1.0, activation_weights=None, name="state"):
        self.name, self.weight = name, float(weight)
        self.reference = expect_finite(np.asarray(reference, dtype=float).reshape(-1), f"{name}: reference")
        if self.reference.shape != (nx,):
            raise ShapeError(f"{name}: reference: expected ({nx},), got {self.reference.shape}")
        self.a = _activation(activation_weights, nx, name)

    def residuals(self, xs, us):
        return xs - self.reference

    def add_derivatives(self, d, xs, us):
        w = self.weight * self.a
        d.lx += w * (xs - self.reference)
        d.lxx += np.diag(w)


class ControlCost(CostTerm):
    def __init__(self, nu, reference=None, weight=1.0, activation_weights=None, name="control"):
        self.name, self.weight = name, float(weight)
        self.reference = np.zeros(nu) if reference is None else np.asarray(reference, dtype=float).reshape(-1)
        if self.reference.shape != (nu,):
            raise ShapeError(f"{name}: reference: expected ({nu},), got {self.reference.shape}")
        expect_finite(self.reference, f"{name}: reference")
        self.a = _activation(activation_weights, nu, name)

    def residuals(self, xs, us):
        return us - self.reference

    def add_derivatives(self, d, xs, us):
        w = self.weight * self.a
        d.lu += w * (us - self.reference)
        d.luu += np.diag(w)


class ControlGravityCost(CostTerm):
    """r = u - g(q), g from the arm's Pinocchio model; Rq = -dg/dq."""

    def __init__(self, arm, weight=1.0, activation_weights=None, name="control_gravity"):
        self.name, self.weight, self.arm = name, float(weight), arm
        self.model, self.data = arm.model, arm.model.createData()
        self.a = _activation(activation_weights, arm.nu, name)

    def _g(self, xs):
        nq = self.arm.nq
        return np.array([pin.computeGeneralizedGravity(self.model, self.data, x[:nq]) for x in xs])

    def residuals(self, xs, us):
        return us - self._g(xs[: len(us)])

    def add_derivatives(self, d, xs, us):
        nq, w = self.arm.nq, self.weight * self.a
        for k, (x, u) in enumerate(zip(xs, us)):
            g = pin.computeGeneralizedGravity(self.model, self.data, x[:nq]).copy()
            dg = pin.computeGeneralizedGravityDerivatives(self.model, self.data, x[:nq])
            wr = w * (u - g)
            d.lu[k] += wr
            d.lx[k, :nq] -= dg.T @ wr
            d.luu[k] += np.diag(w)
            Wdg = w[:, None] * dg
            d.lxx[k, :nq, :nq] += dg.T @ Wdg
            d.lux[k, :, :nq] -= Wdg


class FrameTranslationCost(CostTerm):
    """r = p_WF(q) - target; Rq = translational rows of the frame Jacobian
    (LOCAL_WORLD_ALIGNED)."""

    def __init__(self, arm, frame, target, weight=1.0, activation_weights=None, name="frame_translation"):
        self.name, self.weight, self.arm = name, float(weight), arm
        self.frame_id = arm.frame_id(frame)
        self.frame = frame
        self.target = np.asarray(target, dtype=float).reshape(-1)
        if self.target.shape != (3,):
            raise ShapeError(f"{name}: target: expected (3,), got {self.target.shape}")
        expect_finite(self.target, f"{name}: target")
        self.model, self.data = arm.model, arm.model.createData()
        self.a = _activation(activation_weights, 3, name)

    def residuals(self, xs, us=None):
        nq, out = self.arm.nq, np.empty((len(xs), 3))
        for k, x in enumerate(xs):
            pin.framesForwardKinematics(self.model, self.data, x[:nq])
            out[k] = self.data.oMf[self.frame_id].translation
        return out - self.target

    def add_derivatives(self, d, xs, us):
        nq, w = self.arm.nq, self.weight * self.a
        LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for k, x in enumerate(xs):
            q = x[:nq]
            pin.framesForwardKinematics(self.model, self.data, q)
            r = self.data.oMf[self.frame_id].translation - self.target
            pin.computeJointJacobians(self.model, self.data, q)
            J = pin.getFrameJacobian(self.model, self.data, self.frame_id, LWA)[:3]
            d.lx[k, :nq] += J.T @ (w * r)
            d.lxx[k, :nq, :nq] += J.T @ (w[:, None] * J)


@dataclass
class CostSum:
    """A sum of terms; ``scale`` multiplies every value and derivative
    (dt for running costs, 1 for terminal ones)."""

    terms: list = field(default_factory=list)
    scale: float = 1.0

    def values(self, xs, us) -> np.ndarray:
        """[N] total cost per knot (us may be None for a terminal sum)."""
        N = len(xs) if us is None else len(us)
        total = np.zeros(N)
        for t in self.terms:
            if us is None and isinstance(t, (ControlCost, ControlGravityCost)):
                raise ValueError(f"terminal cost {t.name!r}: control costs need a control")
            total += t.values(xs[:N], us)
        return self.scale * total

    def derivatives(self, xs, us, nx, nu) -> Derivatives:
        N = len(xs) if us is None else len(us)
        d = Derivatives.zeros(N, nx, nu)
        for t in self.terms:
            t.add_derivatives(d, xs[:N], us)
        return d.scale(self.scale) if self.scale != 1.0 else d


def make_cost(arm, spec: dict, nx: int, nu: int) -> CostTerm:
    """One cost term from its problem-spec description (see problems/README.md)."""
    kind = spec.get("type")
    name = spec.get("name", kind)
    weight = spec.get("weight", 1.0)
    a = spec.get("activation_weights")
    if kind == "state":
        return StateCost(nx, spec["reference"], weight, a, name)
    if kind == "control":
        return ControlCost(nu, spec.get("reference"), weight, a, name)
    if kind == "control_gravity":
        return ControlGravityCost(arm, weight, a, name)
    if kind == "frame_translation":
        return FrameTranslationCost(arm, spec["frame"], spec["target"], weight, a, name)
    raise UnknownNameError(
        f"cost {name!r}: unknown type {kind!r}; expected one of {', '.join(repr(c) for c in COST_TYPES)}"
    )
