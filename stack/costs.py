"""Quadratic cost terms with analytic derivatives, evaluated along trajectories.

Every term is  weight · ½ · Σ_j a_j r_j²  of a residual r (activation weights a,
all ones by default), as in Crocoddyl's CostModelResidual with a (weighted)
quadratic activation.  Residuals:

    state:              r = x - x_ref                         [nx]
    control:            r = u - u_ref                         [nu]
    control_gravity:    r = u - g(q)                          [nu]
    frame_translation:  r = p_WF(q) - p_target                [3]

Two terms beyond that form, for receding-horizon use (``stack.nmpc``):

    tracking:           ½ (z_k - ref_k)' W (z_k - ref_k),  z = x or u, a
                        reference per knot and a full PSD weight W
    constraint_penalty: ½ Σ_j a_j max(0, g_j(x))²,  the squared hinge of the
                        rows g(x) <= 0 of a ``stack.constraints.ConstraintSet``
                        (Gauss-Newton Hessian Gᵀ diag(a_j [g_j > 0]) G, with
                        G = dg/dx, exact from the model's frame Jacobians)

Derivatives use the Gauss-Newton approximation of the Hessian (Rᵀ W R, the
residual's own second derivatives dropped), exactly as Crocoddyl does, so
both solvers see the same local model.

The terms only weight and sum: the knot quantities g(q_k), dg/dq, p_WF(q_k)
and dp_WF/dq come from the model (``models.Arm``, or the ``models.Trajectory``
a rollout filled), never from Pinocchio here.  ``CostSum.packed`` gives a sum
of these four term types as arrays, which ``stack.ilqr`` evaluates over all
knots in one compiled call (``stack._ilqr_kernels.cost_sum`` and
``cost_derivatives``, equal to the terms' own evaluation).  A ``CostSum`` of running terms
gives, for a trajectory xs [N(+1), nx], us [N, nu]: values l [N], and
derivatives lx [N, nx], lu [N, nu], lxx [N, nx, nx], luu [N, nu, nu],
lux [N, nu, nx].  Terminal terms are evaluated with u = None.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from armstack.models.errors import ShapeError, UnknownNameError
from armstack.models.checks import expect_finite, expect_option, expect_vector
from armstack.models.rotations import log3_along
from armstack.stack.task import rotation_of

COST_TYPES = ("state", "control", "control_gravity", "frame_translation")


def _activation(a, n, name):
    if a is None:
        return np.ones(n)
    a = expect_vector(a, n, f"{name}: activation_weights")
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


class Knots:
    """What the terms read at a run of knots: xs [n, nx], us [n, nu] or None,
    and the model's knot quantities: p[frame] [n, 3] world positions,
    J[frame] [n, 3, nv] their derivatives, g [n, nv] gravity torques,
    dg [n, nv, nv] their derivatives (each None where not needed); from a
    trajectory also its frames' arrays whole: ``frames`` (names), ``P``
    [n_frames, n, 3] and ``PJ`` [n_frames, n, 3, nv] (None once not linearised)."""

    __slots__ = ("xs", "us", "p", "J", "g", "dg", "frames", "P", "PJ")

    def __init__(self, xs, us, p=None, J=None, g=None, dg=None):
        self.xs, self.us, self.p, self.J, self.g, self.dg = xs, us, p or {}, J or {}, g, dg
        self.frames = self.P = self.PJ = None

    @classmethod
    def from_trajectory(cls, traj, terminal: bool) -> Knots:
        """The running knots k < N (or the terminal knot N) of a
        ``models.Trajectory``; J and dg are taken only once it is linearised."""
        rows = slice(traj.N, traj.N + 1) if terminal else slice(0, traj.N)
        lin = traj.linearized
        p = {f: traj.p[j, rows] for j, f in enumerate(traj.frames)}
        J = {f: traj.J[j, rows] for j, f in enumerate(traj.frames)} if lin else None
        g = traj.g if (traj.gravity and not terminal) else None
        dg = traj.dg if (traj.gravity and not terminal and lin) else None
        k = cls(traj.xs[rows], None if terminal else traj.us, p, J, g, dg)
        k.frames, k.P, k.PJ = tuple(traj.frames), traj.p[:, rows], (traj.J[:, rows] if lin else None)
        return k

    @classmethod
    def from_arm(cls, terms, xs, us, derivatives: bool) -> Knots:
        """Knot quantities for ``terms`` computed by each term's arm, knot by knot."""
        k = cls(xs, us)
        for t in terms:
            arm = getattr(t, "arm", None)
            nq = arm.nq if arm is not None else 0
            if isinstance(t, FrameTranslationCost) and t.frame not in k.p:
                if derivatives:
                    pj = [arm.frame_position(x[:nq], t.frame, jacobian=True) for x in xs]
                    k.p[t.frame] = np.array([a for a, _ in pj]).reshape(len(xs), 3)
                    k.J[t.frame] = np.array([b for _, b in pj]).reshape(len(xs), 3, arm.nv)
                else:
                    k.p[t.frame] = np.array([arm.frame_position(x[:nq], t.frame) for x in xs]).reshape(len(xs), 3)
            if isinstance(t, ControlGravityCost) and k.g is None:
                if derivatives:
                    gd = [arm.gravity_and_derivative(x[:nq]) for x in xs]
                    k.g = np.array([a for a, _ in gd]).reshape(len(xs), arm.nv)
                    k.dg = np.array([b for _, b in gd]).reshape(len(xs), arm.nv, arm.nv)
                else:
                    k.g = np.array([arm.gravity(x[:nq]) for x in xs]).reshape(len(xs), arm.nv)
        return k


