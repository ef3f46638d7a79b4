"""stack.pid: the discrete PID of the seed, saturation, anti-windup, filters."""

import numpy as np
import pytest

from armstack import models
from armstack.models import ShapeError, UnknownNameError
from armstack.stack.pid import PID, PIDState, gains_for_bandwidth


def run_unit_mass(pid, x0, x_ref, steps, load=0.0):
    """PID on a unit point mass (exact ZOH discretisation), constant load force."""
    dt = pid.dt
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([0.5 * dt * dt, dt])
    x, state, xs, us = np.array(x0, float), pid.initial_state(), [], []
    for _ in range(steps):
        u, state = pid.update(state, x, x_ref)
        x = A @ x + B * (u[0] + load)
        xs.append(x.copy())
        us.append(u[0])
    return np.array(xs), np.array(us)


def test_first_sample_matches_the_seed_formula():
    pid = PID(2, 0.01, kp=[3.0, 1.0], ki=[0.5, 0.0], kd=[0.2, 0.1])
    x, x_ref = np.array([0.1, -0.2, 0.3, 0.0]), np.array([0.5, 0.0, 0.0, 0.1])
    u, state = pid.update(pid.initial_state(), x, x_ref)
    e = x_ref[:2] - x[:2]
    integral = e * 0.01
    d = x_ref[2:] - x[2:]
    np.testing.assert_allclose(u, [3, 1] * e + [0.5, 0] * integral + [0.2, 0.1] * d)
    np.testing.assert_allclose(state.integral, integral)


def test_integral_accumulates_e_dt():
    pid = PID(1, 0.1, kp=0.0, ki=1.0, anti_windup="none")
    state = pid.initial_state()
    for k in range(5):
        u, state = pid.update(state, [0.0, 0.0], [2.0, 0.0])
    np.testing.assert_allclose(state.integral, [5 * 2.0 * 0.1])
    np.testing.assert_allclose(u, [1.0])


def test_saturation():
    pid = PID(2, 0.01, kp=100.0, u_max=[1.0, 2.0])
    u, _ = pid.update(pid.initial_state(), np.zeros(4), [1.0, -1.0, 0, 0])
    np.testing.assert_array_equal(u, [1.0, -2.0])


def test_derivative_on_measurement_does_not_kick_on_reference_step():
    pid = PID(1, 0.01, kp=0.0, kd=1.0, derivative="difference")
    state = pid.initial_state()
    u0, state = pid.update(state, [0.0, 0.0], [0.0, 0.0])
    u1, state = pid.update(state, [0.0, 0.0], [1.0, 0.0])  # reference step, q still
    assert u0[0] == 0.0 and u1[0] == 0.0
    u2, _ = pid.update(state, [0.01, 0.0], [1.0, 0.0])  # q moved 0.01 in dt
    np.testing.assert_allclose(u2, [-1.0])


def test_derivative_filter_is_first_order_lowpass():
    dt, tau = 0.01, 0.05
    pid = PID(1, dt, kp=0.0, kd=1.0, tau_d=tau)
    a = tau / (tau + dt)
    state = pid.initial_state()
    _, state = pid.update(state, [0.0, 0.0], [0.0, 0.0])
    outs = []
    for _ in range(3):
        u, state = pid.update(state, [0.0, -1.0], [0.0, 0.0])  # D jumps to 1
        outs.append(u[0])
    np.testing.assert_allclose(outs, [1 - a, 1 - a**2, 1 - a**3])


def test_filter_reduces_noise_in_output(rng):
    dt = 0.001
    noisy = [PID(1, dt, kp=0.0, kd=1.0, derivative="difference", tau_d=t) for t in (None, 0.01)]
    q = 1e-4 * rng.standard_normal(500)
    stds = []
    for pid in noisy:
        state, us = pid.initial_state(), []
        for qk in q:
            u, state = pid.update(state, [qk, 0.0], [0.0, 0.0])
            us.append(u[0])
        stds.append(np.std(us[10:]))
    assert stds[1] < 0.2 * stds[0], f"filtered derivative noise {stds[1]:.3g} vs raw {stds[0]:.3g}"


def test_integral_removes_steady_state_error_of_constant_load():
    kw = dict(kp=100.0, kd=20.0)
    pd = PID(1, 0.001, **kw)
    pid = PID(1, 0.001, ki=200.0, **kw)
    xs_pd, _ = run_unit_mass(pd, [0, 0], [0, 0], 8000, load=-5.0)
    xs_pid, _ = run_unit_mass(pid, [0, 0], [0, 0], 8000, load=-5.0)
    np.testing.assert_allclose(xs_pd[-1, 0], -5.0 / 100.0, rtol=1e-3)  # PD: e = F / Kp
    assert abs(xs_pid[-1, 0]) < 1e-6


