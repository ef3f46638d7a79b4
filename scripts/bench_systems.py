"""Benchmark the armstack PD block in a closed loop against Drake's C++ blocks.

Simulates --duration seconds of an arm (default UR5) holding a pose after a
perturbation, twice on the same Drake plant (discrete, 1 ms step by default):

* armstack: the ``PIDController`` block (PD + gravity compensation from the
  controller's Pinocchio model, 1 kHz zero-order hold), built with
  ``timing=False`` (no ``compute_time`` state, output or logger: nothing here
  reads it), ``Saturation``, three loggers (``systems.diagram.build_closed_loop``);
* armstack_cxx: the same PD as ``systems.DrakePDController`` -- Drake's C++
  ``PidController`` + ``InverseDynamics`` + ``Saturation`` + ``ZeroOrderHold``
  at the period, in ``build_closed_loop`` (the same trace as the
  ``PIDController`` block to 1e-9: tests/systems/test_drake_pd.py);
* drake: Drake's C++ ``PidController`` + ``InverseDynamics`` in gravity
  compensation mode, an ``Adder``, the same ``Saturation`` and loggers, not
  sampled (evaluated at every plant step: the reference);
* python_floor: the ``armstack`` loop with a block that only reads its state
  port and writes, at each sample, the torque the PD block held there (its
  run replayed: the same plant trajectory): what any Python block's sample
  costs in Drake (pydrake's event dispatch, the port and the state), the
  floor under the PD block's overhead.

Prints one JSON object: median wall time of each (over --repeats runs,
interleaved), their ratios to the reference (targets: both blocks <= 1.5),
each armstack loop's overhead per control step over Drake's (µs: the
wall-time difference over the number of steps; the floor's too), the PD
block's own share per sample (its overhead over the floor's: the law and its
memory), the load average before and after, and the final errors (all must
hold; the floor's equals the PD block's, the same trajectory).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics, PidController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput, Saturation

from armstack import models
from armstack.errors import ArmstackError
from armstack.experiments import cli
from armstack.experiments.report import print_verdict, verdict
from armstack.stack import PID, gains_for_bandwidth
from armstack.systems import (DrakePDController, PIDController, PlantScenario, SampledController, add_arm_plant,
                              build_closed_loop, make_arm_plant, simulate)


def drake_loop(arm, kp, kd, x_ref, time_step, period):
    builder = DiagramBuilder()
    handles = add_arm_plant(builder, arm, time_step=time_step)
    plant = handles.plant
    model_plant = make_arm_plant(arm)  # the controller's own model
    pid = builder.AddSystem(PidController(kp, np.zeros(arm.nv), kd))
    grav = builder.AddSystem(InverseDynamics(model_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    add = builder.AddSystem(Adder(2, arm.nu))
    sat = builder.AddSystem(Saturation(-arm.torque_limits, arm.torque_limits))
    ref = builder.AddSystem(ConstantVectorSource(x_ref))
    state = plant.get_state_output_port(handles.model_instance)
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(ref.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(state, grav.get_input_port_estimated_state())
    builder.Connect(pid.get_output_port_control(), add.get_input_port(0))
    builder.Connect(grav.get_output_port_generalized_force(), add.get_input_port(1))
    builder.Connect(add.get_output_port(), sat.get_input_port())
    builder.Connect(sat.get_output_port(), plant.get_actuation_input_port(handles.model_instance))
    for port in (state, add.get_output_port(), sat.get_output_port()):
        LogVectorOutput(port, builder, period)
    # InverseDynamics holds a raw pointer to model_plant: the caller keeps it alive.
    return builder.Build(), plant, model_plant


class RecordedPD(PIDController):
    """The PD block, keeping the torque of every sample it takes (in order)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.samples = []

    def _update(self, context, discrete_state):
        super()._update(context, discrete_state)
        self.samples.append(discrete_state.get_value(self._torque_index).copy())


class ReplayedTorque(SampledController):
    """A block that samples its state port and holds, at sample k, the torque
    ``us[k]`` recorded from the PD block's run: the same plant trajectory as that
    run, at the cost of a Python block's sample without any control law."""

    def __init__(self, nx, us, period):
        super().__init__(nx, us.shape[1], period, has_desired_state=True, timing=False)  # (0 before, as the PD)
        self._us, self._last = np.array(us, dtype=float), len(us) - 1

    def _update(self, context, discrete_state):
        self._state_port.Eval(context)
        k = min(int(context.get_time() / self.period + 0.5), self._last)
        discrete_state.set_value(self._torque_index, self._us[k])


