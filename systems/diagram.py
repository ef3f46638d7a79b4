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

Build a loop once and run it many times: pydrake 1.51 never frees a Diagram
holding a Python LeafSystem (every armstack block is one), so a loop built
per run stays in memory, about 1 MiB each (Drake issues #22515, #23161,
#23930).  ``simulate`` gives every call a new Simulator and Context on the
same diagram; ``experiments.sweeps`` runs sweeps that way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Saturation, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial, Trajectory

from armstack.models.checks import expect_finite, expect_positive, expect_vector
from armstack.models.errors import ParameterError, ShapeError, SimulationError
from armstack.systems.builder import build_diagram
from armstack.systems.plant import add_arm_plant
from armstack.systems.runaway import (RUNAWAY_SPEED, RUNAWAY_TURNS_PAST_LIMIT, RUNAWAY_TURNS_UNBOUNDED, plausible,
                                      plausible_box, runaway, runaway_bounds)
from armstack.systems.scenario import PlantScenario, TorquePulse

__all__ = ["RUNAWAY_SPEED", "RUNAWAY_TURNS_PAST_LIMIT", "RUNAWAY_TURNS_UNBOUNDED", "ClosedLoop", "PlantScenario",
           "TorquePulse", "Trace", "build_closed_loop", "log_samples", "pulses_trajectory", "reference_source",
           "runaway", "runaway_bounds", "simulate"]


@dataclass
class ClosedLoop:
    """A built closed loop and the handles to its parts.

    ``model_instance`` is the plant arm's ``ModelInstanceIndex``; ``geometry``
    (``systems.scene.PlantGeometry``), for a scenario with a scene, holds the
    obstacles' and the robot shapes' GeometryIds by name and the collision
    model's pairs that ``simulate`` measures (``Trace.clearance``); else None.
    """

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
    sample_loggers: dict = field(default_factory=dict)
    model_instance: object | None = None
    geometry: object | None = None  # systems.scene.PlantGeometry of a scene's run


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
        compute_time: block name -> [K] wall time (s) of each of the K
            samples the block took in the run, in order (its
            ``compute_time`` output, logged at the block's own period).
        diagnostics: block name -> [K, 5] the MPC block's ``diagnostics``
            for each sample (columns ``MPCController.DIAGNOSTICS``).
        clearance: Drake's signed distances of the collision pairs along the
            run (``systems.clearance.MeasuredClearance``: ``min_scene``, ``min_self``,
            ``summary()``), for a loop with a scene; else None.
        target: [T, m] what the controller's ``target`` port received (a
            loop built with ``target=``); else None.
    """

    t: np.ndarray
    x: np.ndarray
    u_cmd: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    torque_limits: np.ndarray
    compute_time: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    clearance: object | None = None
    target: np.ndarray | None = None

    @classmethod
    def from_logs(cls, loggers: dict, context, torque_limits, samples: dict | None = None) -> Trace:
        """The trace of a finished run from its ``VectorLogSink`` s.

        Args:
            loggers: "x", "u_cmd", "u" and optionally "x_ref" and "target" -> the logger
                (``LogVectorOutput``) of that signal; all log at one period.
            context: the simulator's root context.
            torque_limits: [nu] the plant's limits (N·m).
            samples: block name -> {"compute_time": logger[, "diagnostics":
                logger]} of a block's per-sample outputs, each logged at the
                block's own period (``log_samples``).
        """
        logs = {k: lg.FindLog(context) for k, lg in loggers.items()}
        t = logs["x"].sample_times().copy()
        n = len(t)

        def data(key):
            return logs[key].data().T[:n].copy()

        x = data("x")
        compute_time, diagnostics = {}, {}
        for block, block_loggers in (samples or {}).items():
            times = block_loggers["compute_time"].FindLog(context).data()[0]
            # A log at t = k T holds sample k - 1 (Drake publishes before the
            # update at the same time); the entry at t = 0 precedes any sample.
            taken = np.isfinite(times)
            compute_time[block] = times[taken].copy()
            if "diagnostics" in block_loggers:
                diagnostics[block] = block_loggers["diagnostics"].FindLog(context).data().T[taken].copy()
        return cls(t=t, x=x, u_cmd=data("u_cmd"), u=data("u"),
                   x_ref=data("x_ref") if "x_ref" in logs else np.full_like(x, np.nan),
                   torque_limits=np.array(torque_limits, dtype=float),
                   compute_time=compute_time, diagnostics=diagnostics,
                   target=data("target") if "target" in logs else None)


def log_samples(builder, block) -> dict:
    """Loggers of a controller block's per-sample outputs, at the block's own period.

    Args:
        builder: the ``DiagramBuilder`` holding ``block``.
        block: a ``SampledController`` (``compute_time`` output; an MPC block
            also has ``diagnostics``).

    Returns:
        {"compute_time": logger[, "diagnostics": logger]}, for ``Trace.from_logs``.
    """
    name = block.get_name()
    out = {"compute_time": LogVectorOutput(block.get_compute_time_output_port(), builder, block.period)}
    if hasattr(block, "get_diagnostics_output_port"):
        out["diagnostics"] = LogVectorOutput(block.get_diagnostics_output_port(), builder, block.period)
    for key, logger in out.items():
        logger.set_name(f"log_{name}_{key}")
    return out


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
    collision=None,
    target=None,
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
        meshcat: a ``Meshcat`` to visualise and record in
            (``replay.add_replay_recorder``): the camera is framed on the
            plant arm and recording starts, so that any run of the diagram
            can be written with ``replay.write_replay`` (``simulate`` starts
            a new recording for each run).
        log_period: logging period (s); default the controller's period.
            Each block's ``compute_time`` (and an MPC's ``diagnostics``) is
            logged at the block's own period (``Trace.compute_time``).
        collision: with ``scenario.scene``: the plant arm's collision model
            (``models.collision.CollisionModel``) whose shapes the plant holds
            and whose pairs ``simulate`` measures; default one of the plant arm
            and the scene with its defaults (``systems.scene.arm_collision_model``).
            The obstacles and the robot's shapes are welded in before the plant
            is finalized (``systems.scene.add_plant_geometry``); the loop keeps
            their ids and pairs (``ClosedLoop.geometry``).
        target: for a controller with a ``target`` input (an MPC with a
            task-space objective): a Drake source of its target, wired into
            that port and logged (``Trace.target``) -- a pydrake
            ``Trajectory`` of the port's size, or a ``System`` whose output 0
            has it (e.g. a ``systems.targets.TrajectoryPreview`` for a window port).

    Raises:
        ParameterError: a controller that needs a reference and got none, or
            a reference for one that takes none; a controller and an outer
            block of one name; a block already in another diagram.
        ShapeError: a disturbance whose tau is not [nv] of the plant arm, a
            noise_std that is not a scalar or [nx], a friction not a scalar or [nv], a
            plant arm whose size differs from ``arm``, a controller whose
            ports do not fit the arm, a reference of the wrong size.
        TypeError: a scenario that is not a ``PlantScenario``.
    """
    if not isinstance(scenario, PlantScenario):
        raise TypeError(f"scenario: expected a PlantScenario, got {scenario!r}")
    if collision is not None and scenario.scene is None:
        raise ParameterError("collision: a collision model is used with a scene; expected none without "
                             "scenario.scene, or PlantScenario(scene=...)")
    plant_arm = arm if scenario.plant_arm is None else scenario.plant_arm
    if (plant_arm.nq, plant_arm.nv) != (arm.nq, arm.nv):
        raise ShapeError(f"scenario.plant_arm: expected an arm of nq = {arm.nq}, nv = {arm.nv} like the "
                         f"controller's {arm.name!r}, got {plant_arm.name!r} (nq = {plant_arm.nq}, nv = {plant_arm.nv})")
    nx, nu = arm.nq + arm.nv, arm.nu
    name = controller.get_name()
    for role, block in (("controller", controller), ("outer", outer)):
        if block is not None and (getattr(block, "nx", nx), getattr(block, "nu", nu)) != (nx, nu):
            raise ShapeError(f"{role} {block.get_name()!r}: expected a block for {arm.name!r} (state [{nx}], "
                             f"torque [{nu}]), got state [{block.nx}], torque [{block.nu}]")
    if outer is not None and outer.get_name() == name:
        raise ParameterError(f"outer: the outer block and the controller are both named {name!r}; expected "
                             f"two names (e.g. name='mpc' and name='pd')")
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
    for attr, n, what in (("noise_std", nx, "nx"), ("friction", plant_arm.nv, "nv")):
        value = np.asarray(getattr(scenario, attr), dtype=float)
        if value.ndim == 1 and value.shape != (n,):
            raise ShapeError(f"scenario.{attr}: expected a scalar or ({n},) (the arm's {what}), "
                             f"got {value.shape}")
    builder = DiagramBuilder()
    handles = add_arm_plant(builder, plant_arm, time_step=scenario.time_step, payload=scenario.payload,
                            friction=scenario.friction if np.any(scenario.friction) else None,
                            scene=scenario.scene, collision=collision)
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
    target_port = None
    if target is not None:
        if not hasattr(controller, "get_target_input_port"):
            raise ParameterError(f"target: controller {name!r} has no target input port; expected none")
        port = controller.get_target_input_port()
        from armstack.systems.targets import target_source

        src = target_source(target, port.size())
        if not src.get_name() or src.get_name().startswith("drake/"):
            src.set_name("target")
        builder.AddSystem(src)
        target_port = src.get_output_port(0)
        builder.Connect(target_port, port)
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
    if target_port is not None:
        loggers["target"] = LogVectorOutput(target_port, builder, period)
    for key, logger in loggers.items():
        logger.set_name(f"log_{key}")
    sample_loggers = {block.get_name(): log_samples(builder, block) for block in (controller, outer)
                      if block is not None and hasattr(block, "get_compute_time_output_port")
                      and getattr(block, "timing", True)}

    visualizer = None
    if meshcat is not None:
        from armstack.systems.replay import add_replay_recorder

        visualizer = add_replay_recorder(builder, handles.scene_graph, meshcat, arm=plant_arm)
    diagram = build_diagram(builder, name=f"closed_loop_{arm.name}_{name}" + (f"_{outer.get_name()}" if outer else ""))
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
        sample_loggers=sample_loggers,
        model_instance=handles.model_instance,
        geometry=handles.geometry,
    )