@pytest.mark.parametrize("scheme", ["clamp", "back_calculation"])
def test_anti_windup_shortens_recovery(scheme):
    """A step the saturated actuator takes long to follow: the plain integrator
    winds up and overshoots; anti-windup recovers measurably sooner."""
    kw = dict(kp=20.0, ki=40.0, kd=6.0, u_max=1.0)
    steps, dt = 20000, 0.001

    def settle(pid):
        xs, us = run_unit_mass(pid, [0, 0], [1.0, 0], steps)
        err = np.abs(xs[:, 0] - 1.0)
        outside = np.nonzero(err > 0.01)[0]
        return (outside[-1] + 1) * dt, xs[:, 0].max()

    t_plain, peak_plain = settle(PID(1, dt, anti_windup="none", **kw))
    t_aw, peak_aw = settle(PID(1, dt, anti_windup=scheme, **kw))
    assert t_aw < 0.7 * t_plain, f"{scheme}: settles in {t_aw:.2f} s vs plain {t_plain:.2f} s"
    assert peak_aw < peak_plain


def test_gravity_compensation_feedforward(arms):
    arm = arms["ur5"]
    pid = PID.for_arm(arm, 0.001, kp=0.0, kd=0.0)
    q = arm.reference_q
    u, _ = pid.update(pid.initial_state(), np.r_[q, np.zeros(6)], np.r_[q, np.zeros(6)])
    np.testing.assert_allclose(u, arm.gravity(q))


def test_state_round_trips_through_vector(rng):
    s = PIDState(rng.standard_normal(3), rng.standard_normal(3), rng.standard_normal(3), True)
    t = PIDState.from_vector(s.to_vector())
    for a, b in zip((s.integral, s.q_prev, s.d_filtered), (t.integral, t.q_prev, t.d_filtered)):
        np.testing.assert_array_equal(a, b)
    assert t.started


def test_gains_for_bandwidth_give_requested_poles(arms):
    arm = arms["panda"]
    kp, ki, kd = gains_for_bandwidth(arm, omega=10.0, zeta=0.7)
    m = np.diag(arm.mass_matrix(arm.reference_q))
    np.testing.assert_allclose(np.sqrt(kp / m), 10.0)
    np.testing.assert_allclose(kd / (2 * np.sqrt(kp * m)), 0.7)
    assert np.all(ki == 0)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(kp=[1, 2, 3]), ShapeError, r"kp: expected a scalar or shape \(2,\), got \(3,\)"),
        (dict(kp=-1.0), ValueError, r"kp\[0\]: expected >= 0, got -1.0"),
        (dict(kp=1.0, kd=np.nan), ValueError, "kd: expected finite values"),
        (dict(kp=1.0, u_max=[1.0, 0.0]), ValueError, r"u_max\[1\]: expected a limit > 0, got 0.0"),
        (dict(kp=1.0, anti_windup="reset"), UnknownNameError, "anti_windup: unknown value 'reset'; expected one of 'none', 'clamp', 'back_calculation'"),
        (dict(kp=1.0, derivative="error"), UnknownNameError, "derivative: unknown value 'error'"),
        (dict(kp=1.0, tau_d=-0.1), ValueError, "tau_d: expected a finite number >= 0"),
    ],
)
def test_bad_configuration(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        PID(2, 0.01, **kwargs)


def test_bad_measurement_shape():
    pid = PID(2, 0.01, kp=1.0)
    with pytest.raises(ShapeError, match=r"x: expected \(4,\), got \(2,\)"):
        pid.update(pid.initial_state(), np.zeros(2), np.zeros(4))
    with pytest.raises(models.NonFiniteError, match="x_ref: expected finite values"):
        pid.update(pid.initial_state(), np.zeros(4), [0, np.inf, 0, 0])


def test_a_set_point_gravity_loads_on_an_unactuated_joint_is_refused():
    """Acrobot (elbow only) with gravity compensation: q_ref = (0.5, 0) cannot be held
    (the shoulder fell 0.8 rad); upright, a moving reference and no compensation are kept."""
    from armstack.models import ActuationError

    arm = models.load_arm("acrobot")
    pid = PID.for_arm(arm, 0.001, kp=50.0, kd=5.0)
    x = np.zeros(4)
    with pytest.raises(ActuationError, match=r"x_ref: the set-point q_ref = \[0.5, 0.0\] cannot be held.*'shoulder'"):
        pid.update(pid.initial_state(), x, [0.5, 0.0, 0.0, 0.0])
    u, _ = pid.update(pid.initial_state(), x, np.zeros(4))
    np.testing.assert_allclose(u, [0.0])
    pid.update(pid.initial_state(), x, [0.5, 0.0, 0.1, 0.0])  # a trajectory point, not a set-point
    bare = PID.for_arm(arm, 0.001, kp=50.0, kd=5.0, gravity_compensation=False)
    bare.update(bare.initial_state(), x, [0.5, 0.0, 0.0, 0.0])