def _diagonals(A):
    """Writable view [n, m] of the diagonals of a stack A [n, m, m]."""
    return np.einsum("kii->ki", A)


class CostTerm:
    """A residual cost ``weight · ½ · Σ a_j r_j²`` (subclasses define r).

    Subclasses implement ``knot_residuals(knots)`` [n, nr] and
    ``add_knot_derivatives(d, knots, w, r)``, which adds the derivatives of ½ Σ w_j r_j²
    (w = scale · weight · a) into ``d``; ``frames`` and ``gravity`` name the
    knot quantities they read.
    """

    name: str
    weight: float
    a: np.ndarray
    frames: tuple = ()
    gravity: bool = False

    def residuals(self, xs, us=None):
        """[n, nr] residuals at knots xs [n, nx] (us [n, nu] for control terms)."""
        return self.knot_residuals(Knots.from_arm([self], _knots_x(xs, us), us, derivatives=False))

    def values(self, xs, us) -> np.ndarray:
        """[n] cost values."""
        return self.knot_values(Knots.from_arm([self], _knots_x(xs, us), us, derivatives=False), 1.0)

    def add_derivatives(self, d: Derivatives, xs, us) -> None:
        """Add this term's derivatives at xs [n, nx], us [n, nu] into ``d``."""
        knots = Knots.from_arm([self], _knots_x(xs, us), us, derivatives=True)
        self.add_knot_derivatives(d, knots, self.weight * self.a, self.knot_residuals(knots))

    def knot_values(self, knots: Knots, scale: float) -> np.ndarray:
        r = self.knot_residuals(knots)
        return 0.5 * ((r * r) @ (scale * self.weight * self.a))


def _knots_x(xs, us):
    return xs if us is None else xs[: len(us)]


class StateCost(CostTerm):
    def __init__(self, nx, reference, weight=1.0, activation_weights=None, name="state"):
        self.name, self.weight = name, float(weight)
        self.reference = expect_finite(np.asarray(reference, dtype=float).reshape(-1), f"{name}: reference")
        if self.reference.shape != (nx,):
            raise ShapeError(f"{name}: reference: expected ({nx},), got {self.reference.shape}")
        self.a = _activation(activation_weights, nx, name)

    def residuals(self, xs, us=None):
        return xs - self.reference

    def knot_residuals(self, knots):
        return knots.xs - self.reference

    def add_knot_derivatives(self, d, knots, w, r):
        d.lx += w * r
        _diagonals(d.lxx)[:] += w


