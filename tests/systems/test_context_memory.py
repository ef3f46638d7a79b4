"""Every block keeps its per-run memory in the Context: one block run twice,
run in two Simulators side by side, or run again after its Context is reset
to the defaults gives, bit for bit, what a fresh block gives."""

import copy

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from armstack.stack.lqr import Stabiliser, tvlqr
from armstack.stack.mpc import MPC
from armstack.stack.pid import PID
from armstack.systems.controllers import (ContextScratch, LQRController, MPCController, PIDController,
                                          TrackingController)
from armstack.systems.diagram import Trace, build_closed_loop, simulate

pytestmark = pytest.mark.drake

DURATION = 0.4


def _pid(arm):
    return PIDController(PID.for_arm(arm, 0.005, kp=40.0, ki=20.0, kd=5.0)), np.zeros(arm.nq + arm.nv)


def _lqr(arm):
    x_g, u_g = arm.equilibrium(np.zeros(arm.nq))
    return LQRController(Stabiliser(arm.discretize(0.005), x_g, u_g)), None


def _tracker(arm):
    """A plan from the start to the goal, handed over to LQR at t = 0.1 s."""
    dyn = arm.discretize(0.01)
    x_g, u_g = arm.equilibrium(np.zeros(arm.nq))
    x_s = np.r_[0.3 * np.ones(arm.nq), np.zeros(arm.nv)]
    # The holding torques along the straight line to the goal, rolled out: a plan of the model.
    us = np.array([arm.equilibrium(x[: arm.nq])[1] for x in np.linspace(x_s, x_g, 31)[:-1]])
    xs = dyn.rollout(x_s, us)
    Q = np.eye(arm.nq + arm.nv)
    policy = tvlqr(dyn, xs, us, Q, 0.1 * np.eye(arm.nu), 10 * Q)
    catch = Stabiliser(dyn, x_g, u_g)
    return TrackingController(policy, catch=catch, catch_after=0.1, catch_level=1e6), None


def _mpc(arm, **kw):
    x_g, u_g = arm.equilibrium(arm.reference_q)
    Q = np.diag(np.r_[1e3 * np.ones(arm.nq), np.ones(arm.nv)])
    mpc = MPC(arm.discretize(0.01), N=10, Q=Q, R=1e-3 * np.eye(arm.nu), x_goal=x_g, u_goal=u_g, **kw)
    return MPCController(mpc), None


BLOCKS = {
    "pid": ("double_pendulum", _pid),
    "lqr": ("double_pendulum", _lqr),
    "tracking": ("double_pendulum", _tracker),
    "lti_mpc": ("ur5", lambda arm: _mpc(arm, backend="osqp")),
    "ltv_mpc_previous": ("ur5", lambda arm: _mpc(arm, mode="ltv", linearize_about="previous", backend="osqp")),
    # The same MPC blocks on the condensed dense backend (its DAQP working set in the memory).
    "lti_mpc_dense": ("ur5", lambda arm: _mpc(arm, backend="dense")),
    "ltv_mpc_previous_dense": ("ur5", lambda arm: _mpc(arm, mode="ltv", linearize_about="previous",
                                                       backend="dense")),
}


def _starts(arm):
    """Two different initial states [nx] near the arm's reference posture."""
    q = arm.reference_q if arm.name == "ur5" else np.zeros(arm.nq)
    return np.r_[q + 0.3, np.zeros(arm.nv)], np.r_[q - 0.2, 0.5 * np.ones(arm.nv)]


def _loop(arm, make):
    block, reference = make(arm)
    return build_closed_loop(arm, block, reference=reference)


def _run(loop, context, x0):
    """An initialized Simulator of ``loop`` in ``context``, the plant at x0."""
    simulator = Simulator(loop.diagram, context)
    loop.plant.SetPositionsAndVelocities(loop.plant.GetMyMutableContextFromRoot(context), x0)
    simulator.Initialize()
    return simulator


def _advance_all(simulators, period, duration=DURATION):
    for k in range(1, int(round(duration / period)) + 1):
        for simulator in simulators:  # alternately, one period each
            simulator.AdvanceTo(k * period)


def _trace(loop, context):
    return Trace.from_logs(loop.loggers, context, loop.plant_arm.torque_limits, samples=loop.sample_loggers)


def _fresh(arm, make, x0):
    loop = _loop(arm, make)
    context = loop.diagram.CreateDefaultContext()
    _advance_all([_run(loop, context, x0)], loop.controller.period)
    return _trace(loop, context)


def _assert_same(a, b, what):
    np.testing.assert_array_equal(a.t, b.t, err_msg=what)
    np.testing.assert_array_equal(a.x, b.x, err_msg=f"{what}: state")
    np.testing.assert_array_equal(a.u_cmd, b.u_cmd, err_msg=f"{what}: torque")
    for name, d in a.diagnostics.items():  # solved, iterations, fallback, bound (not the solve time)
        np.testing.assert_array_equal(d[:, [0, 1, 3, 4]], b.diagnostics[name][:, [0, 1, 3, 4]],
                                      err_msg=f"{what}: diagnostics")


