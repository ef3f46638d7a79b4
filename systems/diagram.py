"""Closed-loop diagrams: the Drake plant, a controller block, references,
disturbances, loggers and an optional Meshcat visualiser, and a runner that
returns a trace.

    reference ──► [controller] ──u_cmd──► [saturation] ──u──► [plant] ──x──┐
                       ▲                                ▲ disturbance      │
                       └──────────────── state ─────────┴──────────────────┘

The controller sees only the measured state port; its model is its own. The
plant saturates the applied torque at the plant arm's limits.  Everything
about the simulated world (plant arm, time step, payload, friction,
disturbances, sensor and actuator faults) comes in as one
``systems.scenario.PlantScenario``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Saturation, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial, Trajectory

from armstack.models._validate import expect_finite, expect_positive, expect_vector
from armstack.models.errors import ParameterError, ShapeError, SimulationError
from armstack.systems.plant import add_arm_plant
from armstack.systems.scenario import PlantScenario, TorquePulse

__all__ = ["ClosedLoop", "PlantScenario", "TorquePulse", "Trace", "build_closed_loop", "pulses_trajectory",
           "reference_source", "simulate"]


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
    scenario: PlantScenario | None = None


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

    @classmethod
    def from_logs(cls, loggers: dict, context, torque_limits) -> Trace:
        """The trace of a finished run from its ``VectorLogSink`` s.

        Args:
            loggers: "x", "u_cmd", "u" and optionally "x_ref" -> the logger
                (``LogVectorOutput``) of that signal; all log at one period.
            context: the simulator's root context.
            torque_limits: [nu] the plant's limits (N·m).
        """
        logs = {k: lg.FindLog(context) for k, lg in loggers.items()}
        t = logs["x"].sample_times().copy()
        n = len(t)

        def data(key):
            return logs[key].data().T[:n].copy()

        x = data("x")
        return cls(t=t, x=x, u_cmd=data("u_cmd"), u=data("u"),
                   x_ref=data("x_ref") if "x_ref" in logs else np.full_like(x, np.nan),
                   torque_limits=np.array(torque_limits, dtype=float))


def pulses_trajectory(pulses, nv: int) -> PiecewisePolynomial:
    """A zero-order-hold trajectory [nv] of the summed torque pulses (N·m).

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


def reference_source(reference, nx: int):
    """A Drake source block of a desired state.

    Args:
        reference: one of
            - [nx] a constant desired state;
            - a pydrake ``Trajectory`` [nx] (e.g. a ``PiecewisePolynomial``);
            - (xs [M+1, nx], dt): knots xs[k] at t = k dt (s), linearly
              interpolated (first-order hold), held at xs[M] past the end.
        nx: the state size.

    Returns:
        a ``ConstantVectorSource`` or a ``TrajectorySource``.

    Raises:
        ShapeError, NonFiniteError: a reference of the wrong size, or non-finite.
        ParameterError: a non-positive dt.
    """
    if isinstance(reference, Trajectory):
        if (reference.rows(), reference.cols()) != (nx, 1):
            raise ShapeError(f"reference: expected a trajectory of shape ({nx}, 1), "
                             f"got ({reference.rows()}, {reference.cols()})")
        return TrajectorySource(reference)
    if isinstance(reference, tuple) and len(reference) == 2 and np.ndim(reference[0]) == 2:
        xs, dt = reference
        xs = expect_finite(np.asarray(xs, dtype=float), "reference xs")
        if xs.shape[1] != nx or len(xs) < 1:
            raise ShapeError(f"reference xs: expected knots of shape (M+1, {nx}), got {xs.shape}")
        try:
            dt = expect_positive(dt, "reference dt")
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        xs = np.vstack((xs, xs)) if len(xs) == 1 else xs  # one knot: a constant
        return TrajectorySource(PiecewisePolynomial.FirstOrderHold(np.arange(len(xs)) * dt, xs.T))
    return ConstantVectorSource(expect_vector(reference, nx, "reference"))


