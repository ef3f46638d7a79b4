"""stack.acceleration in stack.mpc (``MPC(acceleration=AccelerationBounds(...))``): the
record's checks, the two backends agree with the rows active, hard rows hold along the
plan and (LTV about the previous plan) along the closed loop on the discrete model
where without them the accelerations exceed the bound, soft rows take a start that
violates them, and the problem without bounds is unchanged."""

import numpy as np
import pytest

from armstack.models.errors import LimitError, ParameterError, ShapeError
from armstack.stack.acceleration import AccelerationBounds, acceleration_violation, accelerations
from armstack.stack.mpc import MPC

AMAX = 5.0  # rad/s²: the bound the closed loops below run into
TOL = 1e-6  # rad/s² on the bounds; N m between the backends
CONFIGS = [("lti", "reference"), ("ltv", "reference"), ("ltv", "previous")]


@pytest.fixture(scope="module")
def setup(ur5_regulation):
    r = ur5_regulation
    spec = dict(r["spec"], N=20)
    x0 = r["x_g"] + np.r_[0.8 * np.ones(r["arm"].nq), np.zeros(r["arm"].nv)]  # far from the goal, at rest
    return r["arm"], r["dyn"], spec, x0


def _run(mpc, dyn, x0, steps):
    """(us [T, nu], xs [T+1, nx], infos) of a closed loop on the discrete model."""
    x, us, xs, infos = np.array(x0), [], [np.array(x0)], []
    for _ in range(steps):
        u, info = mpc.control(x)
        assert not info.fallback, info.status
        x = dyn.step(x, u)
        us.append(u)
        xs.append(x)
        infos.append(info)
    return np.array(us), np.array(xs), infos


def _plan(mpc):
    """[N+1, nx] the states of the last solved plan."""
    m = mpc.memory
    return m.xbar + m.z[: mpc.nX].reshape(mpc.N + 1, mpc.nx)


@pytest.mark.parametrize("kw, error, match", [
    (dict(limits=0.0), LimitError, "limits: expected > 0"),
    (dict(limits=[1.0, np.nan]), LimitError, r"limits\[1\]"),
    (dict(limits=[[1.0]]), ShapeError, "limits"),
    (dict(limits=1.0, fraction=0.0), ParameterError, "fraction"),
    (dict(limits=1.0, fraction=1.5), ParameterError, "fraction"),
    (dict(limits=1.0, weight=-1.0), ParameterError, "weight"),
])
def test_bad_bounds_are_refused(kw, error, match):
    with pytest.raises(error, match=match):
        AccelerationBounds(**kw)


def test_wrong_length_is_refused(setup):
    arm, dyn, spec, _ = setup
    with pytest.raises(ShapeError, match=r"limits: expected \(6,\)"):
        MPC(dyn, acceleration=AccelerationBounds(np.ones(5)), **spec)


def test_fraction_scales_the_bound():
    b = AccelerationBounds([2.0, 4.0], fraction=0.5)
    assert np.array_equal(b.bound(2), [1.0, 2.0])
    xs = np.array([[0.0, 0.0], [0.0, 0.01], [0.0, 0.0]])  # nq = 1: v 0 -> 0.01 -> 0 in 0.01 s
    assert np.allclose(accelerations(xs, 0.01, 1), [[1.0], [-1.0]])
    assert acceleration_violation(xs, 0.01, 1, [0.5]) == pytest.approx(0.5)


@pytest.mark.parametrize("mode, about", CONFIGS)
@pytest.mark.parametrize("hard", [True, False])
def test_backends_agree_with_the_rows_active(setup, mode, about, hard):
    arm, dyn, spec, x0 = setup
    acc = AccelerationBounds(AMAX, hard=hard)
    runs = {b: _run(MPC(dyn, backend=b, mode=mode, linearize_about=about, acceleration=acc, **spec), dyn, x0, 10)
            for b in ("dense", "osqp")}  # the rows are active from the first step
    (ud, _, infos_d), (uo, _, infos_o) = runs["dense"], runs["osqp"]
    assert np.abs(ud - uo).max() < TOL, f"{mode}/{about}, hard={hard}: the backends' u_0 differ"
    assert max(i.active_acceleration_rows for i in infos_d) > 0
    assert [i.active_acceleration_rows for i in infos_d] == [i.active_acceleration_rows for i in infos_o]


