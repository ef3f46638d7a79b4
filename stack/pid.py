"""Discrete-time joint-space PID/PD control with saturation and anti-windup.

For each joint, at sample k (period dt), with measured x_k = [q_k, v_k] and
desired x_ref = [q_ref, v_ref]:

    e_k = q_ref - q_k                                   (position error, rad)
    I_k = I_{k-1} + e_k dt                              (integral, rad s)
    D_k = de/dt, from the measurement (not the error, so a step in q_ref does
          not kick the output):
            "velocity":   D_k = v_ref - v_k             (arms measure v)
            "difference": D_k = v_ref - (q_k - q_{k-1}) / dt   (the seed's form)
          optionally low-pass filtered, first order with time constant tau_d:
            D_f,k = a D_f,k-1 + (1 - a) D_k,   a = tau_d / (tau_d + dt)
    u_raw = u_ff + Kp e_k + Ki I_k + Kd D_f,k,  u_ff = g(q_k) with gravity
            compensation (the controller's own model), else 0
    u_k   = clip(u_raw, -u_max, u_max)                  (saturation, N·m)

Anti-windup, when u_raw is clipped:
    "none":             I_k as above (the integrator winds up);
    "clamp":            conditional integration: I_k = I_{k-1} on the joints
                        where the output is saturated and e_k pushes further
                        into saturation;
    "back_calculation": I_k += dt (u_k - u_raw) / (Ki T_t), bleeding the
                        integrator at the tracking time constant T_t.

Underactuated arms: with ``joints`` (``PID.for_arm`` passes the arm's
actuated joints) the law runs on those joints only: e, I, D and u have one
entry per controlled joint [nu], read from the full measured state [2n];
the gravity feed-forward is the controlled joints' entries of g(q).  With
gravity compensation a set-point (v_ref = 0) whose gravity torque loads an
uncontrolled joint, |g_i(q_ref)| > 1e-9 max(1, |g(q_ref)|) (``Arm.equilibrium``'s
tolerance), is refused: no torque of the controlled joints holds it there.

The controller is a pure function of its state: ``update(state, x, x_ref)``
returns ``(u, new_state)``, so a Drake block can keep the state in its Context.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.checks import expect_option, expect_positive, expect_vector, gain_vector
from armstack.models.errors import ActuationError

ANTI_WINDUP = ("none", "clamp", "back_calculation")
DERIVATIVE = ("velocity", "difference")


@dataclass(frozen=True)
class PIDState:
    """Memory of the controller between samples.

    Attributes:
        integral: [nu] I_{k-1} (rad s), one entry per controlled joint.
        q_prev: [nu] q_{k-1} (rad), used by the "difference" derivative.
        d_filtered: [nu] D_f,k-1 (rad/s).
        started: False before the first sample.
    """

    integral: np.ndarray
    q_prev: np.ndarray
    d_filtered: np.ndarray
    started: bool = False

    def to_vector(self) -> np.ndarray:
        """[3nu + 1] packed form, for a Drake discrete state."""
        return np.concatenate((self.integral, self.q_prev, self.d_filtered, [float(self.started)]))

    @classmethod
    def from_vector(cls, z: np.ndarray) -> PIDState:
        n = (len(z) - 1) // 3
        return cls(z[:n].copy(), z[n : 2 * n].copy(), z[2 * n : 3 * n].copy(), bool(z[-1] > 0.5))


class PID:
    """Joint-space PID (PD when ``ki`` is 0) for an n-joint arm.

    Args:
        n: number of joints (the measured state is [q, v] [2n]).
        dt: sample period (s).
        kp, ki, kd: gains, scalars or [nu] (N·m/rad, N·m/(rad s), N·m s/rad).
        u_max: [nu] saturation |u_i| <= u_max[i] (N·m); default none.
        anti_windup: "none", "clamp" or "back_calculation".
        tracking_time: T_t of back-calculation (s); default sqrt(Ti Td) with
            Ti = Kp/Ki, Td = Kd/Kp (the slowest joint), else 10 dt.
        derivative: "velocity" (measured v) or "difference" (of measured q).
        tau_d: derivative filter time constant (s); None or 0 for no filter.
        gravity: a callable q -> g(q) [n] (e.g. ``arm.gravity`` of the
            controller's own model) for gravity-compensation feed-forward.
        joints: [nu] indices (in q order) of the controlled joints, the
            torque output's order; default every joint (nu = n).
        joint_names: [n] names of the joints (for messages); default "joint i".

    Raises (``update``):
        ActuationError: with gravity compensation and uncontrolled joints, a
            set-point x_ref (v_ref = 0) whose gravity loads an uncontrolled joint.
    """

    def __init__(
        self,
        n: int,
        dt: float,
        *,
        kp,
        ki=0.0,
        kd=0.0,
        u_max=None,
        anti_windup: str = "clamp",
        tracking_time: float | None = None,
        derivative: str = "velocity",
        tau_d: float | None = None,
        gravity=None,
        joints=None,
        joint_names=None,
    ):
        self.n = int(n)
        self.joint_names = tuple(joint_names) if joint_names is not None else tuple(f"joint {i}" for i in range(n))
        self.joints = _joint_indices(joints, self.n)
        self.nu = nu = len(self.joints)
        self._all = nu == self.n
        self.dt = expect_positive(dt, "dt")
        self.kp = gain_vector(kp, nu, "kp")
        self.ki = gain_vector(ki, nu, "ki")
        self.kd = gain_vector(kd, nu, "kd")
        self.u_max = np.full(nu, np.inf) if u_max is None else _limit_vector(u_max, nu)
        self.anti_windup = expect_option(anti_windup, ANTI_WINDUP, "anti_windup")
        self.derivative = expect_option(derivative, DERIVATIVE, "derivative")
        self.tau_d = 0.0 if tau_d is None else expect_positive(tau_d, "tau_d", allow_zero=True)
        self.tracking_time = self._tracking_time(tracking_time)
        self._has_integral = bool(np.any(self.ki > 0))
        self.gravity = gravity

    @classmethod
    def for_arm(cls, arm, dt: float, *, kp, kd, ki=0.0, gravity_compensation: bool = True, **kwargs) -> PID:
        """A PID on every actuated joint of ``arm`` (``arm.actuated_joints``;
        gains [nu]), saturating at its torque limits, with gravity compensation
        from ``arm`` (the controller's model)."""
        kwargs.setdefault("u_max", arm.torque_limits)
        kwargs.setdefault("joints", getattr(arm, "actuated_index", None))
        kwargs.setdefault("joint_names", getattr(arm, "joint_names", None))
        return cls(
            arm.nv,
            dt,
            kp=kp,
            ki=ki,
            kd=kd,
            gravity=arm.gravity if gravity_compensation else None,
            **kwargs,
        )

    def _check_set_point(self, q_ref) -> None:
        """Refuse a set-point q_ref [n] whose gravity loads an uncontrolled joint."""
        bad, g = _unheld(self, q_ref)
        if bad.size:
            joints = ", ".join(f"{self.joint_names[i]!r} ({g[i]:.4g} N·m)" for i in bad)
            held = [self.joint_names[i] for i in self.joints]
            raise ActuationError(
                f"x_ref: the set-point q_ref = {np.round(q_ref, 6).tolist()} cannot be held: gravity loads the "
                f"uncontrolled joints {joints}, which the PID's torques on {held} cannot hold (expected a posture "
                f"whose gravity torque on those joints is 0, such as arm.equilibrium accepts)")

    def _tracking_time(self, tracking_time):
        if tracking_time is not None:
            return expect_positive(tracking_time, "tracking_time")
        # Astrom & Hagglund's rule of thumb T_t = sqrt(Ti Td), Ti = Kp/Ki,
        # Td = Kd/Kp, taken on the joint with the slowest integrator.
        with np.errstate(divide="ignore", invalid="ignore"):
            ti = np.where(self.ki > 0, self.kp / self.ki, np.nan)
            td = np.where(self.kp > 0, self.kd / self.kp, np.nan)
            tt = np.sqrt(ti * td)
        tt = tt[np.isfinite(tt) & (tt > 0)]
        return float(np.max(tt)) if tt.size else 10 * self.dt

    @property
    def state_size(self) -> int:
        """Length of ``PIDState.to_vector()``."""
        return 3 * self.nu + 1

    def initial_state(self) -> PIDState:
        z = np.zeros(self.nu)
        return PIDState(z, z.copy(), z.copy(), False)

    def update(self, state: PIDState, x, x_ref, u_ff=None) -> tuple[np.ndarray, PIDState]:
        """One sample of the controller.

        Args:
            state: memory from the previous sample (``initial_state()`` first).
            x: [2n] measured state [q, v].
            x_ref: [2n] desired state [q_ref, v_ref].
            u_ff: [nu] optional feedforward torque (N·m), added before saturation.

        Returns:
            (u [nu] saturated torque on the controlled joints (N·m), next state).
        """
        n, dt = self.n, self.dt
        x = expect_vector(x, 2 * n, "x")
        x_ref = expect_vector(x_ref, 2 * n, "x_ref")
        q_full = x[:n]
        if self._all:
            q, v, q_ref, v_ref = q_full, x[n:], x_ref[:n], x_ref[n:]
        else:
            J = self.joints
            q, v, q_ref, v_ref = q_full[J], x[n:][J], x_ref[:n][J], x_ref[n:][J]
        e = q_ref - q
        if self.derivative == "velocity":
            d = v_ref - v
        else:
            q_prev = state.q_prev if state.started else q
            d = v_ref - (q - q_prev) / dt
        if self.tau_d > 0 and state.started:
            a = self.tau_d / (self.tau_d + dt)
            d = a * state.d_filtered + (1 - a) * d
        u_pd = self.kp * e + self.kd * d
        if self.gravity is not None:
            g = self.gravity(q_full)
            u_pd += g if self._all else g[self.joints]
            if not self._all and not np.any(x_ref[n:]):
                self._check_set_point(x_ref[:n])
        if u_ff is not None:
            u_pd += expect_vector(u_ff, self.nu, "u_ff")
        if not self._has_integral:  # PD: nothing to integrate or wind up
            u = np.clip(u_pd, -self.u_max, self.u_max)
            return u, PIDState(state.integral, q.copy(), d, True)
        integral = state.integral + e * dt
        u_raw = u_pd + self.ki * integral
        u = np.clip(u_raw, -self.u_max, self.u_max)
        if self.anti_windup == "clamp":
            # Hold the integrator where the output saturates and the error
            # would push it further in.
            winding = (u != u_raw) & (e * self.ki * (u_raw - u) > 0)
            if winding.any():
                integral = np.where(winding, state.integral, integral)
                u_raw = u_pd + self.ki * integral
                u = np.clip(u_raw, -self.u_max, self.u_max)
        elif self.anti_windup == "back_calculation":
            with np.errstate(divide="ignore", invalid="ignore"):
                bleed = np.where(self.ki > 0, (u - u_raw) / (self.ki * self.tracking_time), 0.0)
            integral = integral + dt * bleed
        return u, PIDState(integral, q.copy(), d, True)


def _unheld(pid, q_ref):
    """Indices of the uncontrolled joints that gravity loads at q_ref, and g(q_ref)."""
    g = np.asarray(pid.gravity(q_ref), dtype=float)
    rest = np.ones(pid.n, dtype=bool)
    rest[pid.joints] = False
    tol = 1e-9 * max(1.0, float(np.max(np.abs(g), initial=0.0)))
    return np.flatnonzero(rest & (np.abs(g) > tol)), g


def _joint_indices(joints, n: int) -> np.ndarray:
    """[nu] sorted distinct joint indices in [0, n) (default: all n)."""
    if joints is None:
        return np.arange(n)
    idx = np.asarray(joints).reshape(-1)
    if idx.size == 0 or idx.dtype.kind not in "iu" or np.any(idx < 0) or np.any(idx >= n) \
            or len(set(idx.tolist())) != idx.size or np.any(np.diff(idx) < 0):
        raise ValueError(f"joints: expected increasing distinct joint indices in [0, {n}), got {joints!r}")
    return idx.astype(int)


def _limit_vector(value, n: int) -> np.ndarray:
    """Saturation limits: scalar or [n], each > 0 (inf allowed: no limit)."""
    arr = np.asarray(value, dtype=float)
    arr = np.full(n, float(arr)) if arr.ndim == 0 else arr
    if arr.shape != (n,):
        from armstack.models.errors import ShapeError

        raise ShapeError(f"u_max: expected a scalar or shape ({n},), got {arr.shape}")
    bad = np.isnan(arr) | (arr <= 0)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"u_max[{i}]: expected a limit > 0, got {float(arr[i])!r}")
    return arr


def gains_for_bandwidth(arm, q=None, *, omega: float = 20.0, zeta: float = 1.0, ki_ratio: float = 0.0):
    """Per-joint PD(ID) gains from the arm's inertia: each joint behaves like
    a mass-spring-damper M_ii e'' + Kd e' + Kp e = 0 with natural frequency
    omega (rad/s) and damping ratio zeta:

        Kp = M_ii omega^2,   Kd = 2 zeta M_ii omega,   Ki = ki_ratio omega Kp

    Args:
        arm: the controller's ``models.Arm``.
        q: [nq] posture at which M(q) is taken (default ``arm.reference_q``).
        omega: closed-loop natural frequency (rad/s).
        zeta: damping ratio.
        ki_ratio: integral gain as a fraction of omega Kp (0: PD).

    Returns:
        (kp [nu], ki [nu], kd [nu]) for the actuated joints (``arm.actuated_joints``).
    """
    omega = expect_positive(omega, "omega")
    zeta = expect_positive(zeta, "zeta")
    m = np.diag(arm.mass_matrix(arm.reference_q if q is None else q))
    m = m[getattr(arm, "actuated_index", np.arange(m.size))]
    kp = m * omega**2
    return kp, ki_ratio * omega * kp, 2 * zeta * m * omega
