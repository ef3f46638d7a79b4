"""Closed-loop performance figures from a sampled run.

All take time-first arrays: t [T] (s), q or x [T, n], u [T, nu] (N·m).
The error is e = q_ref - q (rad); ``band`` is the settling band (rad).
"""

from __future__ import annotations

import numpy as np


def settling_time(t, e, band: float) -> float:
    """First time after which max_i |e_i| stays within ``band`` (s); inf if never."""
    err = np.max(np.abs(np.atleast_2d(np.asarray(e).T).T), axis=1)
    outside = np.nonzero(err > band)[0]
    if len(outside) == 0:
        return float(t[0])
    last = outside[-1]
    return float(t[last + 1]) if last + 1 < len(t) else float("inf")


def overshoot(q, q_ref, q0) -> float:
    """Largest overshoot past the target, over the joints that moved (a step
    of at least 10 % of the largest one), as a percentage of each joint's
    step |q_ref - q0|; 0 when nothing moved."""
    q, q_ref, q0 = np.asarray(q), np.asarray(q_ref), np.asarray(q0)
    step = q_ref[0] - q0 if q_ref.ndim == 2 else q_ref - q0
    target = q_ref if q_ref.ndim == 1 else q_ref[-1]
    moved = np.abs(step) > max(1e-6, 0.1 * float(np.max(np.abs(step))))
    if not moved.any():
        return 0.0
    past = (q[:, moved] - target[moved]) * np.sign(step[moved])
    return float(max(0.0, np.max(past / np.abs(step[moved])) * 100.0))


def steady_state_error(t, e, tail: float = 0.1) -> float:
    """max_i mean |e_i| over the last ``tail`` fraction of the run (rad)."""
    e = np.asarray(e)
    k = max(1, int(round(len(t) * tail)))
    return float(np.max(np.mean(np.abs(e[-k:]), axis=0)))


def max_torque_ratio(u, limits) -> float:
    """max_k,i |u_k,i| / limit_i."""
    return float(np.max(np.abs(u) / np.asarray(limits)))


def saturated_fraction(u, limits, rtol: float = 1e-9) -> float:
    """Fraction of samples where some joint's |u| reaches its limit."""
    sat = np.abs(u) >= np.asarray(limits) * (1 - rtol)
    return float(np.mean(np.any(sat, axis=1)))


def effort(t, u) -> float:
    """sum_k |u_k|^2 dt_k (N²·m²·s)."""
    dt = np.diff(t, append=t[-1])
    return float(np.sum(np.sum(np.asarray(u) ** 2, axis=1) * dt))


def summary(t, q, q_ref, u_cmd, limits, *, q0=None, band: float = 1e-3) -> dict:
    """The standard figures of a run, as a JSON-ready dict.

    Args:
        t: [T] times (s).
        q: [T, n] joint positions (rad).
        q_ref: [T, n] or [n] desired positions (rad).
        u_cmd: [T, nu] commanded torques (N·m).
        limits: [nu] torque limits (N·m).
        q0: [n] start of the step, for the overshoot (default q[0]).
        band: settling band (rad).
    """
    q = np.asarray(q)
    q_ref = np.broadcast_to(np.asarray(q_ref), q.shape)
    e = q_ref - q
    return {
        "settling_time_s": settling_time(t, e, band),
        "settling_band_rad": band,
        "overshoot_percent": overshoot(q, q_ref, q[0] if q0 is None else q0),
        "steady_state_error_rad": steady_state_error(t, e),
        "final_error_rad": float(np.max(np.abs(e[-1]))),
        "max_abs_error_rad": float(np.max(np.abs(e))),
        "max_u_over_limit": max_torque_ratio(u_cmd, limits),
        "saturated_fraction": saturated_fraction(u_cmd, limits),
        "effort": effort(t, u_cmd),
    }
