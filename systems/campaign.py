"""Monte-Carlo robustness runs: one closed loop per (task, controller, fault
level, seed), a pure function of its description so that it gives the same
result wherever it runs (a Dask worker or this process); each run's spec maps
to a ``PlantScenario`` (``scenario_at``); ``run_campaign`` runs them all, on a
Dask cluster or serially."""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from armstack import models
from armstack.models.errors import SchedulerError, SimulationError
from armstack.stack.lqr import Stabiliser, tvlqr
from armstack.stack.mpc import MPC
from armstack.stack.pid import PID, gains_for_bandwidth
from armstack.systems.controllers import LQRController, MPCController, PIDController, TrackingController
from armstack.systems.diagram import build_closed_loop, simulate
from armstack.systems.scenario import PlantScenario, TorquePulse

CONTROLLERS = ("PD", "LQR", "iLQR+TVLQR", "MPC")
TASKS = {"hold": "ur5", "balance": "double_pendulum"}


def scenario_at(level: float, arm, seed: int) -> PlantScenario:
    """The plant scenario of fault level 0 (none) .. 1 (severe): noise 1e-3 rad /
    1e-2 rad/s, 20 % dropout, 2 samples of delay, 2 N·m·s/rad friction (0.02
    on the pendulum), a payload of 2 kg (arms) and a torque pulse of 30 % of
    the limits, all scaled by level; noise and dropout streams seeded by ``seed``."""
    nq = arm.nq
    std = level * np.r_[1e-3 * np.ones(nq), 1e-2 * np.ones(arm.nv)]
    signs = np.where(np.arange(arm.nv) % 2 == 0, 1.0, -1.0)
    pulse = TorquePulse(0.5, 0.1, tuple(level * 0.3 * arm.torque_limits * signs))
    payload = (2.0 * level, (0.0, 0.0, 0.0)) if level > 0 and arm.name != "double_pendulum" else None
    return PlantScenario(noise_std=tuple(std), noise_seed=seed, dropout_probability=0.2 * level,
                         delay_steps=int(round(2 * level)),
                         friction=(0.02 if arm.name == "double_pendulum" else 2.0) * level,
                         payload=payload, disturbances=(pulse,) if level > 0 else ())


def _controller(name: str, arm, x_goal):
    """The block ``name`` holding x_goal, and the reference it needs (or None)."""
    x_g, u_g = arm.equilibrium(x_goal[: arm.nq])
    if arm.name == "double_pendulum":
        Q, R, dt = np.diag([10.0, 10.0, 1.0, 1.0]), 0.1 * np.eye(2), 0.01
        omega = 15.0
    else:
        Q, R, dt = np.diag(np.r_[1e4 * np.ones(arm.nq), 10.0 * np.ones(arm.nv)]), 1e-2 * np.eye(arm.nu), 0.001
        omega = 30.0
    if name == "PD":
        kp, _, kd = gains_for_bandwidth(arm, x_g[: arm.nq], omega=omega)
        return PIDController(PID.for_arm(arm, 0.001, kp=kp, kd=kd)), x_g
    if name == "LQR":
        return LQRController(Stabiliser(arm.discretize(dt), x_g, u_g, Q, R)), None
    if name == "MPC":
        return MPCController(MPC(arm.discretize(0.01), N=20, Q=Q, R=R, x_goal=x_g, u_goal=u_g)), None
    if name == "iLQR+TVLQR":
        N, dyn = 300, arm.discretize(0.01)
        policy = tvlqr(dyn, np.tile(x_g, (N + 1, 1)), np.tile(u_g, (N, 1)), Q * dyn.dt, R * dyn.dt, 10 * Q)
        return TrackingController(policy, period=dt), None
    raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}")


def run_one(spec: dict) -> dict:
    """One run.  ``spec``: task, controller, level, seed, duration.

    Returns a dict of plain floats/bools: success, worst and final error,
    torque-limit violations at the plant, blow-up message (if any).
    """
    task, name, level, seed = spec["task"], spec["controller"], float(spec["level"]), int(spec["seed"])
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    arm = models.load_arm(TASKS[task], torque_limits=[0.3, 0.3] if task == "balance" else None)
    q_goal = np.zeros(2) if task == "balance" else arm.reference_q
    x_goal = np.r_[q_goal, np.zeros(arm.nv)]
    rng = np.random.default_rng([seed, 1])
    x0 = x_goal + np.r_[(0.1 if task == "balance" else 0.05) * rng.uniform(-1, 1, arm.nq), np.zeros(arm.nv)]
    block, x_ref = _controller(name, arm, x_goal)
    out = dict(spec)
    try:
        loop = build_closed_loop(arm, block, scenario=scenario_at(level, arm, seed), reference=x_ref,
                                 log_period=0.005)
        trace = simulate(loop, x0=x0, duration=float(spec.get("duration", 2.0)))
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
                 progress: bool = True, timeout: float = 5.0) -> list[dict]:
    """Results of ``run_one`` for every spec, in spec order.

    Args:
        specs: run descriptions (``campaign_specs``).
        scheduler: address of a running Dask scheduler; None starts a local
            cluster of ``workers`` processes on 127.0.0.1.
        workers: local cluster worker processes.
        serial: run in this process, without Dask.
        progress: show a progress bar.
        timeout: seconds to wait for ``scheduler`` to answer.

    Raises:
        SchedulerError: ``scheduler`` cannot be reached (see ``connect``).
    """
    if serial:
        return [run_one(s) for s in tqdm(specs, desc="runs", disable=None if progress else True)]
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=40)
        client = Client(cluster)
    else:
        client = connect(scheduler, timeout=timeout)
    try:
        futures = client.map(run_one, specs, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results = [None] * len(specs)
        done = as_completed(futures)
        for fut in tqdm(done, total=len(futures), desc="runs", disable=None if progress else True):
            results[index[fut.key]] = fut.result()
        return results
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
