"""Drake blocks around the ``stack`` controllers.

Every controller runs as on a real robot: a discrete-time block with its own
period, sampling its inputs in a periodic discrete update and holding its
torque between samples (zero-order hold: the torque is discrete state, output
through a state output port, so evaluating the output never re-runs the
controller).  The algorithm lives in ``stack``; these blocks only move vectors
between ports, Context and the algorithm.

Everything a block remembers from one sample to the next lives in its Context,
never in the block: the held torque, the controller's memory (PID integrator
and previous sample, the tracker's hand-over flag, the MPC's previous primal
and dual solution (for the dense backend DAQP's multipliers), linearisation
and OSQP rho), the wall time of the last sample (``compute_time`` output) and the MPC's step diagnostics.  One block
therefore serves any number of Contexts -- Simulators run side by side, a loop
run again -- and a Context reset to its defaults starts a clean run.  The one
object that is not a vector, the MPC's solver workspace, is a per-Context
scratch (``ContextScratch`` in abstract state): copies of a Context get an
empty one, which the next sample sets up again from the memory in the state.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from armstack.models.errors import ParameterError
from armstack.stack._pid_kernels import pd_sample
from armstack.stack.pid import PID, PIDState


class ContextScratch:
    """Holder of a per-Context scratch object (e.g. a solver workspace), kept in
    a Context's abstract state.

    pydrake copies an abstract value holding a Python object with
    ``copy.deepcopy`` whenever it makes a Context, clones one or sets one to
    its defaults; every copy of a holder is empty (``value`` None), so no two
    Contexts share a scratch object and a reset Context starts without one.
    The block that owns it fills it on first use, from the Context's state.
    """

    __slots__ = ("value",)

    def __init__(self):
        self.value = None

    def __copy__(self):
        return ContextScratch()

    def __deepcopy__(self, memo):
        return ContextScratch()


def _check_period(period) -> float:
    """``period`` as a float: a finite sample period > 0 (s), checked before Drake
    sees it (a periodic event or logger with period <= 0 would stop the process)."""
    try:
        value = float(period) if not isinstance(period, (bool, str, bytes)) else None
    except (TypeError, ValueError):
        value = None
    if value is None or not (np.isfinite(value) and value > 0):
        raise ParameterError(f"period: expected a finite sample period > 0 (s), got {period!r}")
    return value


class SampledController(LeafSystem):
    """Base of armstack's controller blocks.

    .. pydrake_system::

        name: SampledController
        input_ports:
        - state
        - desired_state (when ``has_desired_state``)
        output_ports:
        - torque
        - compute_time

    Subclasses implement ``initial_memory() -> [m]`` and
    ``compute(t, x, x_ref, memory, **extra_inputs) -> (u [nu], memory [m])``.  The memory is
    the controller's own state (integrators, previous samples), kept in the
    Context as a second discrete-state group.  ``compute_time`` holds the wall
    time (s) the last sample's computation took (NaN before the first sample);
    ``build_closed_loop`` logs it into ``Trace.compute_time``.  A block made
    with ``timing=False`` keeps no such state and has no ``compute_time`` port
    (its samples skip the two clock reads and the state write, and a closed
    loop logs nothing for it).

    Args:
        nx: length of the ``state`` (and ``desired_state``) ports.
        nu: length of the ``torque`` port.
        period: sample period (s).
        has_desired_state: declare the ``desired_state`` input port.
        u_initial: [nu] torque held before the first sample (default 0).
        timing: keep the ``compute_time`` state and output (default True).

    Raises:
        ParameterError: a period that is not a finite number > 0.
    """

    def __init__(self, nx: int, nu: int, period: float, *, has_desired_state: bool, u_initial=None,
                 extra_inputs: dict | None = None, timing: bool = True):
        super().__init__()
        self.timing = bool(timing)
        self.nx, self.nu, self.period = nx, nu, _check_period(period)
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
        self._torque_port = self.DeclareStateOutputPort("torque", self._torque_index)
        if self.timing:
            self._compute_time_index = self.DeclareDiscreteState(np.full(1, np.nan))
            self._compute_time_port = self.DeclareStateOutputPort("compute_time", self._compute_time_index)
        else:
            self._compute_time_index = self._compute_time_port = None
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update_timed if self.timing else self._update)

    def initial_memory(self) -> np.ndarray:
        return np.zeros(0)

    def compute(self, t: float, x: np.ndarray, x_ref: np.ndarray | None, memory: np.ndarray):
        raise NotImplementedError

    def _sample(self, context, discrete_state, t, x, x_ref, memory, extras):
        """One sample: (u [nu], memory [m]).  Blocks with more state than the
        memory vector override this and write their other groups into
        ``discrete_state``."""
        return self.compute(t, x, x_ref, memory, **extras)

    def _update_timed(self, context, discrete_state):
        t0 = time.perf_counter()
        self._update(context, discrete_state)
        discrete_state.set_value(self._compute_time_index, [time.perf_counter() - t0])

    def _update(self, context, discrete_state):
        x = self._state_port.Eval(context)
        x_ref = self._desired_port.Eval(context) if self._desired_port is not None else None
        memory = context.get_discrete_state(self._memory_index).get_value()[: self._memory_len]
        extras = {name: port.Eval(context) for name, port in self._extra_ports.items()}
        u, memory = self._sample(context, discrete_state, context.get_time(), x, x_ref, memory, extras)
        discrete_state.set_value(self._torque_index, u)
        if self._memory_len:
            discrete_state.set_value(self._memory_index, memory)

    _generic_update = _update  # a subclass's faster _update falls back on this one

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
        return self._torque_port

    def get_compute_time_output_port(self):
        """The ``compute_time`` output: wall time (s) of the last sample, NaN before the first
        (ValueError for a block made with ``timing=False``)."""
        if self._compute_time_port is None:
            raise ValueError(f"{self.get_name()!r} has no compute_time output port (made with timing=False)")
        return self._compute_time_port


def _unchecked_gravity(gravity):
    """For ``arm.gravity`` (a bound ``models.arm.Arm.gravity``): q -> g(q) as Pinocchio's
    RNEA on q itself (for q already a float [nq] vector: ``Arm.gravity`` checks and copies
    it); None for anything else."""
    from armstack.models.arm import Arm

    arm = getattr(gravity, "__self__", None)
    if not (isinstance(arm, Arm) and getattr(gravity, "__func__", None) is Arm.gravity):
        return None
    import pinocchio as pin

    model, data, rnea_gravity = arm.model, arm.data, pin.computeGeneralizedGravity
    return lambda q: rnea_gravity(model, data, q)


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
        - compute_time

    The block samples at the PID's own period ``pid.dt``, the step its
    integral and difference derivative use.

    Args:
        pid: the algorithm (gains, limits, anti-windup, gravity model, period).
        period: optional, must equal ``pid.dt`` (s) if given.
        feedforward: declare a ``feedforward`` torque input, added before
            saturation (the inner loop of a layered stack).
        timing: keep the ``compute_time`` state and output (default True;
            ``SampledController``).

    A PD on every joint (no integral, measured-velocity derivative without a
    filter, no feedforward port, gravity compensation from an arm's own model
    or none) samples through a shorter path: the same arithmetic as
    ``PID.update`` on the port values, in the same order (the same torques and
    memory to the bit), in one compiled call (``stack._pid_kernels.pd_sample``)
    without the ``PIDState`` round trip; a non-finite input falls back to
    ``PID.update``, which names it.  That path takes the PID's gains and
    limits when the block is made (a PID changed afterwards needs a new block).

    Raises:
        ParameterError: ``period`` differs from ``pid.dt``.
    """

    def __init__(self, pid: PID, *, period: float | None = None, feedforward: bool = False, name: str = "pid",
                 timing: bool = True):
        if period is not None and period != pid.dt:
            raise ParameterError(f"period: expected the PID's own period pid.dt = {pid.dt!r} s (its integral "
                                 f"and derivative use it), got {period!r}; make the PID with that dt instead")
        self.pid = pid
        super().__init__(2 * pid.n, pid.nu, pid.dt, has_desired_state=True,
                         extra_inputs={"feedforward": pid.nu} if feedforward else None, timing=timing)
        # The short path: a PD on every joint whose gravity, if any, is an arm's own (PID.for_arm),
        # and only where a subclass keeps PIDController's own compute (an override is called as it is).
        self._gravity = _unchecked_gravity(pid.gravity)
        self._pd_fast = (pid.nu == pid.n and not np.any(pid.ki > 0) and pid.derivative == "velocity" and pid.tau_d == 0
                         and not feedforward and type(self).compute is PIDController.compute
                         and (pid.gravity is None or self._gravity is not None))
        # Its gains and limits, taken when the block is made: [kp, kd, -u_max, u_max].
        self._law = np.array([pid.kp, pid.kd, -pid.u_max, pid.u_max], dtype=float)
        self.set_name(name)

    def _update(self, context, discrete_state):
        if not self._pd_fast:
            return self._generic_update(context, discrete_state)
        x = self._state_port.Eval(context)
        x_ref = self._desired_port.Eval(context)
        g = self._gravity(x[: self.pid.n]) if self._gravity is not None else self._law[0]
        # PID.update's PD branch (velocity derivative, no filter, all joints), term for term, in one call
        # writing the torque and the memory [integral, q_prev, d_filtered, started] in place (the
        # discrete state handed to an update starts as the Context's, so the integral stays).
        if not pd_sample(x, x_ref, self._law, g, self._gravity is not None,
                         discrete_state.get_mutable_value(self._torque_index),
                         discrete_state.get_mutable_value(self._memory_index)):
            return self._generic_update(context, discrete_state)  # PID.update raises the error that names the entry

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
        - compute_time

    Args:
        stabiliser: the algorithm (goal, gain, gravity feed-forward).
        period: sample period (s); default ``stabiliser.dt``.
    """

    def __init__(self, stabiliser, *, period: float | None = None, name: str = "lqr", timing: bool = True):
        from armstack.stack.lqr import Stabiliser

        self.stabiliser = stabiliser
        nx, nu = stabiliser.x_goal.size, stabiliser.u_goal.size
        super().__init__(nx, nu, stabiliser.dt if period is None else period, has_desired_state=False,
                         u_initial=stabiliser.u_goal, timing=timing)
        # The short sample path: Stabiliser.control on the port value, without the general
        # path's memory and extra inputs, where neither the block's compute nor the law is overridden.
        self._fast = (type(self).compute is LQRController.compute
                      and type(stabiliser).control is Stabiliser.control)
        self.set_name(name)

    def _update(self, context, discrete_state):
        if not self._fast:
            return self._generic_update(context, discrete_state)
        discrete_state.set_value(self._torque_index, self.stabiliser.control(self._state_port.Eval(context)))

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
        - compute_time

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
    """Torque-limited receding-horizon block around any ``stack.horizon.RecedingHorizon``
    (``stack.mpc.MPC``, ``stack.nmpc.NonlinearMPC``).

    .. pydrake_system::

        name: MPCController
        input_ports:
        - state
        - target (when the MPC has a task-space objective)
        output_ports:
        - torque
        - compute_time
        - diagnostics
        - desired_state

    Regulates to the MPC's goal, or, with a ``reference`` (xs [M+1, nx],
    us [M, nu] at the MPC's dt), tracks it over a moving window (knot
    k = floor(t / dt); past its end the window repeats the last knot;
    subclasses may override ``reference_window``).  An MPC with a task-space
    objective (``mpc.task_size`` > 0, ``stack.task``) gets a ``target`` input
    port of that size -- a position p_WF [3] (m), or a pose [12] (p, then R_WF
    row-major) -- read at each sample and held until the next (unconnected:
    the ``FrameTarget`` 's own target).  With ``target_window`` (a position
    target) the port carries a window instead, the target at every knot of the
    horizon: [3 (N+1)] (m), knot k's point p*_k (at t + k dt) in entries
    3k..3k+2 -- a preview of a known motion (``systems.targets.TrajectoryPreview``),
    so the plan leads a moving target instead of chasing its present point.
    The ``diagnostics`` port
    holds, for the last sample, [solved (1/0), solver iterations, solve time (s),
    fallback used (1/0), a torque at its bound (1/0)] (``DIAGNOSTICS`` names
    them; NaN before the first sample).

    ``desired_state`` is the MPC's predicted state at the Context's time, so
    that the block can drive a faster joint-level PD (``torque`` as its
    feedforward).  A sample at t_k stores t_k and its prediction's first two
    knots, x̂_0 (at t_k) and x̂_1 (at t_k + dt, dt the model's step), in the
    Context; the output interpolates them at the Context's time t::

        x_d(t) = (1 - s) x̂_0 + s x̂_1,   s = clamp((t - t_k) / dt, 0, 1)

    (held at x̂_1 from t_k + dt on when the period is longer than dt; both
    knots are the reference's first state, or the goal, before the first
    sample).  Linear in [q, v] is the model's own semi-implicit Euler step:
    q advances at v̂_1 = (q̂_1 - q̂_0) / dt all through the step while v
    changes at a constant acceleration.  A cubic Hermite in q through the
    same knots (v its derivative) has to overshoot v̂_1 by up to a third to
    end at q̂_1; in ``scripts/layered.py`` it tracked better at some PD gains
    and worse at others, and raised the peak torque.  ``torque`` stays the
    held u_0: the zero-order hold the MPC alone would apply to the plant,
    the torque from which its model predicts x̂_1 (a ramp from u_0 to the
    prediction's u_1 tracked worse).

    Timing at a sample instant: Drake performs all discrete updates due at
    t_k together, each evaluating its inputs in the Context as it was just
    before t_k's updates.  A PD sampling at t_k therefore reads this output
    from the knots of the previous sample, evaluated at t_k: with a period
    of dt, s = 1, the previous prediction's x̂_1 -- the state that
    prediction expected at t_k, so the setpoint runs on continuously in time
    and, from the PD's next sample on, starts again from the new x̂_0 (the
    measured state).  For that one PD sample its feedforward ``torque`` is
    likewise the previous sample's u_0.  The output depends on time and on
    the knots only (not on the inputs), so it adds no direct feedthrough.

    The run's memory (``mpc.pack_memory``/``unpack_memory``: for an ``MPC``
    its ``MPCMemory`` -- previous primal and dual solution, linearisation,
    OSQP rho, whether the last step was solved) is the block's memory in the
    Context's discrete state, next to the knots; the solver workspace
    (``mpc.make_workspace()``: OSQP or dense for an ``MPC``, none for a
    ``NonlinearMPC``) is a per-Context ``ContextScratch``, set up on a
    Context's first sample and again whenever the state it finds is not the
    one it left (a cloned, reset or edited Context).  The controller object
    is only read.

    Args:
        mpc: the algorithm: a ``stack.horizon.RecedingHorizon`` (``initial_memory``,
            ``update``, ``pack_memory``/``unpack_memory``, ``make_workspace``,
            ``predicted_state``; its step info a ``stack.horizon.StepInfo``).
        period: sample period (s); default the model's dt.
        reference: optional (xs, us) trajectory to track.
        target_window: the ``target`` port takes a window of N+1 points (above),
            for an MPC whose task is one position target (``task_size`` 3).

    Raises:
        ParameterError: ``target_window`` for an MPC without a position task.
    """

    DIAGNOSTICS = ("solved", "iterations", "solve_time_s", "fallback", "bound_active")

    def __init__(self, mpc, *, period=None, reference=None, target_window: bool = False, name: str = "mpc"):
        self.mpc = mpc
        self.reference = None
        if reference is not None:
            xs, us = (np.asarray(a, dtype=float) for a in reference)
            self.reference = (xs, us)
        super().__init__(mpc.nx, mpc.nu, mpc.dyn.dt if period is None else period, has_desired_state=False,
                         u_initial=np.clip(mpc.u_goal if reference is None else self.reference[1][0],
                                           mpc.u_lower, mpc.u_upper))
        self._diag_index = self.DeclareDiscreteState(np.full(len(self.DIAGNOSTICS), np.nan))
        x_init = np.asarray(mpc.x_goal if reference is None else self.reference[0][0], dtype=float)
        # [t_k, x̂_0, x̂_1]: the last sample's time (s) and its prediction's first two knots.
        self._knots_index = self.DeclareDiscreteState(np.r_[0.0, x_init, x_init])
        self._scratch_index = self.DeclareAbstractState(AbstractValue.Make(ContextScratch()))
        task_size = getattr(mpc, "task_size", 0)
        if target_window and task_size != 3:
            raise ParameterError(f"target_window: expected an MPC with one position target (task_size 3), got "
                                 f"task_size {task_size}")
        self._window_shape = (mpc.N + 1, 3) if target_window else None
        size = 3 * (mpc.N + 1) if target_window else task_size
        self._target_port = self.DeclareVectorInputPort("target", size) if task_size else None
        self._diagnostics_port = self.DeclareStateOutputPort("diagnostics", self._diag_index)
        self._setpoint_port = self.DeclareVectorOutputPort(
            "desired_state", mpc.nx, self._calc_desired_state,
            prerequisites_of_calc={self.time_ticket(), self.discrete_state_ticket(self._knots_index)})
        self.set_name(name)

    def initial_memory(self) -> np.ndarray:
        return self.mpc.pack_memory(self.mpc.initial_memory())

    def reference_window(self, t: float):
        """(xs_ref [N+1, nx], us_ref [N, nu]) the MPC tracks at sample time t
        (s), or None to regulate to its goal."""
        if self.reference is None:
            return None
        xs, us = self.reference
        N, M = self.mpc.N, len(us)
        k = int(np.floor(t / self.mpc.dyn.dt + 1e-9))
        ix = np.minimum(np.arange(k, k + N + 1), M)
        iu = np.minimum(np.arange(k, k + N), M - 1)
        return xs[ix], us[iu]

    def _sample(self, context, discrete_state, t, x, x_ref, memory, extras):
        scratch = context.get_abstract_state(self._scratch_index).get_value()
        if scratch.value is None:
            scratch.value = _MPCScratch(self.mpc.make_workspace())
        work = scratch.value
        # The memory object this workspace left, while the state still holds it.
        if work.vector is not None and np.array_equal(work.vector, memory):
            state = work.memory
        else:
            state = self.mpc.unpack_memory(memory)
        window = self.reference_window(t)
        task = {}
        if self._target_port is not None and self._target_port.HasValue(context):
            task["target"] = self._target_port.Eval(context)
            if self._window_shape is not None:
                task["target"] = task["target"].reshape(self._window_shape)
        u, info, state = self.mpc.update(state, x, *(() if window is None else window), workspace=work.workspace,
                                         **task)
        work.memory, work.vector = state, self.mpc.pack_memory(state)
        discrete_state.set_value(self._diag_index, np.array(
            [info.status == "solved", info.iterations, info.solve_time_s, info.fallback, info.bound_active], float))
        discrete_state.set_value(self._knots_index, np.r_[t, self.mpc.predicted_state(0, state),
                                                          self.mpc.predicted_state(1, state)])
        return u, work.vector

    def _calc_desired_state(self, context, output):
        """x_d(t) [nx]: the last prediction's first two knots, interpolated linearly at the Context's time."""
        knots = context.get_discrete_state(self._knots_index).get_value()
        nx = self.mpc.nx
        s = min(max((context.get_time() - knots[0]) / self.mpc.dyn.dt, 0.0), 1.0)
        output.SetFromVector((1.0 - s) * knots[1 : 1 + nx] + s * knots[1 + nx :])

    def predicted_knots(self, context) -> tuple[float, np.ndarray, np.ndarray]:
        """(t_k (s), x̂_0 [nx], x̂_1 [nx]) of the last sample in ``context`` (the
        block's own Context), from which ``desired_state`` interpolates."""
        knots = context.get_discrete_state(self._knots_index).get_value()
        nx = self.mpc.nx
        return float(knots[0]), knots[1 : 1 + nx].copy(), knots[1 + nx :].copy()

    def memory(self, context):
        """The run's ``stack.mpc.MPCMemory`` in ``context`` (the block's own Context)."""
        return self.mpc.unpack_memory(context.get_discrete_state(self._memory_index).get_value())

    def get_diagnostics_output_port(self):
        return self._diagnostics_port

    def get_desired_state_output_port(self):
        return self._setpoint_port

    def get_target_input_port(self):
        """The ``target`` input port (ValueError when the MPC has no task-space objective)."""
        if self._target_port is None:
            raise ValueError(f"{self.get_name()!r} has no target input port (its MPC has no task)")
        return self._target_port


class _MPCScratch:
    """An MPC block's per-Context scratch: the solver workspace, and the memory
    (object and packed vector) its last sample wrote."""

    __slots__ = ("memory", "vector", "workspace")

    def __init__(self, workspace):
        self.workspace, self.memory, self.vector = workspace, None, None