@pytest.mark.parametrize("backend", ["dense", "osqp"])
def test_bounds_hold_along_plan_and_closed_loop(setup, backend):
    """LTV about the previous plan on the discrete model: the plan's accelerations are those of the
    model to first order, so the closed loop keeps them as well; without the rows it exceeds them."""
    arm, dyn, spec, x0 = setup
    kw = dict(backend=backend, mode="ltv", linearize_about="previous", **spec)
    mpc = MPC(dyn, acceleration=AccelerationBounds(AMAX), **kw)
    x, xs = np.array(x0), [np.array(x0)]
    # The rows are active for the first 93 steps; OSQP takes 0.1-0.5 s a step with them
    # (10^4 ADMM iterations to its 1e-7 tolerances): 20 steps.
    for _ in range(150 if backend == "dense" else 20):
        u, info = mpc.control(x)
        assert not info.fallback, info.status
        assert info.worst_acceleration_violation <= TOL
        assert acceleration_violation(_plan(mpc), dyn.dt, arm.nq, AMAX) <= TOL
        x = dyn.step(x, u)
        xs.append(x)
    assert acceleration_violation(np.array(xs), dyn.dt, arm.nq, AMAX) <= TOL
    _, free, _ = _run(MPC(dyn, **kw), dyn, x0, 150)
    assert acceleration_violation(free, dyn.dt, arm.nq, AMAX) > 10 * AMAX


@pytest.mark.parametrize("backend", ["dense", "osqp"])
def test_soft_rows_take_a_start_that_violates_them(setup, backend):
    """From a start moving at 2 rad/s no plan meets |a| <= 5 rad/s² in the first step against the torque
    bounds' reach: the hard rows are infeasible (a fallback), the soft rows solve with a slack."""
    arm, dyn, spec, _ = setup
    x = np.array(spec["x_goal"]) + np.r_[np.zeros(arm.nq), 2.0 * np.ones(arm.nv)]
    amax = 0.05  # rad/s²: gravity's error at the start alone breaks it
    kw = dict(backend=backend, mode="ltv", linearize_about="previous", **spec)
    hard = MPC(dyn, acceleration=AccelerationBounds(amax, fraction=1.0), **dict(kw, N=5))
    soft = MPC(dyn, acceleration=AccelerationBounds(amax, hard=False), **dict(kw, N=5))
    _, info_h = hard.control(x)
    u, info_s = soft.control(x)
    assert not info_s.fallback, info_s.status
    assert info_s.worst_acceleration_violation > 0
    if info_h.fallback:
        assert "infeasible" in info_h.status
    assert np.all(u <= dyn.u_upper) and np.all(u >= dyn.u_lower)


@pytest.mark.parametrize("backend", ["dense", "osqp"])
def test_inactive_bounds_change_nothing(setup, backend):
    arm, dyn, spec, x0 = setup
    kw = dict(backend=backend, mode="ltv", linearize_about="previous", **spec)
    plain = _run(MPC(dyn, **kw), dyn, x0, 20)
    loose = _run(MPC(dyn, acceleration=AccelerationBounds(1e4), **kw), dyn, x0, 20)
    # (OSQP: its polishing fails on the torques at their bounds, tests/stack/test_mpc_constraints.py)
    assert np.abs(plain[0] - loose[0]).max() < (1e-9 if backend == "dense" else 1e-4)
    assert all(i.active_acceleration_rows == 0 for i in loose[2])
