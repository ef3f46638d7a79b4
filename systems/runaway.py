"""When a simulated run "ran away" -- diverged, rather than moved: a state no
arm reaches (non-finite, a joint faster than ``RUNAWAY_SPEED``, or turned far
beyond any plausible range).  ``systems.diagram.simulate`` tests every
integrator step's state against ``plausible_box`` and stops a run outside it
with ``runaway``'s reason."""

from __future__ import annotations

import numpy as np

# The plausible ranges.  Speeds:
RUNAWAY_SPEED = 1e3  # rad/s: a joint this fast is a blow-up, not motion
# Positions: a joint more than this many turns beyond a finite limit (a real arm
# would have hit its stop; a continuous plant does not enforce limits) ...
RUNAWAY_TURNS_PAST_LIMIT = 2
# ... or, on an unbounded side (a continuous joint, the double pendulum), more
# than this many turns from zero.  An unbounded joint may legitimately spin (an
# open-loop swing-up on a mismatched pendulum turns ~30 times in 6 s at 500 rad/s);
# 1000 turns (6283 rad) takes over 6 s even at RUNAWAY_SPEED: a divergence.
RUNAWAY_TURNS_UNBOUNDED = 1000


def runaway_bounds(arm) -> tuple[np.ndarray, np.ndarray]:
    """([nq], [nq]) the positions (rad) beyond which ``simulate`` calls a run
    runaway: ``RUNAWAY_TURNS_PAST_LIMIT`` turns past each finite limit, and
    ``RUNAWAY_TURNS_UNBOUNDED`` turns from zero on an unbounded side."""
    turn = 2 * np.pi
    lo = np.asarray(arm.position_lower, dtype=float)
    hi = np.asarray(arm.position_upper, dtype=float)
    lo = np.where(np.isfinite(lo), lo - RUNAWAY_TURNS_PAST_LIMIT * turn, -RUNAWAY_TURNS_UNBOUNDED * turn)
    hi = np.where(np.isfinite(hi), hi + RUNAWAY_TURNS_PAST_LIMIT * turn, RUNAWAY_TURNS_UNBOUNDED * turn)
    return lo, hi


def plausible_box(arm) -> tuple[np.ndarray, np.ndarray]:
    """([nx], [nx]) the box of plausible states x = [q, v]: ``runaway_bounds`` on q,
    +-``RUNAWAY_SPEED`` on v.  A state inside it (NaN is not) is no runaway."""
    lo, hi = runaway_bounds(arm)
    return np.r_[lo, np.full(arm.nv, -RUNAWAY_SPEED)], np.r_[hi, np.full(arm.nv, RUNAWAY_SPEED)]


def plausible(box, x) -> bool:
    """Whether the state x lies in ``box`` (``plausible_box``'s; False for NaN):
    what ``simulate`` asks at every integrator step.  Given the box as lists
    (``.tolist()``), it compares the state's few numbers as Python floats: 1 µs
    for a 6-dof arm, where numpy's elementwise comparisons and reduction take 6 µs."""
    lo, hi = box
    for a, b, c in zip(lo, x.tolist(), hi):
        if not a <= b <= c:
            return False
    return True


def runaway(arm, x) -> str | None:
    """Why the state x = [q, v] of ``arm`` is no plausible state (non-finite, a
    joint faster than ``RUNAWAY_SPEED``, or beyond ``runaway_bounds``), or None."""
    nq = arm.nq
    if not np.all(np.isfinite(x)):
        i = int(np.argmax(~np.isfinite(x)))
        return f"the state became non-finite (x[{i}] = {float(x[i])!r})"
    v = np.abs(x[nq:])
    if v.size and np.max(v) > RUNAWAY_SPEED:
        i = int(np.argmax(v))
        return (f"joint {arm.joint_names[i]!r} ran away at |v| = {v[i]:.4g} rad/s "
                f"(> {RUNAWAY_SPEED:g} rad/s)")
    lo, hi = runaway_bounds(arm)
    out = (x[:nq] < lo) | (x[:nq] > hi)
    if out.any():
        i = int(np.argmax(out))
        limit = arm.position_lower[i] if x[i] < lo[i] else arm.position_upper[i]
        why = (f"{RUNAWAY_TURNS_PAST_LIMIT} turns past its limit {limit:.4g} rad" if np.isfinite(limit)
               else f"{RUNAWAY_TURNS_UNBOUNDED} turns from zero (no limit on that side)")
        return (f"joint {arm.joint_names[i]!r} ran away to q = {x[i]:.4g} rad, beyond the plausible range "
                f"[{lo[i]:.4g}, {hi[i]:.4g}] rad ({why})")
    return None
