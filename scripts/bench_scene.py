"""Benchmark the constrained MPC step among collision shapes: step time against the pairs watched.

Each arm reaches across a scene on its discrete model (dt 0.02 s) in closed
loop, from its start posture (seeded: +- 0.01 rad on every joint) to its goal
posture at rest, N = ``--horizon`` (default 20), Q = diag(100 on q, 1 on v),
R = 0.01 I, torque bounds, and ``stack.clearance.Clearance(scene, margin
0.02 m, self_collision=True, activation 0.1 m, hard)`` (scripts/shelf.py's
settings):

* Panda: the shipped "shelf" scene (``models.scene_files``), ``SHELF_START_Q``
  -> ``SHELF_GOAL_Q`` (the straight joint path cuts into the upper board),
  tracking scripts/shelf.py's guide (minimum-jerk joint segments at 2 rad/s
  peak through the approach posture 0.05 m back from the goal; ``--no-guide``
  regulates straight to the goal, which stalls against the upper board:
  docs/shelf.md);
* UR5: a table and a post (a cylinder, r = 4 cm) built here about its own
  path: the shoulder pan swung from -0.6 to +0.6 rad about the reference
  posture, the post standing 3 cm beyond the hand's mid-path position (so the
  straight path drives the wrist through it), the table 20 cm below the hand.

Four loops of an arm run in lockstep (one step of each in turn, so their times
are paired sample by sample): the LTV-QP MPC about the previous plan
(``stack.MPC``, backend ``--backend``, default "auto"; the backend that ran is
reported) and ``stack.NonlinearMPC`` (1 iLQR iteration a step, the same
``ConstraintSet``, augmented Lagrangian), each with the links' exact convex hulls
(``approximation="hull"``) and with the sphere fit ("spheres").  Per loop, over
the steps after the first (``first_step_ms`` apart: it builds the first plan):

  step_ms         the whole ``control`` call (median, p99);
  distance_ms     the time inside ``models.collision.CollisionModel.distances_along``
                  during the step (the bounds, the exact queries and their
                  Jacobians), by a timing wrapper installed on the class for the
                  benchmark only; ``rest_ms`` the step less it (the QP, the
                  dynamics' linearisation); ``distance_share`` its sum over the step times' sum;
  queries, knots, pair_knots, pairs_measured   per step (medians): the calls,
                  the postures queried, the (posture, pair) distances measured
                  exactly (within the activation distance), the distinct pairs among them;
  active_pairs    ``MPCInfo.active_pairs`` (LTV-QP; median and max);
  n_pairs         the pairs of the clearance (all rows, screened or not);

with fallbacks, the final joint error and the smallest clearance along the
executed run.  ``ratios``: nmpc / ltv of the step medians, per approximation.
The loops of an arm start alike but need not end alike (one that stops
against an obstacle keeps its pairs active, one at its goal has none): read
the times with ``active_pairs``, ``pairs_measured`` and ``final_error_rad``.
``sweep`` (skipped with ``--no-sweep``): the LTV-QP step alone (``--sweep-steps``
steps, all variants in one lockstep) against the number of pairs, over
self-collision off / on and the scene's first obstacle, its first half and all of it.

Targets (Panda, shelf, self-collision, N = 20): LTV-QP step median <= 3 ms with
hulls, <= 1.5 ms with spheres; nonlinear MPC step <= 2 x the LTV-QP step.
Wall-clock times on shared cores: ``load`` records the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from armstack import models
from armstack.experiments import cli
from armstack.experiments.report import print_verdict, verdict
from armstack.models.collision import CollisionModel
from armstack.models.scene import Box, Cylinder, Scene
from armstack.models.scene_files import SHELF_GOAL_Q, SHELF_START_Q, load_scene
from armstack.stack import MPC, Clearance, ConstraintSet, NonlinearMPC

sys.path.insert(0, str(Path(__file__).resolve().parent))
import shelf as _shelf  # noqa: E402  (the shelf task's guide)

DT, Q_POSITION, Q_VELOCITY, R_WEIGHT = 0.02, 100.0, 1.0, 0.01
MARGIN, ACTIVATION = 0.02, 0.1  # (m) as scripts/shelf.py
APPROACH, GUIDE_SPEED = 0.05, 2.0  # (m, rad/s) scripts/shelf.py's guide (it cuts into the upper board)
APPROXIMATIONS = ("hull", "spheres")
KINDS = ("ltv", "nmpc")
BACKENDS = ("osqp", "dense", "auto")
#: The issue's targets: Panda, shelf, self-collision, N = 20.
TARGETS = {"ltv step median, hull (ms)": 3.0, "ltv step median, spheres (ms)": 1.5, "nmpc/ltv": 2.0}
TARGET_ROBOT = "panda"


class Task(NamedTuple):
    """A scene, the postures (rad) [nq] of one arm's reach across it and the
    reference it tracks ((xs [M+1, nx], us [M, nu]), or None: regulation)."""

    scene_name: str
    scene: Scene
    q_start: np.ndarray
    q_goal: np.ndarray
    reference: tuple | None = None


def shelf_task(arm, guided: bool = True) -> Task:
    q0, q_goal = np.array(SHELF_START_Q), np.array(SHELF_GOAL_Q)
    q_approach = _shelf.approach_posture(arm, q_goal, APPROACH) if guided else None
    reference = None if q_approach is None else _shelf.guide(arm, np.array([q0, q_approach, q_goal]), DT,
                                                             GUIDE_SPEED)
    return Task("shelf", load_scene("shelf"), q0, q_goal, reference)


def post_task(arm, guided: bool = True) -> Task:
    """A table and a post about the arm's own shoulder-pan swing (module docstring);
    no guide whatever ``guided`` (the regulated arm goes round the post)."""
    q_start, q_goal = arm.reference_q.copy(), arm.reference_q.copy()
    q_start[0] -= 0.6
    q_goal[0] += 0.6
    p_mid = arm.frame_position(0.5 * (q_start + q_goal))
    path_z = min(arm.frame_position(q_start + s * (q_goal - q_start))[2] for s in np.linspace(0, 1, 21))
    radial = p_mid[:2] / np.linalg.norm(p_mid[:2])
    top = path_z - 0.2  # the table's top (m)
    post = Cylinder(radius=0.04, length=0.5, position=(*(p_mid[:2] + 0.03 * radial), top + 0.25), name="post")
    table = Box(size=(0.5, 1.0, 0.04), position=(*(0.9 * p_mid[:2]), top - 0.02), name="table_top")
    return Task("post (built)", Scene((table, post), name="ur5_post"), q_start, q_goal)


TASKS = {"panda": shelf_task, "ur5": post_task}


class DistanceClock:
    """While installed (``with``): the time in, and the pairs measured by, every
    ``CollisionModel.distances_along`` call since ``reset`` (a wrapper on the
    class, the original put back on exit)."""

    def __enter__(self):
        original = CollisionModel.distances_along
        self.original = original
        clock = self

        def timed(model, qs, **kwargs):
            t0 = time.perf_counter()
            out = original(model, qs, **kwargs)
            clock.seconds += time.perf_counter() - t0
            clock.queries += 1
            clock.knots += len(out[0])
            clock.pair_knots += int(np.count_nonzero(out[2]))
            clock.pairs.update((id(model), int(i)) for i in np.flatnonzero(out[2].any(axis=0)))
            return out

        CollisionModel.distances_along = timed
        self.reset()
        return self

    def __exit__(self, *exc):
        CollisionModel.distances_along = self.original

    def reset(self):
        self.seconds, self.queries, self.knots, self.pair_knots, self.pairs = 0.0, 0, 0, 0, set()

    def reading(self) -> tuple:
        """(seconds, queries, knots, pair_knots, distinct pairs) since ``reset``."""
        return self.seconds, self.queries, self.knots, self.pair_knots, len(self.pairs)


def clearance_set(arm, scene, approximation: str, self_collision: bool = True) -> ConstraintSet:
    return ConstraintSet(arm, [Clearance(scene, margin=MARGIN, self_collision=self_collision, activation=ACTIVATION,
                                         approximation=approximation)])


def controller(arm, kind: str, N: int, task: Task, cs, backend: str):
    dyn = arm.discretize(DT)
    x_g, u_g = arm.equilibrium(task.q_goal)
    Q = np.diag(np.r_[Q_POSITION * np.ones(arm.nq), Q_VELOCITY * np.ones(arm.nv)])
    R = R_WEIGHT * np.eye(arm.nu)
    if kind == "nmpc":
        return NonlinearMPC(dyn, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, iterations=1, constraints=cs)
    return MPC(dyn, N=N, Q=Q, R=R, x_goal=x_g, u_goal=u_g, mode="ltv", linearize_about="previous",
               backend=backend, constraints=cs)


class SceneLoop:
    """One closed loop of a cell from the seeded start, a step at a time, read by ``clock``."""

    def __init__(self, arm, kind, N, task, cs, backend, seed):
        self.kind, self.cs, self.nq, self.N, self.reference = kind, cs, arm.nq, N, task.reference
        self.ctrl = controller(arm, kind, N, task, cs, backend)
        rng = np.random.default_rng(seed)
        self.x = np.r_[task.q_start + 0.01 * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
        self.cols = {k: [] for k in ("wall", "distance", "queries", "knots", "pair_knots", "pairs_measured",
                                     "active_pairs")}
        self.fallbacks, self.statuses, self.clearance = 0, {}, np.inf

    def window(self) -> tuple:
        """The step's (xs_ref [N+1, nx], us_ref [N, nu]) of the reference, held at its end
        (as ``systems.MPCController``), or () to regulate."""
        if self.reference is None:
            return ()
        xs, us = self.reference
        k, M = len(self.cols["wall"]), len(us)
        return xs[np.minimum(np.arange(k, k + self.N + 1), M)], us[np.minimum(np.arange(k, k + self.N), M - 1)]

    def step(self, clock: DistanceClock):
        window = self.window()
        clock.reset()
        t0 = time.perf_counter()
        u, info = self.ctrl.control(self.x, *window)
        wall = time.perf_counter() - t0
        seconds, queries, knots, pair_knots, pairs = clock.reading()
        for k, v in zip(self.cols, (wall, seconds, queries, knots, pair_knots, pairs,
                                    getattr(info, "active_pairs", 0))):
            self.cols[k].append(v)
        self.fallbacks += info.fallback
        self.statuses[info.status] = self.statuses.get(info.status, 0) + 1
        self.x = self.ctrl.dyn.step(self.x, u)
        self.clearance = min(self.clearance, float(self.cs.clearance(self.x[None])[0]))

    def backend(self) -> str:
        return getattr(self.ctrl, "backend", "ilqr")

    def error(self) -> float:
        return float(np.max(np.abs(self.x - self.ctrl.x_goal)[: self.nq]))


def lockstep(loops, steps: int, clock: DistanceClock):
    """Each step every loop once, the order rotated step by step."""
    for i in range(steps):
        for j in range(len(loops)):
            loops[(i + j) % len(loops)].step(clock)


def _stats(a) -> dict:
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def summary(loops, n_pairs: int) -> dict:
    """The record of one cell over its loops (one a repeat; module docstring)."""
    cat = {k: np.concatenate([np.asarray(lp.cols[k][1:], dtype=float) for lp in loops]) for k in loops[0].cols}
    wall, dist = 1e3 * cat["wall"], 1e3 * cat["distance"]
    out = {"backend": loops[0].backend(), "n_pairs": n_pairs, "steps": len(loops[0].cols["wall"]),
           "repeats": len(loops), "step_ms": _stats(wall),
           "first_step_ms": [1e3 * lp.cols["wall"][0] for lp in loops],
           "distance_ms": _stats(dist), "rest_ms": _stats(wall - dist),
           "distance_share": float(dist.sum() / wall.sum()),
           **{f"{k}_median": float(np.median(cat[k]))
              for k in ("queries", "knots", "pair_knots", "pairs_measured")},
           "fallbacks": int(sum(lp.fallbacks for lp in loops)),
           "statuses": {s: sum(lp.statuses.get(s, 0) for lp in loops) for s in loops[0].statuses},
           "final_error_rad": max(lp.error() for lp in loops),
           "min_clearance_m": min(lp.clearance for lp in loops)}
    if loops[0].kind == "ltv":
        active = cat["active_pairs"]
        out["active_pairs"] = {"median": float(np.median(active)), "max": int(active.max())}
    return out


def bench_arm(arm, task, N, steps, seed, repeats, backend, clock) -> dict:
    """The four lockstep loops of one arm (``repeats`` fresh runs) and their ratios."""
    sets = {a: clearance_set(arm, task.scene, a) for a in APPROXIMATIONS}
    cells = [(k, a) for k in KINDS for a in APPROXIMATIONS]
    runs = {c: [] for c in cells}
    for rep in range(repeats):
        loops = [SceneLoop(arm, k, N, task, sets[a], backend, seed + rep) for k, a in cells]
        lockstep(loops, steps, clock)
        for c, lp in zip(cells, loops):
            runs[c].append(lp)
    out = {"robot": arm.name, "scene": task.scene_name, "obstacles": [o.name for o in task.scene.obstacles],
           "q_start": task.q_start.tolist(), "q_goal": task.q_goal.tolist(), "guided": task.reference is not None,
           "n_pairs": {a: sets[a].m for a in APPROXIMATIONS},
           "runs": {f"{k}/{a}": summary(runs[(k, a)], sets[a].m) for k, a in cells}}
    med = {name: r["step_ms"]["median"] for name, r in out["runs"].items()}
    out["ratios"] = {f"nmpc/ltv ({a})": med[f"nmpc/{a}"] / med[f"ltv/{a}"] for a in APPROXIMATIONS}
    return out


def variants(scene) -> list[tuple[str, Scene | None, bool]]:
    """(label, scene or None, self_collision) of the sweep: self-collision off / on
    and the scene's first obstacle, its first half and all of it."""
    obs = tuple(scene.obstacles)
    subsets = {"no scene": ()}
    for n in sorted({1, max(1, len(obs) // 2), len(obs)}):
        subsets["all obstacles" if n == len(obs) else f"{n} obstacle{'s' * (n > 1)}"] = obs[:n]
    out = []
    for name, sub in subsets.items():
        for own in (False, True):
            if sub or own:
                label = f"{name}{', self' if own else ''}"
                out.append((label, Scene(sub, name=f"{scene.name} {name}") if sub else None, own))
    return out


def sweep(arm, task, N, steps, seed, backend, clock) -> list[dict]:
    """The LTV-QP step of every variant and approximation, in one lockstep, by n_pairs."""
    cells = [(label, a, clearance_set(arm, sc, a, own)) for label, sc, own in variants(task.scene)
             for a in APPROXIMATIONS]
    loops = [SceneLoop(arm, "ltv", N, task, cs, backend, seed) for _, _, cs in cells]
    lockstep(loops, steps, clock)
    rows = []
    for (label, a, cs), lp in zip(cells, loops):
        r = summary([lp], cs.m)
        rows.append({"variant": label, "approximation": a, "n_pairs": cs.m, "step_ms": r["step_ms"],
                     **{k: r[k] for k in ("distance_ms", "rest_ms", "distance_share", "pairs_measured_median",
                                          "pair_knots_median")},
                     "active_pairs": r["active_pairs"], "fallbacks": r["fallbacks"]})
    return sorted(rows, key=lambda r: (r["approximation"], r["n_pairs"]))


def bench_scene(arms, *, N=20, steps=200, seed=0, repeats=3, backend="auto", sweep_steps=50, guided=True,
                progress=True) -> dict:
    """The ``scene`` section (module docstring) for the arms with a task (``TASKS``)."""
    out = {"horizon": N, "dt": DT, "steps": steps, "repeats": repeats, "backend_requested": backend,
           "weights": {"q": Q_POSITION, "v": Q_VELOCITY, "R": R_WEIGHT}, "margin_m": MARGIN, "activation_m": ACTIVATION,
           "self_collision": True,
           "robots": {}}
    with DistanceClock() as clock:
        for arm in arms:
            if arm.name not in TASKS:
                continue
            t0 = time.perf_counter()
            task = TASKS[arm.name](arm, guided)
            r = bench_arm(arm, task, N, steps, seed, repeats, backend, clock)
            if sweep_steps:
                r["sweep"] = sweep(arm, task, N, sweep_steps, seed, backend, clock)
            out["robots"][arm.name] = r
            if progress:
                print(f"{arm.name} N={N} scene {r['scene']}: "
                      + ", ".join(f"{k} {v['step_ms']['median']:.2f} ms ({v['distance_share']:.0%} distances)"
                                  for k, v in r["runs"].items())
                      + f" ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    out["targets"] = dict(TARGETS)
    out["verdict"] = scene_verdict(out)
    return out


def scene_verdict(section: dict) -> dict:
    """The targets on the Panda's shelf runs (none without them)."""
    r = section["robots"].get(TARGET_ROBOT)
    if r is None:
        return verdict([], note=f"the scene targets are on {TARGET_ROBOT!r}, which did not run")
    runs, where = r["runs"], f"{TARGET_ROBOT} {r['scene']} N={section['horizon']}"
    checks = [(f"scene {where}: {name}", runs[f"ltv/{a}"]["step_ms"]["median"], TARGETS[name])
              for a, name in zip(APPROXIMATIONS, list(TARGETS)[:2])]
    checks += [(f"scene {where}: {name}", v, TARGETS["nmpc/ltv"]) for name, v in r["ratios"].items()]
    N = section["horizon"]
    note = "the issue's targets (N = 20)" + ("" if N == 20 else f"; this run has N = {N}")
    return verdict(checks, note=note)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", nargs="+", choices=sorted(TASKS), default=["ur5", "panda"])
    parser.add_argument("--horizon", type=cli.count(1, 1000), default=20, help="MPC horizon (steps)")
    parser.add_argument("--steps", type=cli.count(2, 100000), default=200, help="closed-loop steps per run")
    parser.add_argument("--sweep-steps", type=cli.count(2, 100000), default=50, help="steps of each sweep run")
    parser.add_argument("--no-sweep", action="store_true", help="skip the sweep over the number of pairs")
    parser.add_argument("--repeats", type=cli.count(1, cli.MAX_REPEATS), default=3, help="fresh runs per cell")
    parser.add_argument("--backend", choices=BACKENDS, default="auto", help="the LTV-QP MPC's backend")
    parser.add_argument("--no-guide", action="store_true", help="the Panda regulates straight to the shelf goal")
    parser.add_argument("--seed", type=cli.seed, default=0)
    args = parser.parse_args(argv)
    arms = [models.load_arm(name) for name in args.robots]
    load_before = os.getloadavg()
    report = bench_scene(arms, N=args.horizon, steps=args.steps, seed=args.seed, repeats=args.repeats,
                         backend=args.backend, sweep_steps=0 if args.no_sweep else args.sweep_steps,
                         guided=not args.no_guide)
    report = {"benchmark": "mpc scene", "load": {"before": list(load_before), "after": list(os.getloadavg())},
              "cpus": os.cpu_count(), **report}
    print_verdict(report["verdict"], "bench_scene")
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
