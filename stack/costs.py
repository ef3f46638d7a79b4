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
    (LOCAL_WORLD_ALIGNED)."""

    def __init__(self, arm, frame, target, weight=1.0, activation_weights=None, name="frame_translation"):
        self.name, self.weight, self.arm = name, float(weight), arm
        self.frame_id = arm.frame_id(frame)
        self.frame = frame
        self.frames = (frame,)
        self.target = expect_vector(np.asarray(target, dtype=float).reshape(-1), 3, f"{name}: target")
        self.a = _activation(activation_weights, 3, name)

    def knot_residuals(self, knots):
        return knots.p[self.frame] - self.target

    def add_knot_derivatives(self, d, knots, w, r):
        nq = self.arm.nq
        J = knots.J[self.frame]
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
            if type(t) not in kinds:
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
    """½ Σ_j a_j max(0, g_j(x))², the squared hinge of a constraint set's rows.

    The value and gradient are continuous; the Hessian is the Gauss-Newton
    one, Gᵀ diag(a_j [g_j > 0]) G, G = dg/dx.  Where the constraint set's
    points have no offsets, the term reads its frames' positions and
    Jacobians from the knots (the rollout's tracked frames, ``frames``);
    otherwise the set computes them from its arm.

    Args:
        constraints: a ``stack.constraints.ConstraintSet`` (anything with
            ``m``, ``frames``, ``needs_rotation``, ``evaluate`` and ``linearize``).
        weights: [m] per-row weights a_j (default ``constraints.weights``).
    """

    def __init__(self, constraints, weights=None, name: str = "constraint_penalty"):
        self.name, self.weight, self.constraints = name, 1.0, constraints
        m = constraints.m
        self.a = _activation(constraints.weights if weights is None else weights, m, name)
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

    def knot_residuals(self, knots):
        p, _ = self._frame_data(knots, False)
        return np.maximum(self.constraints.evaluate(knots.xs, p), 0.0)

    def add_knot_derivatives(self, d, knots, w, r):
        if not self.constraints.m:
            return
        p, J = self._frame_data(knots, True)
        g, G = self.constraints.linearize(knots.xs, p, J)
        r = np.maximum(g, 0.0)
        d.lx += np.matmul((w * r)[:, None, :], G)[:, 0]
        active = w * (g > 0)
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
