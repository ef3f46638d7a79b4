"""Monte-Carlo robustness runs: one closed loop per (task, controller, fault
level) cell, run once per seed.

A run is a pure function of its description (``campaign_specs``): the same
result wherever it runs, a Dask worker or this process.  Each run's spec maps
to a ``PlantScenario`` (``scenario_at``); the runs of a cell share everything
but their seed and start, so the cell's loop is built once per process
(``cell_loop``) and each run gets a fresh Context with its own noise seed
(``experiments.sweeps``: pydrake 1.51 never frees a discarded loop, so a loop
per run would grow the process by about 1 MiB a run).  ``run_campaign`` runs
the cells on a Dask cluster, one task per cell (or per ``batch`` runs of
it), or serially; the results come back in spec order.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from armstack import models
from armstack.experiments import catalogue
from armstack.experiments.sweeps import run
from armstack.errors import SchedulerError, SimulationError, UnknownNameError
from armstack.systems import PlantScenario, build_closed_loop
from armstack.models.progress import progress_bar

CONTROLLERS = ("PD", "LQR", "iLQR+TVLQR", "MPC")
TASKS = {"hold": "ur5", "balance": "double_pendulum"}
#: The catalogue's tuning of each task.
TUNINGS = {"hold": catalogue.ARM_HOLD, "balance": catalogue.PENDULUM}
LOG_PERIOD = 0.005  # s


def scenario_at(level: float, arm, seed: int) -> PlantScenario:
    """The plant scenario of fault level 0 (none) .. 1 (severe): noise 1e-3 rad /
    1e-2 rad/s, 20 % dropout, 2 samples of delay, 2 N·m·s/rad friction (0.02
    on the pendulum), a payload of 2 kg (arms) and a torque pulse of 30 % of
    the limits, all scaled by level; noise and dropout streams seeded by ``seed``."""
    nq = arm.nq
    std = level * np.r_[1e-3 * np.ones(nq), 1e-2 * np.ones(arm.nv)]
    pulse = catalogue.torque_pulse(arm, level * 0.3)
    payload = (2.0 * level, (0.0, 0.0, 0.0)) if level > 0 and arm.name != "double_pendulum" else None
    return PlantScenario(noise_std=tuple(std), noise_seed=seed, dropout_probability=0.2 * level,
                         delay_steps=int(round(2 * level)),
                         friction=(0.02 if arm.name == "double_pendulum" else 2.0) * level,
                         payload=payload, disturbances=(pulse,) if level > 0 else ())


def _check(task: str, controller: str) -> None:
    if task not in TASKS:
        raise UnknownNameError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    if controller not in CONTROLLERS:
        raise UnknownNameError(f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}")


@cache
def task_arm(task: str):
    """The arm of ``task`` (the pendulum with 0.3 N·m limits), loaded once per process."""
    return models.load_arm(TASKS[task], torque_limits=[0.3, 0.3] if task == "balance" else None)


def task_goal(task: str) -> np.ndarray:
    """[nx] the state ``task`` holds: upright for the pendulum, the arm's reference posture."""
    arm = task_arm(task)
    q_goal = np.zeros(2) if task == "balance" else arm.reference_q
    return np.r_[q_goal, np.zeros(arm.nv)]


@cache
def cell_loop(task: str, controller: str, level: float):
    """The closed loop of a campaign cell, built once per process and kept
    (a discarded loop would not be freed).  Its noise seed is set per run."""
    _check(task, controller)
    arm = task_arm(task)
    block, reference = catalogue.blocks_for(arm, task_goal(task), TUNINGS[task], names=(controller,))[controller]
    return build_closed_loop(arm, block, scenario=scenario_at(level, arm, seed=0), reference=reference,
                             log_period=LOG_PERIOD)


def _cell(spec: dict) -> tuple:
    return spec["task"], spec["controller"], float(spec["level"])