@pytest.mark.parametrize("kind", list(BLOCKS))
def test_a_block_run_twice_equals_a_fresh_block(request, kind):
    arm_name, make = BLOCKS[kind]
    arm = request.getfixturevalue(arm_name)
    x0, _ = _starts(arm)
    loop = _loop(arm, make)
    first = simulate(loop, x0=x0, duration=DURATION)
    second = simulate(loop, x0=x0, duration=DURATION)
    fresh = simulate(_loop(arm, make), x0=x0, duration=DURATION)
    _assert_same(first, fresh, f"{kind}: first run")
    _assert_same(second, fresh, f"{kind}: second run of the same block")
    name = loop.controller.get_name()
    assert second.compute_time[name].shape == (round(DURATION / loop.controller.period),)
    assert np.all(second.compute_time[name] > 0)


@pytest.mark.parametrize("kind", list(BLOCKS))
def test_one_block_in_two_interleaved_simulators(request, kind):
    arm_name, make = BLOCKS[kind]
    arm = request.getfixturevalue(arm_name)
    xa, xb = _starts(arm)
    loop = _loop(arm, make)
    ca, cb = loop.diagram.CreateDefaultContext(), loop.diagram.CreateDefaultContext()
    _advance_all([_run(loop, ca, xa), _run(loop, cb, xb)], loop.controller.period)
    _assert_same(_trace(loop, ca), _fresh(arm, make, xa), f"{kind}: simulator A")
    _assert_same(_trace(loop, cb), _fresh(arm, make, xb), f"{kind}: simulator B")


@pytest.mark.parametrize("kind", list(BLOCKS))
def test_initialize_after_a_reset_to_defaults_starts_clean(request, kind):
    arm_name, make = BLOCKS[kind]
    arm = request.getfixturevalue(arm_name)
    xa, xb = _starts(arm)
    loop = _loop(arm, make)
    context = loop.diagram.CreateDefaultContext()
    _advance_all([_run(loop, context, xb)], loop.controller.period)  # a run that leaves memory behind
    if kind == "tracking":
        assert loop.controller.switched(loop.controller.GetMyContextFromRoot(context))
    loop.diagram.SetDefaultContext(context)
    context.SetTime(0.0)
    # Drake keeps a VectorLogSink's log outside the state: clear it by hand.
    loggers = [*loop.loggers.values(), *(lg for d in loop.sample_loggers.values() for lg in d.values())]
    for logger in loggers:
        logger.FindMutableLog(context).Clear()
    if kind == "tracking":
        assert not loop.controller.switched(loop.controller.GetMyContextFromRoot(context))
    _advance_all([_run(loop, context, xa)], loop.controller.period)
    _assert_same(_trace(loop, context), _fresh(arm, make, xa), f"{kind}: rerun after SetDefaultContext")


@pytest.mark.parametrize("kind", ["ltv_mpc_previous", "ltv_mpc_previous_dense"])
def test_mpc_memory_is_in_the_context_and_a_clone_continues_from_it(ur5, kind):
    """The MPC's previous solution is discrete state; a Context cloned mid-run
    gets an empty workspace, set up again from that state, and continues the
    original's run (to the solver's tolerance)."""
    make = BLOCKS[kind][1]
    x0, _ = _starts(ur5)
    loop = _loop(ur5, make)
    block = loop.controller
    context = loop.diagram.CreateDefaultContext()
    simulator = _run(loop, context, x0)
    simulator.AdvanceTo(0.2)
    own = block.GetMyContextFromRoot(context)
    memory = block.memory(own)
    assert memory.solved and memory.z.shape == (block.mpc.nz,) and memory.y.shape == (block.mpc.n_con,)
    assert own.get_abstract_state(0).get_value().value is not None, "the workspace is set up"
    clone = context.Clone()
    assert block.GetMyContextFromRoot(clone).get_abstract_state(0).get_value().value is None
    twin = Simulator(loop.diagram, clone)
    twin.Initialize()
    simulator.AdvanceTo(DURATION)
    twin.AdvanceTo(DURATION)
    a, b = _trace(loop, context), _trace(loop, clone)
    after_a, after_b = a.t > 0.2 + 1e-9, b.t > 0.2 + 1e-9  # the clone's log repeats t = 0.2 at Initialize
    np.testing.assert_array_equal(a.t[after_a], b.t[after_b])
    assert after_a.sum() == round((DURATION - 0.2) / block.period)
    # The rebuilt workspace starts from the exported dual solution, not from
    # OSQP's internal (scaled) iterate: the same run to OSQP's tolerance (1e-7).
    np.testing.assert_allclose(b.x[after_b], a.x[after_a], rtol=0, atol=1e-6, err_msg="the clone left the run")
    np.testing.assert_allclose(b.u_cmd[after_b], a.u_cmd[after_a], rtol=0, atol=1e-4)


def test_context_scratch_copies_are_empty():
    holder = ContextScratch()
    holder.value = object()
    assert copy.copy(holder).value is None and copy.deepcopy(holder).value is None
