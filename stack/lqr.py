"""Linear-quadratic regulators.

Discrete time, x+ = A x + B u, cost sum_k (x_k' Q x_k + u_k' R u_k) (+ x_N' Qf x_N):

    infinite horizon (``dlqr``): S = Q + A'SA - A'SB (R + B'SB)^-1 B'SA,
                                 K = (R + B'SB)^-1 B'SA
    finite horizon (``finite_horizon``), backward from S_N = Qf:
        K_k = (R_k + B_k' S_{k+1} B_k)^-1 B_k' S_{k+1} A_k
        S_k = Q_k + A_k' S_{k+1} (A_k - B_k K_k)

Continuous time (``lqr``), xdot = A x + B u, cost integral of x'Qx + u'Ru:
    0 = SA + A'S - S B R^-1 B' S + Q,  K = R^-1 B' S.

Q must be PSD up to the rounding of printed data (negative eigenvalues down to
-1e-3 ||Q||_2 are clipped to 1e-12 ||Q||_2, see ``check_weight``), R positive definite;
complex matrices are refused.

All return the gain in the convention u = -K x (about an operating point:
u = u_ref - K (x - x_ref)).  The algebraic Riccati equations are solved by scipy
(``solve_discrete_are``, ``solve_continuous_are``); the finite-horizon
recursion is the compiled one the other solvers share (iLQR's backward pass on
``models._numerics``' Riccati recursion).

``Stabiliser`` is LQR about an equilibrium (x_g, u_g) -- for an arm (q_g, v = 0)
with the gravity torque u_g = g(q_g) as feed-forward; ``TrackingPolicy`` is time-varying LQR
about a nominal trajectory (xs, us).

Sampling check (``sampling_check``).  A stabiliser of a continuous arm runs as a
sampled-data loop: the torque u_k = u_g - K (x_k - x_g) is held for dt.  About
the goal that loop is, exactly, dx_{k+1} = (Phi - Gamma K) dx_k with the
zero-order-hold discretisation of the continuous linearisation xdot = A_c x + B_c u,

    Phi = exp(A_c dt),   Gamma = int_0^dt exp(A_c s) ds B_c,

while the design sees its own discrete model (semi-implicit Euler: its
Jacobians A, B, which match Phi, Gamma only to first order in dt |lambda|).
Two rules follow:

- refuse (``ParameterError``) when the sampled loop diverges,
  rho(Phi - Gamma K) >= 1, whatever the design's eigenvalues claim;
- warn (``CoarseSamplingWarning``) when dt max|lambda(A_c)| > ``MAX_DT_LAMBDA`` = 1:
  a sample then spans more than one time constant of the fastest open-loop
  mode, where exp(z) = 1 + z + z^2/2 + ... is no longer dominated by the
  first-order term the Euler model keeps (|z|^2/2 > |z|/2), so the design's
  eigenvalues no longer describe the plant (e.g. a pendulum at dt = 0.5 s:
  design 0.61, the sampled loop 0.99).
"""

from __future__ import annotations

from dataclasses import dataclass

import warnings

import numpy as np
import scipy.linalg

from armstack.stack import _ilqr_kernels
from armstack.models.errors import (CoarseSamplingWarning, DefectError, EquilibriumError, LimitError,  # noqa: F401
                                    NotStabilizableError, ParameterError, ShapeError, SolverError, WeightError)
from armstack.models.checks import check_weight, expect_finite, expect_real, expect_vector
from armstack.stack.riccati import check_closed_loop, checked_problem, riccati