class ControlCost(CostTerm):
    def __init__(self, nu, reference=None, weight=1.0, activation_weights=None, name="control"):
        self.name, self.weight = name, float(weight)
        reference = np.zeros(nu) if reference is None else np.asarray(reference, dtype=float).reshape(-1)
        self.reference = expect_vector(reference, nu, f"{name}: reference")
        self.a = _activation(activation_weights, nu, name)

    def residuals(self, xs, us):
        return us - self.reference

    def knot_residuals(self, knots):
        return knots.us - self.reference

    def add_knot_derivatives(self, d, knots, w, r):
        d.lu += w * r
        _diagonals(d.luu)[:] += w


class ControlGravityCost(CostTerm):
    """r = u - g(q), g the arm's gravity torque; Rq = -dg/dq."""

    gravity = True

    def __init__(self, arm, weight=1.0, activation_weights=None, name="control_gravity"):
        if getattr(arm, "nu", None) != arm.nv:
            from armstack.models.errors import SpecError

            raise SpecError(f"{name}: r = u - g(q) needs a fully actuated arm; {arm.name!r} actuates "
                            f"{list(arm.actuated_joints)} of {list(arm.joint_names)}: use a control cost")
        self.name, self.weight, self.arm = name, float(weight), arm
        self.a = _activation(activation_weights, arm.nu, name)

    def knot_residuals(self, knots):
        return knots.us - knots.g

    def add_knot_derivatives(self, d, knots, w, r):
        nq = self.arm.nq
        wr = w * r
        dg = knots.dg
        d.lu += wr
        _diagonals(d.luu)[:] += w
        d.lx[:, :nq] -= np.matmul(wr[:, None, :], dg)[:, 0]
        Wdg = w[:, None] * dg
        d.lxx[:, :nq, :nq] += np.matmul(dg.transpose(0, 2, 1), Wdg)
        d.lux[:, :, :nq] -= Wdg


class FrameTranslationCost(CostTerm):
    """r = p_WF(q) - target; Rq = translational rows of the frame Jacobian
    (LOCAL_WORLD_ALIGNED).  ``target``: [3] (m), or [n, 3] one point per knot
    of the n knots the term is evaluated at (a receding horizon's moving target)."""

    def __init__(self, arm, frame, target, weight=1.0, activation_weights=None, name="frame_translation"):
        self.name, self.weight, self.arm = name, float(weight), arm
        self.frame_id = arm.frame_id(frame)
        self.frame = frame
        self.frames = (frame,)
        target = np.asarray(target, dtype=float)
        if target.ndim == 2:
            if target.shape[1] != 3:
                raise ShapeError(f"{name}: target: expected (3,) or (n, 3), got {target.shape}")
            self.target = expect_finite(target, f"{name}: target")
        else:
            self.target = expect_vector(target.reshape(-1), 3, f"{name}: target")
        self.a = _activation(activation_weights, 3, name)

    def knot_residuals(self, knots):
        p = knots.p[self.frame]
        if self.target.ndim == 2 and len(self.target) != len(p):
            raise ShapeError(f"{self.name}: target: expected ({len(p)}, 3) for {len(p)} knots, "
                             f"got {self.target.shape}")
        return p - self.target

    def add_knot_derivatives(self, d, knots, w, r):
        nq = self.arm.nq
        J = knots.J[self.frame]
        d.lx[:, :nq] += np.matmul((w * r)[:, None, :], J)[:, 0]
        d.lxx[:, :nq, :nq] += np.matmul(J.transpose(0, 2, 1), w[:, None] * J)


