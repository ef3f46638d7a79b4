"""Sweeps: one built closed loop, many runs, each in a fresh Context.

A sweep (a region-of-attraction grid, a Monte-Carlo campaign, a study of
gains) runs the same closed loop from many initial states and noise seeds.
The Drake idiom is to build the Diagram once and give every run its own
Context: ``run(loop, x0=..., duration=..., noise_seed=...)`` makes a new
default Context of ``loop.diagram``, seeds the sensor-noise and dropout
streams in it (``systems.faults``: the seed is a Context parameter), and
simulates from x0 in it.  Every armstack block keeps its per-run memory
(integrators, hand-over flags, seeds) in the Context, so a run of a reused
loop equals, number for number, the same run of a freshly built one.

Why not build a new loop per run: pydrake 1.51 never frees a Diagram that
holds a Python ``LeafSystem`` (every armstack block is one; a bare subclass
with no ports leaks as well), so each discarded loop stays in memory for the
life of the process -- about 0.6 MiB per build for the double pendulum (0.85
MiB with fault blocks) and 1.1 MiB for the UR5.  Drake issues #22515, #23161 and #23930; fixed upstream
after that release.  A reused loop stays flat: 100 runs grow the process by
well under 5 MiB (``tests/experiments/test_sweeps.py`` checks both this and
that the leak is still there, so that the day pydrake frees such diagrams is
noticed).

So: build each (arm, controller, scenario) loop once, and keep it
(``functools.cache`` on the function that builds it; dropping it would not
give the memory back).  The number of loops a process builds is then the
number of distinct loops of the sweep, not the number of runs.  Campaigns
that spread runs over worker processes (``experiments.campaign``) do the
same in each worker, and the embedded cluster's workers exit with the
campaign.
"""

from __future__ import annotations

from armstack.systems import ClosedLoop, MeasurementNoise, SampleAndHold, Trace, simulate

__all__ = ["new_context", "run"]


def new_context(loop: ClosedLoop, *, noise_seed: int | None = None):
    """A fresh default Context of ``loop.diagram``.

    Args:
        loop: a built closed loop.
        noise_seed: seed of its measurement-noise and sensor-dropout streams
            in this Context (None: the seed of the scenario it was built with).
    """
    context = loop.diagram.CreateDefaultContext()
    if noise_seed is not None:
        for system in loop.diagram.GetSystems():
            if isinstance(system, (MeasurementNoise, SampleAndHold)):
                system.set_seed(system.GetMyMutableContextFromRoot(context), noise_seed)
    return context


def run(loop: ClosedLoop, *, x0, duration: float, noise_seed: int | None = None, html=None,
        progress: bool = False) -> Trace:
    """One run of a built loop, in a fresh Context (``systems.diagram.simulate``).

    Args:
        loop: the loop (``systems.diagram.build_closed_loop``), built once for
            all the runs of a sweep.
        x0: [nx] initial plant state [q, v].
        duration: simulated time (s).
        noise_seed: this run's seed of the noise and dropout streams (None:
            the scenario's own).
        html: write a Meshcat replay here (a loop built with ``meshcat``).
        progress: show a progress bar over simulated time.

    Returns:
        the run's ``Trace``.  Raises what ``simulate`` raises.
    """
    context = new_context(loop, noise_seed=noise_seed)
    return simulate(loop, x0=x0, duration=duration, html=html, progress=progress, context=context)