# ------------------------------------------------------------- regulators
def dlqr(A, B, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon discrete LQR.

    Args:
        A: [nx, nx], B: [nx, nu], Q: [nx, nx] PSD, R: [nu, nu] PD.

    Returns:
        (K [nu, nx], S [nx, nx]) with u = -K x; the closed loop A - B K is
        checked strictly stable, max |lambda| < 1 - tol with tol =
        ``CLOSED_LOOP_RTOL`` * max(1, ||A||_2, ||B K||_2) (``check_closed_loop``).

    Raises:
        ShapeError, DTypeError (complex input), NonFiniteError, WeightError,
        NotStabilizableError ((A, B) not stabilisable, or the closed loop not
        strictly stable: (A, Q) not detectable on the unit circle), SolverError.
    """
    A, B, Q, R = checked_problem(A, B, Q, R, discrete=True)
    S = riccati(A, B, Q, R, discrete=True)
    K = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
    check_closed_loop(A, B, K, discrete=True)
    return K, 0.5 * (S + S.T)


def lqr(A, B, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon continuous LQR.

    Args:
        A: [nx, nx], B: [nx, nu], Q: [nx, nx] PSD, R: [nu, nu] PD.

    Returns:
        (K [nu, nx], S [nx, nx]) with u = -K x; the closed loop A - B K is
        checked strictly stable, max Re(lambda) < -tol with tol =
        ``CLOSED_LOOP_RTOL`` * max(||A||_2, ||B K||_2) (``check_closed_loop``).

    Raises:
        ShapeError, DTypeError (complex input), NonFiniteError, WeightError,
        NotStabilizableError ((A, B) not stabilisable, or the closed loop not
        strictly stable: (A, Q) not detectable on the imaginary axis), SolverError.
    """
    A, B, Q, R = checked_problem(A, B, Q, R, discrete=False)
    S = riccati(A, B, Q, R, discrete=False)
    K = np.linalg.solve(R, B.T @ S)
    check_closed_loop(A, B, K, discrete=False)
    return K, 0.5 * (S + S.T)


def _stack(M, N, shape, name):
    """A single matrix broadcast to [N, *shape], or a checked [N, *shape] stack."""
    M = np.asarray(expect_real(M, name), dtype=float)
    if M.shape == shape:
        return np.broadcast_to(M, (N, *shape))
    if M.shape != (N, *shape):
        raise ShapeError(f"{name}: expected {shape} or {(N, *shape)}, got {M.shape}")
    return expect_finite(M, name)


def finite_horizon(As, Bs, Qs, Rs, Qf, *, N: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Finite-horizon, time-varying discrete LQR by the backward Riccati recursion.

    Args:
        As: [N, nx, nx] (or one [nx, nx] for all k), Bs: [N, nx, nu] (or one).
        Qs: [N, nx, nx] or [nx, nx], Rs: [N, nu, nu] or [nu, nu], Qf: [nx, nx].
        N: horizon, needed only when every matrix is constant.

    Returns:
        (Ks [N, nu, nx], Ss [N+1, nx, nx]); u_k = -Ks[k] x_k minimises
        sum_{k<N} x'Q_k x + u'R_k u + x_N' Qf x_N, and x_k' Ss[k] x_k is the
        cost-to-go.
    """
    As_arr, Bs_arr = np.asarray(expect_real(As, "As"), dtype=float), np.asarray(expect_real(Bs, "Bs"), dtype=float)
    if N is None:
        for M in (As_arr, Bs_arr, np.asarray(Qs), np.asarray(Rs)):
            if M.ndim == 3:
                N = M.shape[0]
                break
        else:
            raise ValueError("finite_horizon: N is required when every matrix is constant")
    if N < 1:
        raise ValueError(f"N: expected an integer >= 1, got {N!r}")
    nx = As_arr.shape[-1]
    nu = Bs_arr.shape[-1]
    As_arr = _stack(As_arr, N, (nx, nx), "As")
    Bs_arr = _stack(Bs_arr, N, (nx, nu), "Bs")
    Qs_arr = _stack(Qs, N, (nx, nx), "Qs")
    Rs_arr = _stack(Rs, N, (nu, nu), "Rs")
    checked = []
    for name, stack_, n, definite in (("Qs", Qs_arr, nx, False), ("Rs", Rs_arr, nu, True)):
        # The checked (symmetrised, rounding-clipped) weights are the ones used.
        if stack_.strides[0] == 0:
            checked.append(np.broadcast_to(check_weight(stack_[0], n, name, definite=definite), stack_.shape))
        else:
            checked.append(np.stack([check_weight(stack_[k], n, f"{name}[{k}]", definite=definite)
                                     for k in range(N)]))
    Qs_arr, Rs_arr = checked
    Qf = check_weight(Qf, nx, "Qf", definite=False)
    # The compiled recursion (iLQR's backward pass, ``models._numerics``' knot
    # recursion) with lx = lu = 0, lux = 0, no regularisation and no bounds.
    def f(M):
        return np.require(M, dtype=float, requirements=["C", "W"])

    zx, zu, inf = np.zeros((N, nx)), np.zeros((N, nu)), np.full(nu, np.inf)
    gains, Ss = np.empty((N, nu, nx)), np.empty((N + 1, nx, nx))  # du = gains dx
    ok, _, _, _ = _ilqr_kernels.backward(f(As_arr), f(Bs_arr), zx, zu, f(Qs_arr), f(Rs_arr), np.zeros((N, nu, nx)),
                                         np.zeros(nx), f(Qf), zu, -inf, inf, zu, 0.0, False, False, 100, 1e-5, 0.1,
                                         np.empty((N, nu)), gains, False, 0.0, Ss)
    if not ok:
        raise SolverError("finite_horizon: R_k + B_k' S_k+1 B_k is not positive definite or not finite")
    return -gains, Ss


# ------------------------------------------------------------- policies
@dataclass(frozen=True)
class TrackingPolicy:
    """Time-varying LQR about a nominal trajectory:
    u_k = us[k] - Ks[k] (x - xs[k]), k = floor(t / dt).

    Attributes:
        xs: [N+1, nx] nominal states, us: [N, nu] nominal controls,
        Ks: [N, nu, nx] gains, dt: step (s), u_lower/u_upper: [nu] bounds.
        Past the horizon the last knot's policy (xs[N-1], us[N-1], Ks[N-1])
        holds; hand over to a stabiliser to hold the final state properly.
    """

    xs: np.ndarray
    us: np.ndarray
    Ks: np.ndarray
    dt: float
    u_lower: np.ndarray
    u_upper: np.ndarray

    @property
    def horizon(self) -> int:
        return len(self.us)

    def index(self, t: float) -> int:
        return int(min(max(np.floor(t / self.dt + 1e-9), 0), self.horizon - 1))

    def control(self, k: int, x) -> np.ndarray:
        """u at knot k (clipped into the bounds) for measured state x [nx]."""
        x = expect_vector(x, self.xs.shape[1], "x")
        k = int(min(max(k, 0), self.horizon - 1))
        u = self.us[k] - self.Ks[k] @ (x - self.xs[k])
        return np.clip(u, self.u_lower, self.u_upper)


# A plan (xs, us) follows the model when every knot's defect f(x_k, u_k) - x_{k+1}
# is at most DEFECT_RATE * dt * max(1, |xs|_inf) + 8 eps max(1, |xs|_inf): the
# tolerance of ``check_equilibrium`` (1e-6 per second of the state's scale), far
# above the rounding of a rollout of the same model (iLQR's plans: ~1e-15) and
# far below the defect of a plan that ignores the dynamics.
DEFECT_RATE = 1e-6


def check_defects(dynamics, xs, us, fxs_next=None) -> np.ndarray:
    """The defects [N, nx] f(xs[k], us[k]) - xs[k+1] of a plan (xs [N+1, nx], us [N, nu]),
    checked within ``DEFECT_RATE`` dt max(1, |xs|) (+ rounding); ``fxs_next`` [N, nx]:
    the next states if already computed.

    Raises:
        DefectError: naming the worst knot, its defect and the state entries it is in.
    """
    xs = np.asarray(xs, dtype=float)
    N = len(us)
    if fxs_next is None:
        fxs_next = np.array([dynamics.step(xs[k], us[k]) for k in range(N)]).reshape(N, -1)
    defects = fxs_next - xs[1:N + 1]
    scale = max(1.0, float(np.max(np.abs(xs), initial=0.0)))
    dt = float(dynamics.dt)
    tol = (DEFECT_RATE * dt + 8 * np.finfo(float).eps) * scale
    size = np.max(np.abs(defects), axis=1, initial=0.0)
    if N and not np.all(size <= tol):
        k = int(np.argmax(np.where(np.isnan(size), np.inf, size)))
        names = _state_names(dynamics)
        order = np.argsort(-np.abs(defects[k]), kind="stable")[:4]
        where = ", ".join(f"{names[i]} {defects[k, i]:.4g}" for i in order if abs(defects[k, i]) > tol)
        raise DefectError(
            f"xs, us: the plan breaks the dynamics: the worst knot k = {k} has defect "
            f"|f(x_k, u_k) - x_(k+1)| = {size[k]:.4g} ({where}); {int(np.sum(~(size <= tol)))} of {N} knots exceed "
            f"{tol:.3g} ({DEFECT_RATE:g}/s x dt = {dt:g} s x the state's scale {scale:.3g}); expected a plan of this "
            f"model, e.g. xs = dynamics.rollout(xs[0], us) or an iLQR solution")
    return defects


def tvlqr(dynamics, xs, us, Q, R, Qf) -> TrackingPolicy:
    """Time-varying LQR gains about (xs, us) for a ``DiscreteDynamics``.

    Args:
        dynamics: the model (its ``linearize_along`` or ``derivatives_along`` linearises it).
        xs: [N+1, nx], us: [N, nu] nominal trajectory: a plan of this model,
            its defects f(x_k, u_k) - x_{k+1} within ``check_defects``' tolerance.
        Q: [nx, nx], R: [nu, nu], Qf: [nx, nx] tracking weights.

    Raises:
        ShapeError, NonFiniteError: xs, us.
        DefectError: a plan that breaks the dynamics, naming the worst knot.
    """
    xs = np.asarray(xs, dtype=float)
    us = np.asarray(us, dtype=float)
    if xs.ndim != 2 or us.ndim != 2 or xs.shape[0] != us.shape[0] + 1:
        raise ShapeError(f"xs, us: expected [N+1, nx] and [N, nu], got {xs.shape} and {us.shape}")
    linearize_along = getattr(dynamics, "linearize_along", None)
    if linearize_along is not None:
        fxs, fus, nxt = linearize_along(xs, us)
    else:
        (fxs, fus), nxt = dynamics.derivatives_along(xs, us), None
    expect_finite(xs, "xs")
    check_defects(dynamics, xs, us, nxt)
    Ks, _ = finite_horizon(fxs, fus, Q, R, Qf)
    return TrackingPolicy(xs.copy(), us.copy(), Ks, dynamics.dt,
                          np.asarray(dynamics.u_lower, float), np.asarray(dynamics.u_upper, float))


# dt max|lambda(A_c)| above which the design model no longer describes the
# plant's fastest open-loop mode (see the module docstring).
MAX_DT_LAMBDA = 1.0
# dt * rate below which a discrete design is decided by rounding, rate = ||A - I||_2 / dt
# (1/s) the model's fastest rate of change: one step then changes the state by less
# than 1e-6 of itself, A - I keeps under 10 significant digits (eps / 1e-6), and the
# discrete Riccati equation and its stabilisability test see a model with |lambda| = 1
# modes only (e.g. the UR5 at dt = 1e-8 s, rate 45 1/s: "not stabilisable").
MIN_DT_RATE = 1e-6


def zoh(A_c, B_c, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (Phi [nx, nx], Gamma [nx, nu]) of
    xdot = A_c x + B_c u over dt (s): Phi = exp(A_c dt), Gamma = int_0^dt exp(A_c s) ds B_c."""
    A_c, B_c = np.asarray(A_c, dtype=float), np.asarray(B_c, dtype=float)
    nx, nu = B_c.shape
    M = np.zeros((nx + nu, nx + nu))
    M[:nx, :nx], M[:nx, nx:] = A_c, B_c
    E = scipy.linalg.expm(M * dt)
    return E[:nx, :nx], E[:nx, nx:]


@dataclass(frozen=True)
class SamplingCheck:
    """How a gain K, held for dt, acts on a continuous linearisation (A_c, B_c).

    Attributes:
        dt: the sample period (s).
        sampled_radius: spectral radius of Phi - Gamma K (``zoh``): < 1 iff
            the sampled loop converges.
        open_loop_rate: max |lambda(A_c)| (1/s), the fastest open-loop mode.
        dt_lambda: dt * open_loop_rate (coarse above ``MAX_DT_LAMBDA``).
    """

    dt: float
    sampled_radius: float
    open_loop_rate: float
    dt_lambda: float


def sampling_check(A_c, B_c, K, dt: float) -> SamplingCheck:
    """The ``SamplingCheck`` of the gain K [nu, nx] held for dt on xdot = A_c x + B_c u."""
    Phi, Gamma = zoh(A_c, B_c, dt)
    radius = float(np.max(np.abs(np.linalg.eigvals(Phi - Gamma @ K))))
    rate = float(np.max(np.abs(np.linalg.eigvals(A_c))))
    return SamplingCheck(dt=float(dt), sampled_radius=radius, open_loop_rate=rate, dt_lambda=float(dt) * rate)


# A goal (x_g, u_g) is an equilibrium of the discrete model when one step leaves it
# where it is, |f(x_g, u_g) - x_g|_inf <= tol with
#     tol = EQUILIBRIUM_RATE * dt * max(1, |x_g|_inf) + 8 eps max(1, |x_g|_inf):
# a residual rate of change of 1e-6 per second of the state's scale (for an arm a
# residual acceleration of 1e-6 rad/s^2 per rad), plus the rounding of the sum x + dt xdot.
EQUILIBRIUM_RATE = 1e-6


def _state_names(dynamics) -> list[str]:
    """A name for each state entry: "q[joint]"/"v[joint]" for an arm, "x[i]" otherwise."""
    arm = getattr(dynamics, "arm", None)
    nx = dynamics.nx
    if arm is not None and getattr(dynamics, "nq", arm.nq) == arm.nq and arm.nq + arm.nv == nx \
            and arm.nq == arm.nv:
        return [f"q[{j!r}]" for j in arm.joint_names] + [f"v[{j!r}]" for j in arm.joint_names]
    return [f"x[{i}]" for i in range(nx)]


def check_equilibrium(dynamics, x_goal, u_goal, name: str = "x_goal, u_goal") -> None:
    """Check that (x_goal [nx], u_goal [nu]) is an equilibrium of the discrete model,
    |f(x_g, u_g) - x_g|_inf <= ``EQUILIBRIUM_RATE`` dt max(1, |x_g|) (+ rounding).

    Raises:
        EquilibriumError: naming the state entries (for an arm the joints whose
            position or velocity one step changes), their change and the tolerance.
    """
    x_goal = np.asarray(x_goal, dtype=float)
    scale = max(1.0, float(np.max(np.abs(x_goal), initial=0.0)))
    dt = float(dynamics.dt)
    tol = (EQUILIBRIUM_RATE * dt + 8 * np.finfo(float).eps) * scale
    with np.errstate(all="ignore"):
        step = np.asarray(dynamics.step(x_goal, u_goal), dtype=float)
    moved = step - x_goal
    bad = ~(np.abs(moved) <= tol)
    if not bad.any():
        return
    names = _state_names(dynamics)
    idx = np.flatnonzero(bad)
    idx = idx[np.argsort(-np.abs(moved[idx]), kind="stable")]  # the largest changes first
    worst = ", ".join(f"{names[i]} by {moved[i]:.4g} ({moved[i] / dt:.4g}/s)" for i in idx[:6])
    arm = getattr(dynamics, "arm", None)
    hint = ""
    if arm is not None:
        hint = "; for an arm take (x_g, u_g) = arm.equilibrium(q_g)"
        if len(arm.actuated_joints) < arm.nv:
            hint += (f", which refuses a posture whose gravity loads an unactuated joint of {arm.name!r} "
                     f"(actuated: {list(arm.actuated_joints)})")
    raise EquilibriumError(
        f"{name}: x_g = {np.round(x_goal, 6).tolist()}, u_g = {np.round(np.asarray(u_goal, float), 6).tolist()} is "
        f"no equilibrium of the model: one step of dt = {dt:g} s changes {worst}; expected "
        f"|f(x_g, u_g) - x_g| <= {tol:.3g} ({EQUILIBRIUM_RATE:g}/s x dt x the state's scale {scale:.3g}){hint}")


class Stabiliser:
    """LQR about an equilibrium (x_g, u_g) of a discretised model, with u_g (for
    an arm the gravity torque g(q_g), see ``Arm.equilibrium``) as feed-forward:
    u = u_g - K (x - x_g).

    The dynamics are linearised at (x_g, u_g) with their exact Jacobians and K
    comes from ``dlqr``; with ``continuous=True``, the continuous linearisation
    (``dynamics.continuous_derivatives``) and ``lqr`` are used instead.  The
    controller's period is ``dynamics.dt``, its torque bounds the dynamics'
    ``u_lower``/``u_upper``.

    For a model with a continuous linearisation (an arm) the gain is checked
    as it will run, held for dt on the continuous plant (``sampling_check``,
    the rules in the module docstring): ``self.sampling`` holds the result.

    Args:
        dynamics: the controller's model, e.g. ``arm.discretize(dt)``.
        x_goal: [nx] equilibrium state.
        u_goal: [nu] torque that holds it (N·m).
        Q: [nx, nx] state weight (default identity), R: [nu, nu] (default I).
        continuous: design on the continuous-time model.
        check_sampling: False skips the check (a loop closed on the discrete
            model itself, which the design describes exactly).

    Raises:
        LimitError: u_goal is beyond a torque bound (the joint is named).
        EquilibriumError: (x_goal, u_goal) is not an equilibrium of the model
            (``check_equilibrium``), naming the joints that one step moves.
        ParameterError: dt is too coarse: the gain held for dt makes the
            continuous plant diverge, rho(Phi - Gamma K) >= 1; or too fine for
            a discrete design, dt ||A - I||_2 / dt < ``MIN_DT_RATE`` (the state
            changes by less than 1e-6 of itself in one step).

    Warns:
        CoarseSamplingWarning: dt max|lambda(A_c)| > ``MAX_DT_LAMBDA``.
    """

    def __init__(self, dynamics, x_goal, u_goal, Q=None, R=None, *, continuous: bool = False,
                 check_sampling: bool = True):
        self.dynamics = dynamics
        self.dt = dynamics.dt
        nx, nu = dynamics.nx, dynamics.nu
        self.x_goal = expect_vector(x_goal, nx, "x_goal").copy()
        self.u_goal = expect_vector(u_goal, nu, "u_goal").copy()
        self.u_lower = np.asarray(dynamics.u_lower, dtype=float)
        self.u_upper = np.asarray(dynamics.u_upper, dtype=float)
        over = (self.u_goal > self.u_upper) | (self.u_goal < self.u_lower)
        if over.any():
            i = int(np.argmax(over))
            arm = getattr(dynamics, "arm", None)
            names = getattr(arm, "actuated_joints", getattr(arm, "joint_names", None))
            joint = f"joint {names[i]!r}" if names is not None else f"input {i}"
            raise LimitError(
                f"u_goal: the goal needs a holding torque of {self.u_goal[i]:.4g} N·m at {joint}, outside "
                f"its bounds [{self.u_lower[i]:.4g}, {self.u_upper[i]:.4g}] N·m: it cannot be held there"
            )
        check_equilibrium(dynamics, self.x_goal, self.u_goal)
        self.Q = np.eye(nx) if Q is None else check_weight(Q, nx, "Q", definite=False)
        self.R = np.eye(nu) if R is None else check_weight(R, nu, "R", definite=True)
        self.continuous = continuous
        if continuous:
            self.A, self.B = dynamics.continuous_derivatives(self.x_goal, self.u_goal)
            self.K, self.S = lqr(self.A, self.B, self.Q, self.R)
        else:
            self.A, self.B = dynamics.derivatives(self.x_goal, self.u_goal)
            self._check_fine_sampling()
            self.K, self.S = dlqr(self.A, self.B, self.Q, self.R)
        self.sampling = self._check_sampling() if check_sampling else None

    def _check_fine_sampling(self) -> None:
        """Refuse a dt too small for a discrete design: dt * rate < ``MIN_DT_RATE``,
        rate = ||A - I||_2 / dt (else ||B||_2 / dt), the model's fastest rate of change."""
        dt = float(self.dt)
        change = float(np.linalg.norm(self.A - np.eye(len(self.A)), 2)) or float(np.linalg.norm(self.B, 2))
        rate = change / dt
        if change and change < MIN_DT_RATE:
            upper = ""
            linearise = getattr(self.dynamics, "continuous_derivatives", None)
            if linearise is not None:  # the coarse end: the sampling rule (module docstring)
                fastest = float(np.max(np.abs(np.linalg.eigvals(linearise(self.x_goal, self.u_goal)[0]))))
                upper = f" (and <= {MAX_DT_LAMBDA / fastest:.3g} s, dt·|lambda| <= {MAX_DT_LAMBDA:g})" if fastest else ""
            raise ParameterError(
                f"dt: {self.dt!r} s is too small for a discrete LQR design on this model: one step changes the "
                f"state by {change:.3g} of itself (||A - I|| = dt x {rate:.4g} 1/s, the model's fastest rate), "
                f"below {MIN_DT_RATE:g}, where rounding decides the discrete Riccati equation; expected dt >= "
                f"{MIN_DT_RATE / rate:.3g} s{upper}, or design in continuous time (continuous=True)")

    def _check_sampling(self) -> SamplingCheck | None:
        """Apply the sampling rules (module docstring) to K held for dt on the
        continuous linearisation at the goal; None for a model without one."""
        linearise = getattr(self.dynamics, "continuous_derivatives", None)
        if linearise is None:
            return None
        A_c, B_c = (self.A, self.B) if self.continuous else linearise(self.x_goal, self.u_goal)
        check = sampling_check(A_c, B_c, self.K, self.dt)
        design = float(np.max(np.abs(np.linalg.eigvals(self.A - self.B @ self.K)))) if not self.continuous else None
        claim = f"the design claims {design:.4g}" if design is not None else "designed in continuous time"
        if not check.sampled_radius < 1.0:
            raise ParameterError(
                f"dt: {self.dt!r} s is too coarse for this LQR: held for dt on the arm's continuous "
                f"linearisation, u = u_g - K (x - x_g) diverges (spectral radius of the sampled loop "
                f"{check.sampled_radius:.4g} >= 1, {claim}; fastest open-loop mode {check.open_loop_rate:.4g} 1/s, "
                f"dt·|lambda| = {check.dt_lambda:.3g}); expected dt <= {MAX_DT_LAMBDA / check.open_loop_rate:.3g} s")
        if check.dt_lambda > MAX_DT_LAMBDA:
            warnings.warn(
                f"dt = {self.dt!r} s is coarse for the fastest open-loop mode ({check.open_loop_rate:.4g} 1/s, "
                f"dt·|lambda| = {check.dt_lambda:.3g} > {MAX_DT_LAMBDA:g}): the sampled loop's spectral radius is "
                f"{check.sampled_radius:.4g} ({claim}); sample at dt <= "
                f"{MAX_DT_LAMBDA / check.open_loop_rate:.3g} s", CoarseSamplingWarning, stacklevel=3)
        return check

    def control(self, x, *, clip: bool = True) -> np.ndarray:
        """u = u_g - K (x - x_g) [nu], clipped into the torque limits unless clip=False."""
        x = expect_vector(x, self.x_goal.size, "x")
        u = self.u_goal - self.K @ (x - self.x_goal)
        return np.clip(u, self.u_lower, self.u_upper) if clip else u

    def closed_loop_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A - B K (discrete: inside the unit circle)."""
        return np.linalg.eigvals(self.A - self.B @ self.K)

    def cost_to_go(self, x) -> float:
        """(x - x_g)' S (x - x_g): the LQR value, a Lyapunov function near x_g."""
        dx = expect_vector(x, self.x_goal.size, "x") - self.x_goal
        return float(dx @ self.S @ dx)