class FrameRotationCost(CostTerm):
    """r = log3(R*' R_WF(q)) (rad), R* the target orientation [3, 3];
    Rq = Jlog3(R*' R_WF) R_WF' J_w, J_w the angular rows of the frame's
    LOCAL_WORLD_ALIGNED Jacobian (as ``stack.task``).  The rotations come from
    the arm (``Arm.frame_rotations_along``): a rollout tracks positions only."""

    def __init__(self, arm, frame, rotation, weight=1.0, activation_weights=None, name="frame_rotation"):
        self.name, self.weight, self.arm = name, float(weight), arm
        self.frame_id = arm.frame_id(frame)
        self.frame = frame
        self.rotation = rotation_of(rotation, f"{name}: rotation")
        self.a = _activation(activation_weights, 3, name)

    def _residuals(self, xs, jacobian: bool):
        R_WF, Jw = self.arm.frame_rotations_along(np.ascontiguousarray(xs[:, : self.arm.nq]), self.frame)
        e, Jl = log3_along(np.matmul(self.rotation.T[None], R_WF), jacobian)
        return e, (np.matmul(Jl, np.matmul(R_WF.transpose(0, 2, 1), Jw)) if jacobian else None)

    def knot_residuals(self, knots):
        return self._residuals(knots.xs, False)[0]

    def add_knot_derivatives(self, d, knots, w, r):
        nq = self.arm.nq
        r, J = self._residuals(knots.xs, True)
        d.lx[:, :nq] += np.matmul((w * r)[:, None, :], J)[:, 0]
        d.lxx[:, :nq, :nq] += np.matmul(J.transpose(0, 2, 1), w[:, None] * J)


@dataclass
class CostSum:
    """A sum of terms; ``scale`` multiplies every value and derivative
    (dt for running costs, 1 for terminal ones)."""

    terms: list = field(default_factory=list)
    scale: float = 1.0

    @property
    def frames(self) -> tuple:
        """Frames whose positions the terms read (in order of first use)."""
        return tuple(dict.fromkeys(f for t in self.terms for f in t.frames))

    @property
    def gravity(self) -> bool:
        """Whether a term reads the gravity torque."""
        return any(t.gravity for t in self.terms)

    def _check(self, us):
        if us is None:
            for t in self.terms:
                if isinstance(t, (ControlCost, ControlGravityCost)):
                    raise ValueError(f"terminal cost {t.name!r}: control costs need a control")

    def values(self, xs, us) -> np.ndarray:
        """[N] total cost per knot (us may be None for a terminal sum)."""
        self._check(us)
        N = len(xs) if us is None else len(us)
        return self.values_at(Knots.from_arm(self.terms, xs[:N], us, derivatives=False))

    def derivatives(self, xs, us, nx, nu) -> Derivatives:
        self._check(us)
        N = len(xs) if us is None else len(us)
        d = Derivatives.zeros(N, nx, nu)
        self.add_derivatives_at(d, Knots.from_arm(self.terms, xs[:N], us, derivatives=True))
        return d

    def values_at(self, knots: Knots) -> np.ndarray:
        """[n] scaled cost per knot, from the knot quantities in ``knots``."""
        total = np.zeros(len(knots.xs))
        for t in self.terms:
            total += t.knot_values(knots, self.scale)
        return total

    def add_derivatives_at(self, d: Derivatives, knots: Knots) -> None:
        """Add the scaled derivatives at ``knots`` (linearised) into ``d``."""
        for t in self.terms:
            t.add_knot_derivatives(d, knots, self.scale * t.weight * t.a, t.knot_residuals(knots))

    def packed(self, nx: int, nu: int, frames: tuple) -> PackedCost | None:
        """The sum as arrays for the compiled evaluation (``stack._ilqr_kernels``),
        the frames numbered as in ``frames`` (a trajectory's); None if a term
        is of a type it does not cover."""
        kinds = {StateCost: [], ControlCost: [], ControlGravityCost: [], FrameTranslationCost: []}
        for t in self.terms:
            if type(t) not in kinds or (type(t) is FrameTranslationCost and t.target.ndim == 2):
                return None
            kinds[type(t)].append(t)

        def stack(rows, n):
            return np.array(rows, dtype=float).reshape(len(rows), n)

        st, ct, gt, ft = (kinds[c] for c in (StateCost, ControlCost, ControlGravityCost, FrameTranslationCost))
        return PackedCost(
            float(self.scale),
            stack([t.reference for t in st], nx), stack([t.weight * t.a for t in st], nx),
            stack([t.reference for t in ct], nu), stack([t.weight * t.a for t in ct], nu),
            stack([t.weight * t.a for t in gt], nu),
            np.array([frames.index(t.frame) for t in ft], dtype=np.int64),
            stack([t.target for t in ft], 3), stack([t.weight * t.a for t in ft], 3),
        )


