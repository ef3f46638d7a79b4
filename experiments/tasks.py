"""Shared pieces of the scripted arm tasks: loading an arm, building and
running one closed loop with an optional replay, and collecting its metrics.

A task that runs the same loop many times (a grid of starts, seeds) builds it
once and runs it with ``experiments.sweeps.run``.
"""

from __future__ import annotations

import numpy as np

from armstack import models
from armstack.errors import ArmstackError
from armstack.stack import metrics
from armstack.systems import PlantScenario, build_closed_loop, simulate


def run_loop(arm, controller, *, x0, duration: float, scenario: PlantScenario = PlantScenario(), reference=None,
             html=None, progress: bool = False, goal=None):
    """Build the loop (``build_closed_loop``), run it (recording a replay to
    ``html`` if given, with a goal marker at ``goal`` [3] m, the goal's
    end-effector position in the world) and return ``(trace, loop)``."""
    meshcat = None
    if html:
        from armstack.systems import add_goal_marker, camera_pose, frame_camera, make_meshcat

        meshcat = make_meshcat()
        frame_camera(meshcat, arm)
        if goal is not None:  # sized to the view: 3 % of the camera's distance
            p_WC, p_WT = camera_pose(arm)
            add_goal_marker(meshcat, goal, radius=0.03 * float(np.linalg.norm(p_WC - p_WT)))
    loop = build_closed_loop(arm, controller, scenario=scenario, reference=reference, meshcat=meshcat)
    trace = simulate(loop, x0=x0, duration=duration, html=html or None, progress=progress)
    return trace, loop


def link_tip(arm, q) -> np.ndarray:
    """[3] m: where the last link ends at ``q``, estimated as 2 c - o from its
    joint origin o and centre of mass c (a pendulum's ``link2`` frame sits at
    its joint, not at its tip): the goal marker of a swing-up."""
    p_WJ, p_WC = arm.body_origins_and_coms(np.asarray(q, dtype=float))
    return 2.0 * p_WC[-1] - p_WJ[-1]


def trace_metrics(trace, arm, *, band: float = 1e-3, q0=None) -> dict:
    """``stack.metrics.summary`` of a trace (joint positions vs reference)."""
    nq = arm.nq
    q_ref = trace.x_ref[:, :nq]
    return metrics.summary(trace.t, trace.x[:, :nq], q_ref, trace.u_cmd, trace.torque_limits, q0=q0, band=band)


def load_arm_or_exit(parser, name: str):
    """``models.load_arm``, turning a foreseeable mistake into a usage error."""
    try:
        return models.load_arm(name)
    except ArmstackError as exc:
        parser.error(str(exc))


def check_holding_torque(parser, arm, q_goal, *, option: str = "--torque-limit", goal: str = "the goal") -> None:
    """A usage error (exit 2, before anything is planned) unless the arm's
    torque limits can hold ``q_goal`` [nq]: the static holding torque
    u_g (``arm.equilibrium``) within the limits, as the stabiliser about the
    goal needs.  The message names the joint and the smallest limit that holds it."""
    _, u_g = arm.equilibrium(q_goal)
    limits = np.asarray(arm.torque_limits, dtype=float)
    over = np.abs(u_g) > limits
    if over.any():
        i = int(np.argmax(np.abs(u_g) / limits))
        names = arm.actuated_joints
        parser.error(f"{option} {limits[i]:g}: {goal} needs a static holding torque of {abs(u_g[i]):.4g} N·m at "
                     f"joint {names[i]!r}; expected a limit >= {abs(u_g[i]):.4g} N·m")


def perturbed_start(arm, q_goal, rng, scale: float) -> np.ndarray:
    """x0 = [q_goal + scale * N(0, 1), 0], seeded."""
    return np.concatenate((q_goal + scale * rng.standard_normal(arm.nq), np.zeros(arm.nv)))


def with_plan_reference(trace, xs, dt: float):
    """The trace with the plan as its reference: x_ref(t) interpolated
    linearly between the knots xs[k] at t = k dt, held at the last knot past
    the plan's end.  (Holding each knot for a whole sample instead would
    make a staircase whose steps, |v| dt, dominate any tracking error.)"""
    from dataclasses import replace

    xs = np.asarray(xs, dtype=float)
    knots = dt * np.arange(len(xs))
    x_ref = np.column_stack([np.interp(trace.t, knots, xs[:, j]) for j in range(xs.shape[1])])
    return replace(trace, x_ref=x_ref)


def time_to_goal(t, q, q_goal, band: float) -> float:
    """The first time (s) after which every joint stays within ``band`` of q_goal; nan if never."""
    inside = np.all(np.abs(q - q_goal) < band, axis=1)
    if not inside[-1]:
        return float("nan")
    outside = np.flatnonzero(~inside)
    return float(t[0] if not len(outside) else t[min(outside[-1] + 1, len(t) - 1)])
