"""Shared pieces of the scripted arm tasks: loading an arm, building and
running one closed loop with an optional replay, and collecting its metrics.

A task that runs the same loop many times (a grid of starts, seeds) builds it
once and runs it with ``experiments.sweeps.run``.
"""

from __future__ import annotations

import numpy as np

from armstack import models
from armstack.stack import metrics
from armstack.systems.diagram import build_closed_loop, simulate
from armstack.systems.scenario import PlantScenario


def run_loop(arm, controller, *, x0, duration: float, scenario: PlantScenario = PlantScenario(), reference=None,
             html=None, progress: bool = False):
    """Build the loop (``build_closed_loop``), run it (recording a replay to
    ``html`` if given) and return ``(trace, loop)``."""
    meshcat = None
    if html:
        from armstack.systems.replay import frame_camera, make_meshcat

        meshcat = make_meshcat()
        frame_camera(meshcat, arm)
    loop = build_closed_loop(arm, controller, scenario=scenario, reference=reference, meshcat=meshcat)
    trace = simulate(loop, x0=x0, duration=duration, html=html or None, progress=progress)
    return trace, loop


def trace_metrics(trace, arm, *, band: float = 1e-3, q0=None) -> dict:
    """``stack.metrics.summary`` of a trace (joint positions vs reference)."""
    nq = arm.nq
    q_ref = trace.x_ref[:, :nq]
    return metrics.summary(trace.t, trace.x[:, :nq], q_ref, trace.u_cmd, trace.torque_limits, q0=q0, band=band)


def load_arm_or_exit(parser, name: str):
    """``models.load_arm``, turning a foreseeable mistake into a usage error."""
    try:
        return models.load_arm(name)
    except models.ArmstackError as exc:
        parser.error(str(exc))


def perturbed_start(arm, q_goal, rng, scale: float) -> np.ndarray:
    """x0 = [q_goal + scale * N(0, 1), 0], seeded."""
    return np.concatenate((q_goal + scale * rng.standard_normal(arm.nq), np.zeros(arm.nv)))


def with_plan_reference(trace, xs, dt: float):
    """The trace with the plan as its reference: x_ref(t) = xs[k(t)],
    k = floor(t / dt), held at the last knot past the plan's end."""
    from dataclasses import replace

    k = np.minimum(np.floor(trace.t / dt + 1e-9).astype(int), len(xs) - 1)
    return replace(trace, x_ref=np.asarray(xs)[k])
