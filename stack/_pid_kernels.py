"""The PD law of ``stack.pid.PID`` as one compiled call, for a block that samples
it at every control step (``systems.controllers.PIDController``'s short path).

``PID.update``'s PD branch (velocity derivative, no filter, every joint) is a
handful of numpy operations on vectors of a few entries; at a kilohertz in a
Drake loop their dispatch costs more than the arithmetic.  ``pd_sample`` does
the same operations, in the same order, on the same floats (no fast-math:
the torques and the memory equal ``PID.update``'s to the bit), in one call.
"""

from __future__ import annotations

import math

from armstack.models._jit import kernel


@kernel(deps=())
def pd_sample(x, x_ref, law, g, with_gravity, u, memory):
    """One PD sample: u = clip(kp (q_ref - q) + kd (v_ref - v) [+ g], -u_max, u_max).

    x, x_ref [2n]: measured and desired [q, v]; law [4, n]: rows kp, kd, -u_max,
    u_max; g [n]: the gravity torque at q (added when ``with_gravity``).  Writes
    u [n] and, of the PID memory [integral (n), q_prev (n), d (n), started], the
    previous q, the derivative term v_ref - v and the started flag (the
    integral is left as it is).  Returns False, writing nothing, when an entry
    of x or x_ref is not finite (or their product overflows): the caller's
    general path then names it.
    """
    n = u.shape[0]
    screen = 0.0
    for i in range(2 * n):
        screen += x[i] * x_ref[i]
    if not math.isfinite(screen):
        return False
    for i in range(n):
        d = x_ref[n + i] - x[n + i]
        v = (x_ref[i] - x[i]) * law[0, i] + law[1, i] * d
        if with_gravity:
            v += g[i]
        u[i] = min(max(v, law[2, i]), law[3, i])
        memory[n + i] = x[i]
        memory[2 * n + i] = d
    memory[3 * n] = 1.0
    return True
