"""Hold a pose with joint-level PD + gravity compensation, on the Drake plant.

Two experiments, each a closed loop of the armstack PID block (1 kHz, zero-order
hold, torques saturated at the arm's limits) around a Drake MultibodyPlant:

1. pulse: PD + gravity compensation holds the reference posture while a torque
   pulse hits every joint; the arm is knocked away and returns.
2. payload: the plant carries a payload at the end effector that the
   controller's model lacks, so gravity compensation is wrong: PD settles with
   a steady-state error; PID's integral term removes it (anti-windup: clamp).

Writes the replay of the pulse run to --html, a plot of all runs to --plot and
the metrics (settling time, overshoot, steady-state error, max |u|/limit,
saturated fraction) to --json.

Reached when the pulse run returns within 1e-3 rad of the pose and the PID
run under the payload ends within 1e-3 rad (the PD payload run's sag is the
lesson, not a failure), with |u| <= limit throughout; otherwise the last line
says "goal missed" and the exit status is 1.
"""

from __future__ import annotations

import argparse

import numpy as np

from armstack.experiments import catalogue, cli
from armstack.experiments.report import add_task_arguments, finish_task, plot_runs, task_outputs, torque_ok
from armstack.experiments.tasks import load_arm_or_exit, perturbed_start, run_loop, trace_metrics
from armstack.systems import PlantScenario


HOLD_TOL = 1e-3  # rad: final joint error of a held pose


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "hold")
    parser.add_argument("--duration", type=cli.duration(), default=3.0,
                        help="simulated seconds per run")
    parser.add_argument("--pulse", type=cli.fraction(), default=0.3,
                        help="pulse size as a fraction (0..1) of the torque limits")
    # After t = 0: settling and overshoot are measured on the samples before the pulse.
    parser.add_argument("--pulse-start", type=cli.duration(), default=1.0, help="pulse start (s), > 0")
    parser.add_argument("--pulse-duration", type=cli.duration(), default=0.1, help="pulse length (s)")
    parser.add_argument("--payload", type=cli.positive_float(at_most=1e3), default=2.0,
                        help="unmodelled payload mass at the end effector (kg)")
    parser.add_argument("--omega", type=cli.positive_float(at_most=cli.MAX_RATE), default=30.0, help="PD bandwidth (rad/s)")
    # Per joint, M s^3 + Kd s^2 + Kp s + Ki is stable iff Ki M < Kp Kd (Routh-Hurwitz),
    # that is ki_ratio < 2 zeta, and gains_for_bandwidth uses zeta = 1.
    parser.add_argument("--ki-ratio", type=cli.finite_float(0, 2, max_inclusive=False), default=0.3,
                        help="PID: Ki = ki_ratio * omega * Kp, in [0, 2) (stable below 2)")
    parser.add_argument("--period", type=cli.step(), default=0.001, help="controller period (s)")
    args = parser.parse_args(argv)
    if not args.pulse_start + args.pulse_duration < args.duration:
        parser.error(f"--pulse-start + --pulse-duration: expected < --duration ({args.duration:g} s), "
                     f"got {args.pulse_start + args.pulse_duration:g} s")
    arm = load_arm_or_exit(parser, args.robot)
    outputs = task_outputs(parser, args, variant="pd")

    rng = np.random.default_rng(args.seed)
    q_goal = arm.reference_q.copy()
    x_ref = np.concatenate((q_goal, np.zeros(arm.nv)))
    x0 = perturbed_start(arm, q_goal, rng, 0.02)
    def pd():  # one block per diagram
        return catalogue.pid_block(arm, omega=args.omega, period=args.period)

    pid = catalogue.pid_block(arm, omega=args.omega, ki_ratio=args.ki_ratio, period=args.period, anti_windup="clamp")
    pulse = catalogue.torque_pulse(arm, args.pulse, start=args.pulse_start, duration=args.pulse_duration)
    pulsed = PlantScenario(disturbances=(pulse,))
    loaded = PlantScenario(payload=(args.payload, (0.0, 0.0, 0.0)))

    runs, results = {}, {}
    for label, block, scenario in [("PD + g(q), torque pulse", pd(), pulsed),
                                   (f"PD + g(q), {args.payload:g} kg payload", pd(), loaded),
                                   (f"PID + g(q), {args.payload:g} kg payload", pid, loaded)]:
        runs[label], _ = run_loop(arm, block, x0=x0, reference=x_ref, duration=args.duration, scenario=scenario,
                                  html=outputs.get("html") if scenario is pulsed else None,
                                  goal=arm.frame_position(q_goal))
    for label, tr in runs.items():
        m = trace_metrics(tr, arm)
        after = tr.t >= args.pulse_start + args.pulse_duration
        if "pulse" in label:
            # Settling and overshoot describe the return from the initial
            # perturbation (before the pulse); the pulse has its own figures.
            before = trace_metrics(_slice(tr, tr.t < args.pulse_start), arm)
            m["settling_time_s"], m["overshoot_percent"] = before["settling_time_s"], before["overshoot_percent"]
            e = np.abs(tr.x_ref[:, : arm.nq] - tr.x[:, : arm.nq])
            m["recovery_time_after_pulse_s"] = float(
                trace_metrics(_slice(tr, after), arm)["settling_time_s"] - (args.pulse_start + args.pulse_duration)
            )
            m["peak_deviation_during_pulse_rad"] = float(np.max(e[tr.t >= args.pulse_start]))
        results[label] = m

    summary = {
        "task": "hold",
        "robot": arm.name,
        "seed": args.seed,
        "controller_period_s": args.period,
        "gains": {"kp": pid.pid.kp, "ki": pid.pid.ki, "kd": pid.pid.kd},
        "pulse": {"start_s": pulse.start, "duration_s": pulse.duration, "tau_Nm": pulse.tau},
        "payload_kg": args.payload,
        "runs": results,
        "outputs": outputs,
    }
    title = f"{arm.name}: holding a pose (PD/PID block at {1 / args.period:g} Hz on the Drake plant)"
    lines = [f"{label:34s} steady-state error {m['steady_state_error_rad']:.2e} rad, "
             f"max |u|/limit {m['max_u_over_limit']:.2f}, saturated {100 * m['saturated_fraction']:.1f} %"
             for label, m in results.items()]
    pulse_run, _, pid_run = results.values()
    reached = (pulse_run["final_error_rad"] < HOLD_TOL and pid_run["final_error_rad"] < HOLD_TOL
               and all(torque_ok(m["max_u_over_limit"]) for m in results.values()))
    criterion = (f"pulse run and PID payload run end within {HOLD_TOL:g} rad of the pose, "
                 "|u| <= limit throughout")
    return finish_task(outputs, summary, reached=reached, criterion=criterion, lines=lines, plot=lambda path: plot_runs(
        path, runs, joint_names=arm.joint_names, title=title, positions="error",
        compare=[[k for k in runs if "payload" not in k], [k for k in runs if "payload" in k]]))


def _slice(trace, mask):
    from dataclasses import replace

    return replace(trace, t=trace.t[mask], x=trace.x[mask], u_cmd=trace.u_cmd[mask], u=trace.u[mask],
                   x_ref=trace.x_ref[mask])


if __name__ == "__main__":
    main()
