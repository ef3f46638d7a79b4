"""Nonlinear MPC (``stack.nmpc``): the augmented Lagrangian's multipliers in the
memory (through pack/unpack, shifted with the plan), the plans' worst knot
violation from seeded starts of scripts/avoid.py's scene, and task-space
objectives (a point, a pose, a moving target) on the discrete model."""

import argparse
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from armstack.models.rotations import log3
from armstack.stack.constraints import ConstraintSet
from armstack.stack.nmpc import NonlinearMPC
from armstack.stack.task import FrameTarget

ROOT = Path(__file__).resolve().parents[2]


def _avoid():
    spec = importlib.util.spec_from_file_location("avoid_script", ROOT / "scripts" / "avoid.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def scene(ur5_regulation):
    """avoid.py's scene at its defaults: (arm, module, q0, q_goal, ConstraintSet)."""
    arm = ur5_regulation["arm"]
    avoid = _avoid()
    args = argparse.Namespace(turn=1.2, radius=0.08, margin=0.05, table_gap=0.1, table_margin=0.02)
    q0, q_goal, _, _, descriptions = avoid.scene(arm, args)
    return arm, avoid, q0, q_goal, ConstraintSet(arm, descriptions)


def _nmpc(scene, **kw):
    """avoid.py's nonlinear MPC (dt 0.02 s, N = 25, 2 samples per model step), defaults otherwise."""
    arm, avoid, _, q_goal, cs = scene
    x_goal, u_goal = arm.equilibrium(q_goal)
    W = avoid.NMPC_WEIGHTS
    return NonlinearMPC(arm.discretize(0.02), N=25, Q=W.Q(arm), R=W.R(arm), x_goal=x_goal, u_goal=u_goal,
                        constraints=cs, substeps=2, **kw)


def _starts(scene, n):
    """avoid.py's start and n - 1 seeded ones about it (each joint +-0.3 rad, at rest), every row
    held with 1 cm to spare."""
    arm, _, q0, _, cs = scene
    rng = np.random.default_rng(7)
    starts = [np.r_[q0, np.zeros(arm.nv)]]
    while len(starts) < n:
        x = np.r_[q0 + rng.uniform(-0.3, 0.3, arm.nq), np.zeros(arm.nv)]
        if cs.evaluate(x).max() < -0.01:
            starts.append(x)
    return starts


def test_multipliers_round_trip_through_pack_and_unpack_and_shift_with_the_plan(scene):
    arm, _, q0, _, cs = scene
    nmpc = _nmpc(scene)
    plant = arm.discretize(0.01)
    memory, x = nmpc.initial_memory(), np.r_[q0, np.zeros(arm.nv)]
    assert memory.lambdas.shape == (26, cs.m) and not memory.lambdas.any()
    for _ in range(30):
        u, _, memory = nmpc.update(memory, x)
        x = plant.step(x, u)
    assert memory.lambdas.max() > 0 and memory.lambdas.min() >= 0, "the run needs active multipliers"
    assert not memory.lambdas[:, ~cs.hard].any()
    back = nmpc.unpack_memory(nmpc.pack_memory(memory))
    assert np.array_equal(back.lambdas, memory.lambdas) and nmpc.memory_size == len(nmpc.pack_memory(memory))
    u1, _, m1 = nmpc.update(memory, x)
    u2, _, m2 = nmpc.update(back, x)
    assert np.array_equal(u1, u2) and np.array_equal(nmpc.pack_memory(m1), nmpc.pack_memory(m2))
    # between solves the multipliers are kept; at a solve they start from the shifted ones
    _, info, m3 = nmpc.update(m1 if m1.since == 0 else m2, x)
    assert info.status in ("feedback", "solved")
    problem_lambdas = np.concatenate((memory.lambdas[1:], memory.lambdas[-1:]))
    penalty = [t for t in nmpc.problem(x, lambdas=problem_lambdas).running.terms if t.name == "constraints"][0]
    assert np.array_equal(penalty.lambdas, problem_lambdas[:25])
    # without the augmented Lagrangian the multipliers stay 0 (plain squared hinges)
    plain = _nmpc(scene, lagrangian=False)
    memory = plain.initial_memory()
    for _ in range(6):
        u, _, memory = plain.update(memory, x)
    assert not memory.lambdas.any()


def test_plans_keep_every_row_within_1e3_from_20_seeded_starts(scene):
    """At the default budget, every solve's plan from 20 starts of avoid.py's scene
    (the model as plant, 3 s) keeps its worst hard row at knots 1..N <= 1e-3 (m or
    rad/s), the states reached keep the clearance margin within 5 mm, and the runs
    end at the goal."""
    arm, _, _, q_goal, cs = scene
    nmpc = _nmpc(scene)
    plant = arm.discretize(0.01)
    worst, clearance, errors = [], [], []
    for x in _starts(scene, 20):
        memory, plan_worst, near = nmpc.initial_memory(), -np.inf, np.inf
        for _ in range(300):
            u, info, memory = nmpc.update(memory, x)
            assert not info.fallback
            if info.status == "solved":
                plan_worst = max(plan_worst, float(cs.evaluate(memory.xs[1:])[:, cs.hard].max()))
            x = plant.step(x, u)
            near = min(near, float(cs.clearance(x)[0]))
        worst.append(plan_worst)
        clearance.append(near)
        errors.append(float(np.abs(x[: arm.nq] - q_goal).max()))
    assert max(worst) <= 1e-3, np.round(worst, 4)
    assert min(clearance) >= 0.05 - 0.005, np.round(clearance, 4)
    assert max(errors) < 0.01, np.round(errors, 4)


# ------------------------------------------------------------------ task space
def _task_nmpc(arm, task, **kw):
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[1e-2 * np.ones(arm.nq), np.ones(arm.nv)])
    return NonlinearMPC(arm.discretize(0.02), N=20, Q=Q, R=1e-3 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, task=task,
                        **kw)