def run(diagram, plant, x0, duration) -> tuple[float, np.ndarray]:
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), x0)
    t0 = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - t0
    return wall, plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(context))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="ur5")
    parser.add_argument("--duration", type=cli.duration(), default=5.0, help="simulated seconds")
    parser.add_argument("--period", type=cli.step(), default=0.001, help="controller period (s)")
    parser.add_argument("--time-step", type=cli.finite_float(0, at_most=0.1), default=0.001,
                        help="plant step (s); 0 for continuous")
    parser.add_argument("--repeats", type=cli.count(1, cli.MAX_REPEATS), default=5,
                        help="runs of each loop (median taken)")
    parser.add_argument("--seed", type=cli.seed, default=0)
    args = parser.parse_args(argv)
    try:
        arm = models.load_arm(args.robot)
    except ArmstackError as exc:
        parser.error(str(exc))
    rng = np.random.default_rng(args.seed)
    x_ref = np.concatenate((arm.reference_q, np.zeros(arm.nv)))
    x0 = x_ref + np.concatenate((0.05 * rng.standard_normal(arm.nq), np.zeros(arm.nv)))
    kp, _, kd = gains_for_bandwidth(arm, omega=30.0)

    scenario = PlantScenario(time_step=args.time_step)
    loops = {
        "armstack": build_closed_loop(arm, PIDController(PID.for_arm(arm, args.period, kp=kp, kd=kd), timing=False),
                                      reference=x_ref, scenario=scenario),
        "armstack_cxx": build_closed_loop(arm, DrakePDController(PID.for_arm(arm, args.period, kp=kp, kd=kd), arm),
                                          reference=x_ref, scenario=scenario),
    }
    recorder = RecordedPD(PID.for_arm(arm, args.period, kp=kp, kd=kd), timing=False)
    simulate(build_closed_loop(arm, recorder, reference=x_ref, scenario=scenario), x0=x0, duration=args.duration)
    loops["python_floor"] = build_closed_loop(arm, ReplayedTorque(2 * arm.nv, np.array(recorder.samples), args.period),
                                              reference=x_ref, scenario=scenario)
    *theirs, model_plant = drake_loop(arm, kp, kd, x_ref, args.time_step, args.period)  # model_plant: kept alive
    load_before = os.getloadavg()
    walls = {label: [] for label in (*loops, "drake_cpp")}
    finals = {}
    for _ in range(args.repeats):
        for label, loop in loops.items():
            walls[label].append(run(loop.diagram, loop.plant, x0, args.duration)[0])
        walls["drake_cpp"].append(run(*theirs, x0, args.duration)[0])
    for label, loop in loops.items():
        finals[label] = run(loop.diagram, loop.plant, x0, args.duration)[1]
    finals["drake_cpp"] = run(*theirs, x0, args.duration)[1]
    load_after = os.getloadavg()
    med = {k: float(np.median(v)) for k, v in walls.items()}
    steps = round(args.duration / args.period)
    result = {
        "benchmark": "systems",
        "robot": arm.name,
        "simulated_s": args.duration,
        "controller_period_s": args.period,
        "plant_time_step_s": args.time_step,
        "repeats": args.repeats,
        "median_wall_s": med,
        "ratio_armstack_over_drake_cpp": med["armstack"] / med["drake_cpp"],
        "ratio_armstack_cxx_over_drake_cpp": med["armstack_cxx"] / med["drake_cpp"],
        "control_steps": steps,
        "per_step_overhead_us": 1e6 * (med["armstack"] - med["drake_cpp"]) / steps,
        "per_step_overhead_cxx_us": 1e6 * (med["armstack_cxx"] - med["drake_cpp"]) / steps,
        "per_step_overhead_python_floor_us": 1e6 * (med["python_floor"] - med["drake_cpp"]) / steps,
        "pd_law_per_sample_us": 1e6 * (med["armstack"] - med["python_floor"]) / steps,
        "load_average": {"before": list(load_before), "after": list(load_after)},
        "target_ratio": 1.5,
        "target_ratio_cxx": 1.5,
        "final_error_rad": {k: float(np.max(np.abs(v[: arm.nq] - x_ref[: arm.nq]))) for k, v in finals.items()},
    }
    result["verdict"] = verdict([("armstack/drake_cpp wall time", result["ratio_armstack_over_drake_cpp"],
                                  result["target_ratio"]),
                                 ("armstack_cxx/drake_cpp wall time", result["ratio_armstack_cxx_over_drake_cpp"],
                                  result["target_ratio_cxx"])], note="targets of this benchmark's docstring")
    print_verdict(result["verdict"], "bench_systems")
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