class PackedCost(NamedTuple):
    """A ``CostSum`` of the four term types as arrays (w = weight · a, per term):
    scale; state_ref, state_w [Ts, nx]; control_ref, control_w [Tc, nu];
    gravity_w [Tg, nu]; frame [Tf] (row in the trajectory's frames),
    frame_target, frame_w [Tf, 3]."""

    scale: float
    state_ref: np.ndarray
    state_w: np.ndarray
    control_ref: np.ndarray
    control_w: np.ndarray
    gravity_w: np.ndarray
    frame: np.ndarray
    frame_target: np.ndarray
    frame_w: np.ndarray


class TrackingCost(CostTerm):
    """½ (z_k - ref_k)' W (z_k - ref_k) with z the state (``on="state"``) or
    the control (``on="control"``) and one reference per knot.

    Args:
        W: [nz, nz] symmetric positive semidefinite weight.
        refs: [n, nz] references of the n knots the term is evaluated at (a
            running sum's N knots, or a terminal sum's one).
        on: "state" or "control".
    """

    def __init__(self, W, refs, on: str = "state", name: str = "tracking"):
        expect_option(on, ("state", "control"), f"{name}: on")
        self.name, self.weight, self.on = name, 1.0, on
        self.W = expect_finite(np.asarray(W, dtype=float), f"{name}: W")
        nz = self.W.shape[0] if self.W.ndim == 2 else -1
        if self.W.shape != (nz, nz):
            raise ShapeError(f"{name}: W: expected a square matrix, got {self.W.shape}")
        self.refs = expect_finite(np.asarray(refs, dtype=float), f"{name}: refs")
        if self.refs.ndim != 2 or self.refs.shape[1] != nz:
            raise ShapeError(f"{name}: refs: expected (n, {nz}), got {self.refs.shape}")
        self.a = np.ones(nz)

    def knot_residuals(self, knots):
        z = knots.xs if self.on == "state" else knots.us
        if len(z) != len(self.refs):
            raise ShapeError(f"{self.name}: refs: expected ({len(z)}, {self.refs.shape[1]}) for {len(z)} knots, "
                             f"got {self.refs.shape}")
        return z - self.refs

    def knot_values(self, knots, scale):
        r = self.knot_residuals(knots)
        return 0.5 * scale * self.weight * ((r @ self.W) * r).sum(axis=1)

    def add_knot_derivatives(self, d, knots, w, r):
        Ws = w[0] * self.W  # w = scale · weight · a, a all ones
        if self.on == "state":
            d.lx += r @ Ws.T
            d.lxx += Ws
        else:
            d.lu += r @ Ws.T
            d.luu += Ws


