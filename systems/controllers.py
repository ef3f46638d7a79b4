"""Drake blocks around the ``stack`` controllers.

Every controller runs as on a real robot: a discrete-time block with its own
period, sampling its inputs in a periodic discrete update and holding its
torque between samples (zero-order hold: the torque is discrete state, output
through a state output port, so evaluating the output never re-runs the
controller).  The algorithm lives in ``stack``; these blocks only move vectors
between ports, Context and the algorithm.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from armstack.models.errors import ParameterError
from armstack.stack.pid import PID, PIDState


class SampledController(LeafSystem):
    """Base of armstack's controller blocks.

    .. pydrake_system::

        name: SampledController
        input_ports:
        - state
        - desired_state (when ``has_desired_state``)
        output_ports:
        - torque

    Subclasses implement ``initial_memory() -> [m]`` and
    ``compute(t, x, x_ref, memory, **extra_inputs) -> (u [nu], memory [m])``.  The memory is
    the controller's own state (integrators, previous samples), kept in the
    Context as a second discrete-state group.

    Args:
        nx: length of the ``state`` (and ``desired_state``) ports.
        nu: length of the ``torque`` port.
        period: sample period (s).
        has_desired_state: declare the ``desired_state`` input port.
        u_initial: [nu] torque held before the first sample (default 0).
    """

    def __init__(self, nx: int, nu: int, period: float, *, has_desired_state: bool, u_initial=None,
                 extra_inputs: dict | None = None):
        super().__init__()
        self.nx, self.nu, self.period = nx, nu, float(period)
        self._state_port = self.DeclareVectorInputPort("state", nx)
        self._desired_port = self.DeclareVectorInputPort("desired_state", nx) if has_desired_state else None
        self._extra_ports = {name: self.DeclareVectorInputPort(name, size)
                             for name, size in (extra_inputs or {}).items()}
        u0 = np.zeros(nu) if u_initial is None else np.asarray(u_initial, dtype=float)
        self._torque_index = self.DeclareDiscreteState(BasicVector(u0))
        memory = np.asarray(self.initial_memory(), dtype=float)
        # A zero-length group is not allowed; keep one dummy entry.
        self._memory_len = len(memory)
        self._memory_index = self.DeclareDiscreteState(memory if len(memory) else np.zeros(1))
        self.DeclareStateOutputPort("torque", self._torque_index)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        # Wall time of each sample's computation (s), for benchmarks and reports.
        self.compute_times: list[float] = []

    def initial_memory(self) -> np.ndarray:
        return np.zeros(0)

    def compute(self, t: float, x: np.ndarray, x_ref: np.ndarray | None, memory: np.ndarray):
        raise NotImplementedError

    def _update(self, context, discrete_state):
        t0 = time.perf_counter()
        x = self._state_port.Eval(context)
        x_ref = self._desired_port.Eval(context) if self._desired_port is not None else None
        memory = context.get_discrete_state(self._memory_index).get_value()[: self._memory_len]
        extras = {name: port.Eval(context) for name, port in self._extra_ports.items()}
        u, memory = self.compute(context.get_time(), x, x_ref, memory, **extras)
        self.compute_times.append(time.perf_counter() - t0)
        discrete_state.set_value(self._torque_index, u)
        if self._memory_len:
            discrete_state.set_value(self._memory_index, memory)

    @property
    def needs_reference(self) -> bool:
        """Whether the block has a ``desired_state`` input that a closed loop must
        feed (with a reference, or from an outer block)."""
        return self._desired_port is not None

    def get_state_input_port(self):
        return self._state_port

    def get_desired_state_input_port(self):
        if self._desired_port is None:
            raise ValueError(f"{self.get_name()!r} has no desired_state input port")
        return self._desired_port

    def get_torque_output_port(self):
        return self.get_output_port(0)


class PIDController(SampledController):
    """Joint-level PID/PD block around ``stack.pid.PID``.

    .. pydrake_system::

        name: PIDController
        input_ports:
        - state
        - desired_state
        - feedforward (with ``feedforward=True``)
        output_ports:
        - torque

    The block samples at the PID's own period ``pid.dt``, the step its
    integral and difference derivative use.

    Args:
        pid: the algorithm (gains, limits, anti-windup, gravity model, period).
        period: optional, must equal ``pid.dt`` (s) if given.
        feedforward: declare a ``feedforward`` torque input, added before
            saturation (the inner loop of a layered stack).

    Raises:
        ParameterError: ``period`` differs from ``pid.dt``.
    """

    def __init__(self, pid: PID, *, period: float | None = None, feedforward: bool = False, name: str = "pid"):
        if period is not None and period != pid.dt:
            raise ParameterError(f"period: expected the PID's own period pid.dt = {pid.dt!r} s (its integral "
                                 f"and derivative use it), got {period!r}; make the PID with that dt instead")
        self.pid = pid
        super().__init__(2 * pid.n, pid.n, pid.dt, has_desired_state=True,
                         extra_inputs={"feedforward": pid.n} if feedforward else None)
        self.set_name(name)

    def initial_memory(self) -> np.ndarray:
        return self.pid.initial_state().to_vector()

    def compute(self, t, x, x_ref, memory, feedforward=None):
        u, state = self.pid.update(PIDState.from_vector(memory), x, x_ref, u_ff=feedforward)
        return u, state.to_vector()

    def get_feedforward_input_port(self):
        """The ``feedforward`` torque input (blocks made with ``feedforward=True``)."""
        if "feedforward" not in self._extra_ports:
            raise ValueError(f"{self.get_name()!r} has no feedforward input port (make it with feedforward=True)")
        return self._extra_ports["feedforward"]


class LQRController(SampledController):
    """LQR stabiliser block around ``stack.lqr.Stabiliser``:
    u = u_g - K (x - x_g), clipped into the torque limits.

    .. pydrake_system::

        name: LQRController
        input_ports:
        - state
        output_ports:
        - torque

    Args:
        stabiliser: the algorithm (goal, gain, gravity feed-forward).
        period: sample period (s); default ``stabiliser.dt``.
    """

    def __init__(self, stabiliser, *, period: float | None = None, name: str = "lqr"):
        self.stabiliser = stabiliser
        nx, nu = stabiliser.x_goal.size, stabiliser.u_goal.size
        super().__init__(nx, nu, stabiliser.dt if period is None else period, has_desired_state=False,
                         u_initial=stabiliser.u_goal)
        self.set_name(name)

    def compute(self, t, x, x_ref, memory):
        return self.stabiliser.control(x), memory


class TrackingController(SampledController):
    """Time-varying feedback along a plan, optionally handing over to a
    stabiliser at the goal.

    .. pydrake_system::

        name: TrackingController
        input_ports:
        - state
        output_ports:
        - torque

    At sample time t (plan knot k = floor((t - t_start) / dt)):
    ``u = us[k] - Ks[k] (x - xs[k])`` clipped into the bounds
    (``stack.lqr.TrackingPolicy``).  With a ``catch`` stabiliser, from
    ``catch_after`` seconds on the block switches to ``catch.control(x)`` the
    first time x is inside its basin, ``catch.cost_to_go(x) <= catch_level``,
    and stays switched (a flag in the Context).  Before the switch, past the
    plan's end, the last knot's feedback holds.

    Args:
        policy: the ``TrackingPolicy`` (open loop: all Ks zero).
        period: sample period (s); default the plan's dt.
        t_start: time at which knot 0 is applied (s).
        catch: optional ``stack.lqr.Stabiliser``.
        catch_after: earliest switch time (s); default the plan's end.
        catch_level: basin level of the stabiliser's cost-to-go.
    """

    def __init__(self, policy, *, period=None, t_start: float = 0.0, catch=None, catch_after=None,
                 catch_level: float = 1.0, name: str = "tracker"):
        self.policy, self.t_start, self.catch = policy, float(t_start), catch
        self.catch_after = t_start + policy.horizon * policy.dt if catch_after is None else float(catch_after)
        self.catch_level = float(catch_level)
        nx, nu = policy.xs.shape[1], policy.us.shape[1]
        super().__init__(nx, nu, policy.dt if period is None else period, has_desired_state=False,
                         u_initial=policy.us[0])
        self.set_name(name)

    def initial_memory(self):
        return np.zeros(1)  # 1 once handed over to the stabiliser

    def compute(self, t, x, x_ref, memory):
        switched = memory[0] > 0.5
        if self.catch is not None and not switched and t >= self.catch_after - 1e-12:
            switched = self.catch.cost_to_go(x) <= self.catch_level
        if switched:
            return self.catch.control(x), np.ones(1)
        return self.policy.control(self.policy.index(t - self.t_start), x), np.zeros(1)

    def switched(self, context) -> bool:
        """Whether the block has handed over to the stabiliser."""
        return bool(context.get_discrete_state(self._memory_index).get_value()[0] > 0.5)


class MPCController(SampledController):
    """Torque-limited MPC block around ``stack.mpc.MPC``.

    .. pydrake_system::

        name: MPCController
        input_ports:
        - state
        output_ports:
        - torque
        - diagnostics
        - desired_state

    Regulates to the MPC's goal, or, with a ``reference`` (xs [M+1, nx],
    us [M, nu] at the MPC's dt), tracks it over a moving window (knot
    k = floor(t / dt); past its end the window repeats the last knot).  The
    ``diagnostics`` port holds, for the last sample, [solved (1/0), OSQP
    iterations, solve time (s), fallback used (1/0), a torque at its bound (1/0)];
    ``desired_state`` the state the MPC predicts one sample ahead, so that the
    block can drive a faster joint-level PD (``torque`` as its feedforward).

    The OSQP workspace (and its warm start) lives in the ``MPC`` object: one
    block per simulation at a time.

    Args:
        mpc: the algorithm.
        period: sample period (s); default the model's dt.
        reference: optional (xs, us) trajectory to track.
    """

    def __init__(self, mpc, *, period=None, reference=None, name: str = "mpc"):
        self.mpc = mpc
        self.reference = None
        if reference is not None:
            xs, us = (np.asarray(a, dtype=float) for a in reference)
            self.reference = (xs, us)
        super().__init__(mpc.nx, mpc.nu, mpc.dyn.dt if period is None else period, has_desired_state=False,
                         u_initial=np.clip(mpc.u_goal if reference is None else self.reference[1][0],
                                           mpc.u_lower, mpc.u_upper))
        self._diag_index = self.DeclareDiscreteState(np.zeros(5))
        x_init = mpc.x_goal if reference is None else self.reference[0][0]
        self._setpoint_index = self.DeclareDiscreteState(np.asarray(x_init, dtype=float))
        self.DeclareStateOutputPort("diagnostics", self._diag_index)
        self.DeclareStateOutputPort("desired_state", self._setpoint_index)
        self.set_name(name)
        self.log: list = []

    def _update(self, context, discrete_state):
        super()._update(context, discrete_state)
        info = self.log[-1][1]
        discrete_state.set_value(self._diag_index, np.array(
            [info.status == "solved", info.iterations, info.solve_time_s, info.fallback, info.bound_active], float))
        discrete_state.set_value(self._setpoint_index, self.mpc.predicted_state(1))

    def _window(self, t):
        xs, us = self.reference
        N, M = self.mpc.N, len(us)
        k = int(np.floor(t / self.mpc.dyn.dt + 1e-9))
        ix = np.minimum(np.arange(k, k + N + 1), M)
        iu = np.minimum(np.arange(k, k + N), M - 1)
        return xs[ix], us[iu]

    def compute(self, t, x, x_ref, memory):
        if self.reference is None:
            u, info = self.mpc.control(x)
        else:
            u, info = self.mpc.control(x, *self._window(t))
        self.log.append((t, info))
        return u, memory

    def get_diagnostics_output_port(self):
        return self.get_output_port(1)

    def get_desired_state_output_port(self):
        return self.get_output_port(2)