def build_closed_loop(
    arm,
    controller,
    *,
    scenario: PlantScenario = PlantScenario(),
    reference=None,
    outer=None,
    meshcat=None,
    log_period: float | None = None,
) -> ClosedLoop:
    """Wire plant + controller block (+ reference, faults, disturbances,
    visualiser, loggers).

    Args:
        arm: the controller's arm (``models.Arm``): sizes the ports.
        controller: a ``systems.controllers.SampledController`` block.
        scenario: the simulated world (``systems.scenario.PlantScenario``):
            the plant arm (default ``arm``) whose torque limits saturate the
            plant input, its time step, payload, friction, disturbances, and
            the measurement noise, sensor dropout and actuator delay between
            plant and controller.
        reference: the desired state of a controller that needs one
            (``controller.needs_reference``): a [nx] vector, a pydrake
            ``Trajectory`` or (xs, dt) knots (see ``reference_source``).
            Refused for a controller that has no ``desired_state`` input.
        outer: a layered stack's upper block (e.g. an ``MPCController``):
            it sees the measured state and drives ``controller`` (e.g. a PID
            block with ``feedforward=True``) through its ``desired_state``
            and ``torque`` (as feedforward) outputs; then no ``reference``.
        meshcat: a ``Meshcat`` to visualise (and record) in.
        log_period: logging period (s); default the controller's period.

    Raises:
        ParameterError: a controller that needs a reference and got none, or
            a reference for one that takes none.
        ShapeError: a disturbance whose tau is not [nv] of the plant arm, a
            plant arm whose size differs from ``arm``, a reference of the
            wrong size.
        TypeError: a scenario that is not a ``PlantScenario``.
    """
    if not isinstance(scenario, PlantScenario):
        raise TypeError(f"scenario: expected a PlantScenario, got {scenario!r}")
    plant_arm = arm if scenario.plant_arm is None else scenario.plant_arm
    if (plant_arm.nq, plant_arm.nv) != (arm.nq, arm.nv):
        raise ShapeError(f"scenario.plant_arm: expected an arm of nq = {arm.nq}, nv = {arm.nv} like the "
                         f"controller's {arm.name!r}, got {plant_arm.name!r} (nq = {plant_arm.nq}, nv = {plant_arm.nv})")
    nx, nu = arm.nq + arm.nv, arm.nu
    name = controller.get_name()
    if outer is not None and reference is not None:
        raise ParameterError(f"reference: {name!r} is driven by the outer block {outer.get_name()!r}; "
                             f"expected no reference, got {reference!r}")
    if outer is None and controller.needs_reference and reference is None:
        raise ParameterError(f"controller {name!r} needs a reference (a desired state [nx], a trajectory "
                             f"or (xs, dt)), got none")
    if outer is None and not controller.needs_reference and reference is not None:
        raise ParameterError(f"reference: controller {name!r} has no desired_state input; expected none, "
                             f"got {reference!r}")
    disturbances = scenario.disturbances
    for p in disturbances:
        expect_vector(p.tau, plant_arm.nv, "TorquePulse.tau")
    builder = DiagramBuilder()
    handles = add_arm_plant(builder, plant_arm, time_step=scenario.time_step, payload=scenario.payload,
                            friction=scenario.friction if np.any(scenario.friction) else None)
    plant = handles.plant
    builder.AddSystem(controller)
    lim = plant_arm.torque_limits
    sat = builder.AddNamedSystem("saturation", Saturation(-lim, lim))
    measured = plant.get_state_output_port(handles.model_instance)
    torque = controller.get_torque_output_port()
    from armstack.systems.faults import MeasurementNoise, SampleAndHold

    if np.any(scenario.noise_std):
        noise = builder.AddSystem(MeasurementNoise(nx, scenario.noise_std, scenario.noise_seed, scenario.noise_period))
        builder.Connect(measured, noise.get_input_port())
        measured = noise.get_output_port()
    if scenario.dropout_probability > 0:
        drop = builder.AddSystem(SampleAndHold(nx, controller.period, dropout_probability=scenario.dropout_probability,
                                               seed=scenario.noise_seed, name="sensor_dropout"))
        builder.Connect(measured, drop.get_input_port())
        measured = drop.get_output_port()
    if scenario.delay_steps:
        delay = builder.AddSystem(SampleAndHold(nu, controller.period, delay_steps=scenario.delay_steps,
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
        builder.Connect(outer.get_torque_output_port(), controller.get_feedforward_input_port())
        ref_port = outer.get_desired_state_output_port()
    elif controller.needs_reference:
        src = builder.AddNamedSystem("reference", reference_source(reference, nx))
        ref_port = src.get_output_port()
        builder.Connect(ref_port, controller.get_desired_state_input_port())
    if disturbances:
        dist = builder.AddNamedSystem("disturbance", TrajectorySource(pulses_trajectory(disturbances, plant_arm.nv)))
        builder.Connect(dist.get_output_port(), plant.get_applied_generalized_force_input_port())

    loggers = {
        "x": LogVectorOutput(plant.get_state_output_port(handles.model_instance), builder, period),
        "u_cmd": LogVectorOutput(controller.get_torque_output_port(), builder, period),
        "u": LogVectorOutput(sat.get_output_port(), builder, period),
    }
    if ref_port is not None:
        loggers["x_ref"] = LogVectorOutput(ref_port, builder, period)
    for key, logger in loggers.items():
        logger.set_name(f"log_{key}")

    visualizer = None
    if meshcat is not None:
        from armstack.systems.replay import add_meshcat_visualizer

        visualizer = add_meshcat_visualizer(builder, handles.scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name(f"closed_loop_{arm.name}_{name}" + (f"_{outer.get_name()}" if outer else ""))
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
        scenario=scenario,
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
    trace = Trace.from_logs(loop.loggers, context, loop.plant_arm.torque_limits)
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