def simulate(loop: ClosedLoop, *, x0, duration: float, html: str | Path | None = None,
             progress: bool = False, context=None, clearance_stride: int | None = 1) -> Trace:
    """Run the loop from x0 for ``duration`` seconds and return its trace.

    Every call runs in a new Simulator on ``loop.diagram``: one built loop
    serves any number of runs (see the module docstring on why a sweep
    should reuse its loops).  A loop with a visualiser records each run
    afresh (the recording holds the last run).

    Args:
        x0: [nx] initial plant state [q, v].
        duration: simulated time (s).
        html: write a Meshcat static-HTML replay here (needs ``meshcat``),
            its camera framed on the volume the run swept (``replay.frame_run``:
            every logged posture, the goal marker, the scene's objects, and
            the obstacles near the arm, ``systems.scene.framing_points``).
        progress: show a progress bar over simulated time.
        context: a fresh Context of ``loop.diagram`` (at t = 0) to run in,
            with per-run parameters already set (e.g. a noise seed); default
            a new default Context.  The plant state in it is set to x0.
        clearance_stride: on a loop with a scene, measure Drake's clearance
            (``systems.clearance.measure_clearance``, ``Trace.clearance``) at
            every ``clearance_stride``-th logged sample (and the last); None
            skips it.  Default 1: every sample.

    Raises:
        ParameterError: a ``context`` of another system, or not at t = 0;
            ``html`` on a loop built without ``meshcat`` (the message names the fix).
        SimulationError: the run ran away (``runaway``: a non-finite state,
            a joint faster than ``RUNAWAY_SPEED``, or beyond
            ``runaway_bounds``); the message names the time, the controller,
            the reason and the last plausible state.  The run stops there.
        Exception: an error raised inside a block (a controller's own bug or
            refusal) passes through with its type and message.
    """
    arm = loop.plant_arm
    x0 = expect_vector(x0, arm.nq + arm.nv, "x0")
    duration = expect_positive(duration, "duration")
    if clearance_stride is not None:
        from armstack.systems.clearance import check_stride

        check_stride(clearance_stride)
    if html is not None:
        from armstack.systems.files import check_writable

        if loop.visualizer is None:
            raise ParameterError(f"simulate(html={str(html)!r}): html replay requested but the loop was built "
                                 f"without meshcat, so it records nothing; build it with build_closed_loop(..., "
                                 f"meshcat=make_meshcat()) (from armstack.systems import make_meshcat), or pass "
                                 f"html=None")
        check_writable(html)
    if context is not None:
        try:
            loop.diagram.ValidateContext(context)
        except RuntimeError as exc:
            raise ParameterError(f"context: expected a Context of {loop.diagram.get_name()!r} "
                                 f"(loop.diagram.CreateDefaultContext()), got another system's") from exc
        if context.get_time() != 0.0:
            raise ParameterError(f"context: expected a fresh Context at t = 0 s, got one at t = "
                                 f"{context.get_time()!r} s (reset it with loop.diagram.SetDefaultContext(context) "
                                 f"and context.SetTime(0.0))")
    simulator = Simulator(loop.diagram) if context is None else Simulator(loop.diagram, context)
    context = simulator.get_mutable_context()
    plant_context = loop.plant.GetMyMutableContextFromRoot(context)
    loop.plant.SetPositionsAndVelocities(plant_context, x0)
    if loop.visualizer is not None:
        from armstack.systems.replay import start_recording

        loop.visualizer.DeleteRecording()
        start_recording(loop.visualizer)
    from pydrake.systems.framework import EventStatus

    last_good = {"t": 0.0, "x": x0.copy()}
    failure = {}
    # Called at every integrator step: one comparison with the plausible box, and
    # ``runaway``'s diagnosis only for a state outside it (NaN included).
    box = tuple(bound.tolist() for bound in plausible_box(arm))
    plant = loop.plant

    def monitor(root_context):  # (root_context is the simulator's: plant_context is its plant's)
        x = plant.GetPositionsAndVelocities(plant_context)
        if not plausible(box, x):
            why = runaway(arm, x)
            if why is not None:
                failure.update(t=root_context.get_time(), why=why)
                return EventStatus.Failed(plant, why)
        last_good["t"], last_good["x"] = root_context.get_time(), x
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    try:
        simulator.Initialize()
        if progress:
            from armstack.models.progress import progress_bar

            steps = 50
            # A bar on a terminal; off one (piped, logged) a plain line every 5 s on stderr.
            with progress_bar(steps, f"simulating {duration:g} s", leave=False) as bar:
                for i in range(1, steps + 1):
                    simulator.AdvanceTo(duration * i / steps)
                    bar.update(1)
        else:
            simulator.AdvanceTo(duration)
    except RuntimeError as exc:
        if not failure:
            raise  # not a runaway: a block's own error, with its type and message
        raise SimulationError(
            f"simulation of {loop.diagram.get_name()!r} ran away at t = {failure['t']:.4f} s under controller "
            f"{loop.controller.get_name()!r}: {failure['why']}; last plausible state (t = {last_good['t']:.4f} s) "
            f"{np.array2string(last_good['x'], precision=4)}"
        ) from exc
    trace = Trace.from_logs(loop.loggers, context, loop.plant_arm.torque_limits, samples=loop.sample_loggers)
    if not np.all(np.isfinite(trace.x)):
        k = int(np.argmax(~np.all(np.isfinite(trace.x), axis=1)))
        raise SimulationError(
            f"state became non-finite at t = {trace.t[k]:.4f} s under {loop.controller.get_name()!r}; "
            f"last finite state {trace.x[k - 1] if k else x0}"
        )
    if clearance_stride is not None and loop.geometry is not None and loop.geometry.pairs:
        import dataclasses

        from armstack.systems.clearance import measure_clearance

        trace = dataclasses.replace(trace, clearance=measure_clearance(loop, trace, stride=clearance_stride))
    if html is not None:
        from armstack.systems.replay import frame_run, write_replay

        qs = trace.x[:, : loop.plant_arm.nq]
        scene = loop.scenario.scene if loop.scenario is not None else None
        if scene is not None:
            from armstack.systems.scene import framing_points

            frame_run(loop.meshcat, loop.plant_arm, qs, extra_points=framing_points(scene, loop.plant_arm, qs))
        else:
            frame_run(loop.meshcat, loop.plant_arm, qs)
        write_replay(loop.meshcat, loop.visualizer, html)
    return trace
