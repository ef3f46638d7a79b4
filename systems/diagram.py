"""Closed-loop diagrams: the Drake plant, a controller block, references,
disturbances, loggers and an optional Meshcat visualiser, and a runner that
returns a trace.

    reference ──► [controller] ──u_cmd──► [saturation] ──u──► [plant] ──x──┐
                       ▲                                ▲ disturbance      │
                       └──────────────── state ─────────┴──────────────────┘

The controller sees only the measured state port; its model is its own. The
plant saturates the applied torque at the plant arm's limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Saturation, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from armstack.models._validate import expect_finite, expect_positive, expect_vector
from armstack.models.errors import ParameterError, ShapeError, SimulationError
from armstack.systems.plant import add_arm_plant, check_time_step


@dataclass(frozen=True)
class TorquePulse:
    """An external joint torque ``tau`` [nv] (N·m) applied on [start, start + duration).

    Checked when made: ``start`` a finite time >= 0 (s), ``duration`` > 0 (s;
    ``inf`` for a load that never ends), ``tau`` a non-empty sequence of finite
    torques, stored as a tuple of floats; its length is checked against the
    plant's nv when the pulse is wired (``build_closed_loop``).

    Raises:
        ParameterError: a bad start or duration.  ShapeError, NonFiniteError:
            a bad tau.  (Each names the field and its value.)
    """

    start: float
    duration: float
    tau: tuple[float, ...]

    def __post_init__(self):
        start = _pulse_number(self.start, "start")
        duration = _pulse_number(self.duration, "duration")
        if not (np.isfinite(start) and start >= 0):
            raise ParameterError(f"TorquePulse.start: expected a finite time >= 0 (s), got {self.start!r}")
        if not duration > 0:  # NaN fails too
            raise ParameterError(f"TorquePulse.duration: expected a time > 0 (s; inf for no end), "
                                 f"got {self.duration!r}")
        try:
            tau = np.asarray(self.tau, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"TorquePulse.tau: expected a sequence of torques (N·m), got {self.tau!r}") from exc
        if tau.ndim != 1 or tau.size == 0:
            raise ShapeError(f"TorquePulse.tau: expected a non-empty sequence of torques (N·m), got shape {tau.shape}")
        expect_finite(tau, "TorquePulse.tau")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "tau", tuple(float(t) for t in tau))

    @classmethod
    def steady(cls, tau, start: float = 0.0) -> TorquePulse:
        """A steady load ``tau`` [nv] (N·m) from ``start`` on."""
        return cls(start, 1e9, tuple(tau))


def _pulse_number(value, field: str) -> float:
    if isinstance(value, bool):
        raise ParameterError(f"TorquePulse.{field}: expected a number of seconds, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"TorquePulse.{field}: expected a number of seconds, got {value!r}") from exc


@dataclass
class ClosedLoop:
    """A built closed loop and the handles to its parts."""

    diagram: object
    plant: object
    scene_graph: object
    controller: object
    arm: object
    plant_arm: object
    loggers: dict
    visualizer: object | None = None
    meshcat: object | None = None
    extras: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Trace:
    """What happened in a run, sampled at the logging period.

    Attributes:
        t: [T] times (s).
        x: [T, nx] measured plant state [q, v].
        u_cmd: [T, nu] torque commanded by the controller (N·m).
        u: [T, nu] torque applied to the plant after saturation (N·m).
        x_ref: [T, nx] desired state (NaN where the loop has none).
        torque_limits: [nu] the plant's limits (N·m).
    """

    t: np.ndarray
    x: np.ndarray
    u_cmd: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    torque_limits: np.ndarray


def _pulses_source(pulses, nv):
    """A zero-order-hold trajectory of the summed pulses [nv].

    Pulse edges are rounded to the nanosecond, since Drake wants breaks at
    least 2.2e-16 s apart (a pulse shorter than 0.5 ns vanishes); a pulse
    without end (duration inf) adds no break."""
    spans = [(round(p.start, 9), round(p.start + p.duration, 9), np.asarray(p.tau, dtype=float)) for p in pulses]
    edges = sorted({0.0} | {a for a, _, _ in spans} | {b for _, b, _ in spans if np.isfinite(b)})
    breaks = edges + [edges[-1] + 1.0]
    values = []
    for t in breaks:
        tau = np.zeros(nv)
        for a, b, pulse_tau in spans:
            if a <= t < b:
                tau += pulse_tau
        values.append(tau)
    return PiecewisePolynomial.ZeroOrderHold(breaks, np.array(values).T)


def build_closed_loop(
    arm,
    controller,
    *,
    plant_arm=None,
    time_step: float = 0.0,
    x_ref=None,
    reference=None,
    disturbances=(),
    payload=None,
    meshcat=None,
    log_period: float | None = None,
    outer=None,
    faults=None,
) -> ClosedLoop:
    """Wire plant + controller block (+ reference, disturbance, visualiser, loggers).

    Args:
        arm: the controller's arm (``models.Arm``): sizes the ports.
        controller: a ``systems.controllers.SampledController`` block.
        plant_arm: the simulated arm, if it differs from the controller's
            (default ``arm``); its torque limits saturate the plant input.
        time_step: plant time step (s); 0 for a continuous plant, else finite > 0.
        x_ref: [nx] constant desired state, for controllers with a
            ``desired_state`` port.
        reference: a ``PiecewisePolynomial`` [nx] desired-state trajectory
            (instead of ``x_ref``).
        disturbances: ``TorquePulse`` s added to the plant's generalized forces.
        payload: (mass kg, [3] offset in the ee frame) added to the plant arm's
            end effector (the controller's model does not know it).
        meshcat: a ``Meshcat`` to visualise (and record) in.
        log_period: logging period (s); default the controller's period.
        outer: a layered stack's upper block (e.g. an ``MPCController``):
            it sees the plant state and drives ``controller`` (e.g. a PID
            block with ``feedforward=True``) through its ``desired_state``
            and ``torque`` (as feedforward) outputs.
        faults: a ``systems.faults.Faults``: measurement noise, sensor
            dropout, actuator delay, plant friction, payload, disturbances.

    Raises:
        ParameterError: a negative or non-finite ``time_step``.
        ShapeError: a disturbance whose tau is not [nv] of the plant arm
            (TypeError: a disturbance that is not a ``TorquePulse``).
    """
    time_step = check_time_step(time_step)  # before Drake, which aborts on a negative step
    plant_arm = arm if plant_arm is None else plant_arm
    nx, nu = arm.nq + arm.nv, arm.nu
    if faults is not None:
        payload = faults.payload if faults.payload is not None else payload
        disturbances = tuple(disturbances) + tuple(faults.disturbances)
    for p in disturbances:
        if not isinstance(p, TorquePulse):
            raise TypeError(f"disturbances: expected TorquePulse entries, got {p!r}")
        expect_vector(p.tau, plant_arm.nv, "TorquePulse.tau")
    builder = DiagramBuilder()
    handles = add_arm_plant(builder, plant_arm, time_step=time_step, payload=payload,
                            friction=None if faults is None or not np.any(faults.friction) else faults.friction)
    plant = handles.plant
    builder.AddSystem(controller)
    lim = plant_arm.torque_limits
    sat = builder.AddNamedSystem("saturation", Saturation(-lim, lim))
    measured = plant.get_state_output_port(handles.model_instance)
    torque = controller.get_torque_output_port()
    if faults is not None:
        from armstack.systems.faults import MeasurementNoise, SampleAndHold

        if np.any(faults.noise_std):
            noise = builder.AddSystem(MeasurementNoise(nx, faults.noise_std, faults.noise_seed, faults.noise_period))
            builder.Connect(measured, noise.get_input_port())
            measured = noise.get_output_port()
        if faults.dropout_probability > 0:
            drop = builder.AddSystem(SampleAndHold(nx, controller.period, dropout_probability=faults.dropout_probability,
                                                   seed=faults.noise_seed, name="sensor_dropout"))
            builder.Connect(measured, drop.get_input_port())
            measured = drop.get_output_port()
        if faults.delay_steps:
            delay = builder.AddSystem(SampleAndHold(nu, controller.period, delay_steps=faults.delay_steps,
                                                    name="actuator_delay"))
            builder.Connect(torque, delay.get_input_port())
            torque = delay.get_output_port()
    builder.Connect(measured, controller.get_state_input_port())
    builder.Connect(torque, sat.get_input_port())
    builder.Connect(sat.get_output_port(), plant.get_actuation_input_port(handles.model_instance))
    period = controller.period if log_period is None else expect_positive(log_period, "log_period")

    ref_port = None
    if outer is not None:
        builder.AddSystem(outer)
        builder.Connect(measured, outer.get_state_input_port())
        builder.Connect(outer.get_desired_state_output_port(), controller.get_desired_state_input_port())
        builder.Connect(outer.get_torque_output_port(), controller.GetInputPort("feedforward"))
        ref_port = outer.get_desired_state_output_port()
    elif controller._desired_port is not None:
        if reference is not None:
            src = builder.AddNamedSystem("reference", TrajectorySource(reference))
        else:
            if x_ref is None:
                raise ValueError(f"controller {controller.get_name()!r} needs x_ref or reference")
            src = builder.AddNamedSystem("reference", ConstantVectorSource(expect_vector(x_ref, nx, "x_ref")))
        ref_port = src.get_output_port()
        builder.Connect(ref_port, controller.get_desired_state_input_port())
    if disturbances:
        dist = builder.AddNamedSystem("disturbance", TrajectorySource(_pulses_source(disturbances, plant_arm.nv)))
        builder.Connect(dist.get_output_port(), plant.get_applied_generalized_force_input_port())

    loggers = {
        "x": LogVectorOutput(plant.get_state_output_port(handles.model_instance), builder, period),
        "u_cmd": LogVectorOutput(controller.get_torque_output_port(), builder, period),
        "u": LogVectorOutput(sat.get_output_port(), builder, period),
    }
    if ref_port is not None:
        loggers["x_ref"] = LogVectorOutput(ref_port, builder, period)
    for name, logger in loggers.items():
        logger.set_name(f"log_{name}")

    visualizer = None
    if meshcat is not None:
        from armstack.systems.replay import add_meshcat_visualizer

        visualizer = add_meshcat_visualizer(builder, handles.scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name(f"closed_loop_{arm.name}_{controller.get_name()}" + (f"_{outer.get_name()}" if outer else ""))
    return ClosedLoop(
        diagram=diagram,
        plant=plant,
        scene_graph=handles.scene_graph,
        controller=controller,
        arm=arm,
        extras={"outer": outer} if outer is not None else {},
        plant_arm=plant_arm,
        loggers=loggers,
        visualizer=visualizer,
        meshcat=meshcat,
    )


RUNAWAY_SPEED = 1e3  # rad/s: a joint this fast is a blow-up, not motion


def simulate(loop: ClosedLoop, *, x0, duration: float, html: str | Path | None = None,
             progress: bool = False) -> Trace:
    """Run the loop from x0 for ``duration`` seconds and return its trace.

    Args:
        x0: [nx] initial plant state [q, v].
        duration: simulated time (s).
        html: write a Meshcat static-HTML replay here (needs ``meshcat``).
        progress: show a progress bar over simulated time.

    Raises:
        SimulationError: the state became non-finite or ran away (a joint
            faster than ``RUNAWAY_SPEED``); the message names the time, the
            controller and the last finite state.  The run stops there.
    """
    arm = loop.plant_arm
    x0 = expect_vector(x0, arm.nq + arm.nv, "x0")
    duration = expect_positive(duration, "duration")
    if html is not None:
        from armstack.systems.files import check_writable

        if loop.visualizer is None:
            raise ValueError("html replay requested but the loop was built without meshcat")
        check_writable(html)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    plant_context = loop.plant.GetMyMutableContextFromRoot(context)
    loop.plant.SetPositionsAndVelocities(plant_context, x0)
    if loop.visualizer is not None and html is not None:
        from armstack.systems.replay import start_recording

        start_recording(loop.visualizer)
    from pydrake.systems.framework import EventStatus

    last_good = {"t": 0.0, "x": x0.copy()}
    nq = arm.nq

    def monitor(root_context):
        x = loop.plant.GetPositionsAndVelocities(loop.plant.GetMyContextFromRoot(root_context))
        if not np.all(np.isfinite(x)) or np.max(np.abs(x[nq:])) > RUNAWAY_SPEED:
            return EventStatus.Failed(loop.plant, "state non-finite or running away")
        last_good["t"], last_good["x"] = root_context.get_time(), x.copy()
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.Initialize()
    try:
        if progress:
            from tqdm import tqdm

            steps = 50
            # disable=None: a bar on a terminal only, not in logs.
            with tqdm(total=steps, desc=f"simulating {duration:g} s", leave=False, disable=None) as bar:
                for i in range(1, steps + 1):
                    simulator.AdvanceTo(duration * i / steps)
                    bar.update(1)
        else:
            simulator.AdvanceTo(duration)
    except RuntimeError as exc:
        raise SimulationError(
            f"simulation of {loop.diagram.get_name()!r} stopped at t = {last_good['t']:.4f} s under "
            f"controller {loop.controller.get_name()!r}: the state became non-finite or ran away "
            f"(|v| > {RUNAWAY_SPEED:g} rad/s); last finite state {np.array2string(last_good['x'], precision=4)}"
        ) from exc
    trace = _trace(loop, context)
    if not np.all(np.isfinite(trace.x)):
        k = int(np.argmax(~np.all(np.isfinite(trace.x), axis=1)))
        raise SimulationError(
            f"state became non-finite at t = {trace.t[k]:.4f} s under {loop.controller.get_name()!r}; "
            f"last finite state {trace.x[k - 1] if k else x0}"
        )
    if html is not None:
        from armstack.systems.replay import write_replay

        write_replay(loop.meshcat, loop.visualizer, html)
    return trace


def _trace(loop: ClosedLoop, context) -> Trace:
    logs = {k: lg.FindLog(context) for k, lg in loop.loggers.items()}
    t = logs["x"].sample_times()
    n = len(t)

    def data(key):
        d = logs[key].data().T
        return d[:n]

    x = data("x")
    x_ref = data("x_ref") if "x_ref" in logs else np.full_like(x, np.nan)
    return Trace(
        t=t.copy(),
        x=x.copy(),
        u_cmd=data("u_cmd").copy(),
        u=data("u").copy(),
        x_ref=x_ref.copy(),
        torque_limits=np.array(loop.plant_arm.torque_limits),
    )