class ConstraintPenalty(CostTerm):
    """The rows g(x) <= 0 of a constraint set as an augmented-Lagrangian term
    (Powell-Hestenes-Rockafellar), with penalties μ_j (``weights``) and
    multipliers λ_kj >= 0 per knot (``lambdas``, default 0):

        Σ_j (max(0, μ_j g_j + λ_kj)² - λ_kj²) / (2 μ_j)
            = ½ μ_j max(0, g_j + λ_kj/μ_j)² - λ_kj²/(2 μ_j),

    with λ = 0 the squared hinge ½ Σ_j μ_j max(0, g_j)².  The value and
    gradient Σ_j max(0, μ_j g_j + λ_kj) G_j are continuous; the Hessian is the
    Gauss-Newton one, Gᵀ diag(μ_j [μ_j g_j + λ_kj > 0]) G, G = dg/dx.  Where
    the constraint set's points have no offsets, the term reads its frames'
    positions and Jacobians from the knots (the rollout's tracked frames,
    ``frames``); otherwise the set computes them from its arm.

    Args:
        constraints: a ``stack.constraints.ConstraintSet`` (anything with
            ``m``, ``frames``, ``needs_rotation``, ``evaluate`` and ``linearize``).
        weights: [m] per-row penalties μ_j > 0 (default ``constraints.weights``).
        lambdas: [n, m] multipliers of the n knots the term is evaluated at
            (>= 0; default none: the squared hinge).
    """

    def __init__(self, constraints, weights=None, name: str = "constraint_penalty", lambdas=None):
        self.name, self.weight, self.constraints = name, 1.0, constraints
        m = constraints.m
        self.a = _activation(constraints.weights if weights is None else weights, m, name)
        if lambdas is not None:
            lambdas = expect_finite(np.asarray(lambdas, dtype=float), f"{name}: lambdas")
            if lambdas.ndim != 2 or lambdas.shape[1] != m or np.any(lambdas < 0):
                raise ShapeError(f"{name}: lambdas: expected (n, {m}) multipliers >= 0, got {lambdas.shape}")
            if m and np.any(self.a <= 0):
                raise ValueError(f"{name}: weights must be > 0 with multipliers")
        self.lambdas = lambdas
        self.frames = () if constraints.needs_rotation else tuple(constraints.frames)
        self._rows_in = {}  # a trajectory's frame names -> the rows of self.frames in them

    def _frame_data(self, knots, jacobians: bool):
        if self.frames and knots.frames is not None:
            idx = self._rows_in.get(knots.frames)
            if idx is None and all(f in knots.frames for f in self.frames):
                idx = self._rows_in[knots.frames] = np.array([knots.frames.index(f) for f in self.frames])
            if idx is not None:  # the trajectory's own arrays, its frames picked out
                p = knots.P[idx].transpose(1, 0, 2)
                if not jacobians:
                    return p, None
                if knots.PJ is None:
                    return None, None
                return p, knots.PJ[idx].transpose(1, 0, 2, 3)
        if not self.frames or any(f not in knots.p for f in self.frames):
            return None, None
        p = np.stack([knots.p[f] for f in self.frames], axis=1)
        if not jacobians:
            return p, None
        if not knots.J or any(f not in knots.J for f in self.frames):
            return None, None
        return p, np.stack([knots.J[f] for f in self.frames], axis=1)

    def rows_along(self, traj, jacobians: bool):
        """(g [N+1, m], G [N+1, m, nx] or None) at every knot of a ``models.Trajectory``
        (its tracked frames where they serve, linearised for G)."""
        knots = Knots(traj.xs, None)
        knots.frames, knots.P, knots.PJ = tuple(traj.frames), traj.p, (traj.J if traj.linearized else None)
        p, J = self._frame_data(knots, jacobians)
        if jacobians:
            return self.constraints.linearize(traj.xs, p, J)
        return self.constraints.evaluate(traj.xs, p), None

    def _lambdas(self, n):
        if self.lambdas is None:
            return 0.0
        if len(self.lambdas) != n:
            raise ShapeError(f"{self.name}: lambdas: expected ({n}, {self.constraints.m}) for {n} knots, "
                             f"got {self.lambdas.shape}")
        return self.lambdas

    def knot_residuals(self, knots):
        p, _ = self._frame_data(knots, False)
        return np.maximum(self.constraints.evaluate(knots.xs, p), 0.0)

    def knot_values(self, knots, scale):
        if self.lambdas is None:
            return super().knot_values(knots, scale)
        p, _ = self._frame_data(knots, False)
        g = self.constraints.evaluate(knots.xs, p)
        lam, mu = self._lambdas(len(g)), self.weight * self.a
        c = np.maximum(mu * g + lam, 0.0)
        return 0.5 * scale * ((c * c - lam * lam) / mu).sum(axis=1)

    def add_knot_derivatives(self, d, knots, w, r):
        if not self.constraints.m:
            return
        p, J = self._frame_data(knots, True)
        g, G = self.constraints.linearize(knots.xs, p, J)
        # w = scale · μ; the multiplier term scaled alike: scale · max(0, μ g + λ) = max(0, w g + scale λ).
        s = w / (self.weight * self.a) if self.lambdas is not None else 0.0
        c = np.maximum(w * g + s * self._lambdas(len(g)), 0.0)
        d.lx += np.matmul(c[:, None, :], G)[:, 0]
        active = w * (c > 0)
        d.lxx += np.matmul(G.transpose(0, 2, 1), active[:, :, None] * G)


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