def _run(nmpc, x, steps, target=None):
    memory = nmpc.initial_memory()
    for k in range(steps):
        u, info, memory = nmpc.update(memory, x, target=target(k) if callable(target) else target)
        x = nmpc.dyn.step(x, u)
    return x, info


def test_task_reaches_a_point_and_a_pose(ur5_regulation):
    arm = ur5_regulation["arm"]
    p0, R0 = arm.frame_position(arm.reference_q, rotation=True)
    x0 = np.r_[arm.reference_q, np.zeros(arm.nv)]
    p_t = p0 + np.array([0.1, -0.1, 0.1])
    nmpc = _task_nmpc(arm, FrameTarget(arm.ee_frame, position=p_t, weight=1e4, terminal_weight=10.0))
    assert nmpc.task_size == 3
    x, info = _run(nmpc, x0, 100)
    assert np.linalg.norm(arm.frame_position(x[: arm.nq]) - p_t) < 2e-3 and info.status == "solved"
    # a pose: position and orientation (a rotation of 0.3 rad about z)
    c, s = np.cos(0.3), np.sin(0.3)
    R_t = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R0
    pose = _task_nmpc(arm, FrameTarget(arm.ee_frame, position=p_t, rotation=R_t, weight=1e4,
                                       orientation_weight=1e3, terminal_weight=10.0))
    assert pose.task_size == 12
    x, _ = _run(pose, x0, 120)
    p, R = arm.frame_position(x[: arm.nq], rotation=True)
    assert np.linalg.norm(p - p_t) < 3e-3 and np.linalg.norm(log3(R_t.T @ R)) < 1e-2


def test_task_follows_a_moving_target_given_per_step(ur5_regulation):
    arm = ur5_regulation["arm"]
    p0 = arm.frame_position(arm.reference_q)
    x0 = np.r_[arm.reference_q, np.zeros(arm.nv)]
    nmpc = _task_nmpc(arm, FrameTarget(arm.ee_frame, position=p0, weight=1e4, terminal_weight=10.0))

    def circle(k):  # 5 cm radius, one turn in 4 s (dt 0.02 s)
        a = 2 * np.pi * k * 0.02 / 4.0
        return p0 + 0.05 * np.array([np.cos(a) - 1.0, np.sin(a), 0.0])

    memory, x, errors = nmpc.initial_memory(), x0, []
    for k in range(200):
        u, _, memory = nmpc.update(memory, x, target=circle(k))
        x = nmpc.dyn.step(x, u)
        errors.append(np.linalg.norm(arm.frame_position(x[: arm.nq]) - circle(k + 1)))
    assert max(errors[50:]) < 0.01, max(errors[50:])
    with pytest.raises(ValueError, match="no task-space objective"):
        _nmpc_without_task = NonlinearMPC(nmpc.dyn, N=5, Q=nmpc.Q, R=nmpc.R, x_goal=nmpc.x_goal, u_goal=nmpc.u_goal)
        _nmpc_without_task.update(_nmpc_without_task.initial_memory(), x0, target=p0)


# ------------------------------------------------------------------ joint accelerations
def test_acceleration_bounds_hold_along_plans_and_run(ur5_regulation):
    """UR5 regulation from 0.5 rad off on every joint with |a| <= 5 rad/s² (dt 0.01 s): without
    the bounds the run reaches several times that; with them every plan and the run keep
    within 1e-3 rad/s², the multipliers in the memory (and through pack/unpack)."""
    from armstack.stack.acceleration import AccelerationBounds, accelerations

    arm = ur5_regulation["arm"]
    dyn = arm.discretize(0.01)
    x_goal, u_goal = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[100.0 * np.ones(6), np.ones(6)])
    x0 = x_goal + np.r_[0.5 * np.ones(6), np.zeros(6)]

    def run(**kw):
        nmpc = NonlinearMPC(dyn, N=20, Q=Q, R=0.01 * np.eye(6), x_goal=x_goal, u_goal=u_goal, **kw)
        memory, x, xs, plan_worst = nmpc.initial_memory(), x0, [x0], -np.inf
        for _ in range(200):
            u, info, memory = nmpc.update(memory, x)
            assert info.status == "solved"
            plan_worst = max(plan_worst, float(np.abs(accelerations(memory.xs, 0.01, 6)).max()))
            x = dyn.step(x, u)
            xs.append(x)
        return nmpc, memory, np.array(xs), plan_worst

    _, _, free, _ = run()
    assert np.abs(accelerations(free, 0.01, 6)).max() > 20.0
    nmpc, memory, xs, plan_worst = run(acceleration=AccelerationBounds(5.0))
    assert nmpc.n_lam == 12 and memory.lambdas.shape == (21, 12)
    assert plan_worst <= 5.0 + 1e-3, plan_worst
    assert np.abs(accelerations(xs, 0.01, 6)).max() <= 5.0 + 1e-3
    assert np.max(np.abs(xs[-1, :6] - x_goal[:6])) < 1e-2
    back = nmpc.unpack_memory(nmpc.pack_memory(memory))
    assert np.array_equal(back.lambdas, memory.lambdas)
