"""``systems.DrakePDController``: PD + gravity compensation from Drake's C++
PidController + InverseDynamics + Saturation + ZeroOrderHold gives the
``PIDController`` block's closed-loop trace to 1e-9, and refuses the
configurations those primitives do not compute."""

import numpy as np
import pytest

from armstack import models
from armstack.models.errors import ParameterError
from armstack.stack import PID, gains_for_bandwidth
from armstack.systems import DrakePDController, PIDController, PlantScenario, build_closed_loop, simulate


@pytest.mark.parametrize("name, period, time_step", [("ur5", 0.001, 0.001), ("panda", 0.005, 0.001),
                                                     ("ur5", 0.002, 0.0)])
def test_the_cxx_pd_gives_the_blocks_trace(name, period, time_step):
    arm = models.load_arm(name)
    kp, _, kd = gains_for_bandwidth(arm, omega=30.0)
    x_ref = np.r_[arm.reference_q, np.zeros(arm.nv)]
    x0 = x_ref + np.r_[0.1 * np.sin(np.arange(arm.nq) + 1.0), np.zeros(arm.nv)]
    traces = []
    for block in (PIDController(PID.for_arm(arm, period, kp=kp, kd=kd), timing=False),
                  DrakePDController(PID.for_arm(arm, period, kp=kp, kd=kd), arm)):
        loop = build_closed_loop(arm, block, reference=x_ref, scenario=PlantScenario(time_step=time_step))
        traces.append(simulate(loop, x0=x0, duration=0.5))
    a, b = traces
    np.testing.assert_array_equal(a.t, b.t)
    assert np.abs(a.u).max() > 1.0  # the PD is doing something
    np.testing.assert_allclose(b.u_cmd, a.u_cmd, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-9)


def test_saturation_and_no_gravity(arms):
    arm = arms["ur5"]
    x_ref = np.r_[arm.reference_q + 0.5, np.zeros(arm.nv)]
    x0 = np.r_[arm.reference_q, np.zeros(arm.nv)]
    traces = []
    for make in (lambda p: PIDController(p, timing=False), lambda p: DrakePDController(p, arm)):
        pid = PID.for_arm(arm, 0.001, kp=2000.0 * np.ones(6), kd=50.0 * np.ones(6), gravity_compensation=False)
        loop = build_closed_loop(arm, make(pid), reference=x_ref, scenario=PlantScenario(time_step=0.001))
        traces.append(simulate(loop, x0=x0, duration=0.2))
    a, b = traces
    assert np.any(np.isclose(np.abs(a.u_cmd), arm.torque_limits))  # saturated samples
    np.testing.assert_allclose(b.u_cmd, a.u_cmd, rtol=0, atol=1e-9)


@pytest.mark.parametrize("what, make", [
    ("integral", lambda arm: PID.for_arm(arm, 0.001, kp=np.ones(arm.nu), kd=np.ones(arm.nu), ki=np.ones(arm.nu))),
    ("derivative", lambda arm: PID.for_arm(arm, 0.001, kp=np.ones(arm.nu), kd=np.ones(arm.nu), tau_d=0.01)),
    ("every joint", lambda arm: PID(arm.nv, 0.001, kp=1.0, kd=1.0, joints=[0, 1], u_max=np.ones(2))),
    ("gravity", lambda arm: PID.for_arm(arm, 0.001, kp=np.ones(arm.nu), kd=np.ones(arm.nu)).__class__(
        arm.nv, 0.001, kp=1.0, kd=1.0, u_max=arm.torque_limits, gravity=lambda q: np.zeros(arm.nv))),
])
def test_other_configurations_are_refused_naming_them(arms, what, make):
    arm = arms["ur5"]
    with pytest.raises(ParameterError, match=what):
        DrakePDController(make(arm), arm)