def run_one(spec: dict) -> dict:
    """One run.  ``spec``: task, controller, level, seed, duration.

    Returns a dict of plain floats/bools: success, worst and final error,
    torque-limit violations at the plant, blow-up message (if any).
    """
    task, name, level = _cell(spec)
    seed = int(spec["seed"])
    _check(task, name)
    arm, x_goal = task_arm(task), task_goal(task)
    q_goal = x_goal[: arm.nq]
    rng = np.random.default_rng([seed, 1])
    x0 = x_goal + np.r_[(0.1 if task == "balance" else 0.05) * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
    loop = cell_loop(task, name, level)
    out = dict(spec)
    try:
        trace = run(loop, x0=x0, duration=float(spec.get("duration", 2.0)), noise_seed=seed)
    except SimulationError as exc:
        out.update(success=False, blew_up=str(exc)[:200], worst_error_rad=float("inf"), final_error_rad=float("inf"),
                   plant_torque_violations=0, commanded_torque_violations=0)
        return out
    err = np.abs(trace.x[:, : arm.nq] - q_goal)
    final = float(np.max(err[-1]))
    tol = 0.05
    out.update(
        success=bool(final < tol and np.max(np.abs(trace.x[-1, arm.nq :])) < 0.1),
        blew_up="",
        worst_error_rad=float(np.max(err)),
        final_error_rad=final,
        plant_torque_violations=int(np.sum(np.abs(trace.u) > arm.torque_limits * (1 + 1e-9))),
        commanded_torque_violations=int(np.sum(np.abs(trace.u_cmd) > arm.torque_limits * (1 + 1e-9))),
    )
    return out


def run_batch(specs) -> list[dict]:
    """``run_one`` of each spec, in order, in this process (one Dask task)."""
    return [run_one(s) for s in specs]


def campaign_specs(tasks, controllers, levels, runs_per_level: int, seed: int, duration: float) -> list[dict]:
    """Every run of a campaign, each with its own seed (derived from ``seed``)."""
    specs = []
    for task in tasks:
        for name in controllers:
            for level in levels:
                for r in range(runs_per_level):
                    specs.append({"task": task, "controller": name, "level": float(level),
                                  "seed": int(seed * 1_000_003 + len(specs)), "duration": float(duration)})
    return specs


def batches(specs, batch: int | None = None) -> list[list[int]]:
    """The indices of ``specs`` grouped by cell (first appearance order), in
    chunks of at most ``batch`` runs (None: a whole cell per chunk)."""
    cells: dict = {}
    for i, spec in enumerate(specs):
        cells.setdefault(_cell(spec), []).append(i)
    size = batch or max((len(v) for v in cells.values()), default=1)
    return [idx[k : k + size] for idx in cells.values() for k in range(0, len(idx), size)]


def connect(scheduler: str, *, timeout: float = 5.0):
    """A Dask ``distributed.Client`` of the scheduler at ``scheduler``.

    Args:
        scheduler: its address, e.g. ``"tcp://10.0.0.5:8786"``.
        timeout: seconds to wait for it to answer.

    Raises:
        SchedulerError: the address is malformed, or nothing answers there
            within ``timeout`` (a closed port is retried until then).
    """
    from distributed import Client

    try:
        return Client(scheduler, timeout=timeout)
    except ValueError as exc:  # Dask's own address parsing: no port, unknown scheme
        raise SchedulerError(f"Dask scheduler {scheduler!r}: not a scheduler address ({exc})") from None
    except (OSError, TimeoutError) as exc:  # refused connections are retried until the timeout
        raise SchedulerError(f"Dask scheduler {scheduler!r}: no answer within {timeout:g} s ({exc})") from None


def run_campaign(specs, *, scheduler: str | None = None, workers: int = 2, serial: bool = False,
                 progress: bool = True, timeout: float = 5.0, batch: int | None = None) -> list[dict]:
    """Results of ``run_one`` for every spec, in spec order.

    Args:
        specs: run descriptions (``campaign_specs``).
        scheduler: address of a running Dask scheduler; None starts a local
            cluster of ``workers`` processes on 127.0.0.1 (they exit, and
            give back the memory of their loops, when the campaign ends).
        workers: local cluster worker processes.
        serial: run in this process, without Dask.
        progress: show a progress bar (over runs).
        timeout: seconds to wait for ``scheduler`` to answer.
        batch: runs per Dask task (None: one task per cell); each task builds
            its cell's loop at most once per worker process.

    Raises:
        SchedulerError: ``scheduler`` cannot be reached (see ``connect``).
    """
    specs = list(specs)
    groups = batches(specs, batch)
    results = [None] * len(specs)
    # A bar on a terminal; off one (piped, logged) a plain line every 5 s on stderr.
    bar = progress_bar(len(specs), "runs", enabled=progress)
    if serial:
        for idx in groups:
            for i, r in zip(idx, run_batch([specs[i] for i in idx])):
                results[i] = r
            bar.update(len(idx))
        bar.close()
        return results
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=40)
        client = Client(cluster)
    else:
        client = connect(scheduler, timeout=timeout)
    try:
        futures = [client.submit(run_batch, [specs[i] for i in idx], pure=False) for idx in groups]
        index = {f.key: idx for f, idx in zip(futures, groups)}
        for fut in as_completed(futures):
            idx = index[fut.key]
            for i, r in zip(idx, fut.result()):
                results[i] = r
            bar.update(len(idx))
        return results
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
