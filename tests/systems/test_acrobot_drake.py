"""Drake's acrobot and pendulum, as shipped with Drake, on both sides: the
underactuated acrobot's linearisation and LQR against Drake's, LQR balancing
it on the Drake plant, and URDF damping agreeing between model and plant."""

from pathlib import Path

import numpy as np
import pytest

from armstack import models
from armstack.models.loading import bundled_path
from armstack.stack.lqr import Stabiliser, dlqr
from armstack.systems.controllers import LQRController
from armstack.systems.diagram import build_closed_loop, simulate
from armstack.systems.plant import make_arm_plant

pytestmark = pytest.mark.drake

UP = np.array([np.pi, 0.0])
Q = np.diag([10.0, 10.0, 1.0, 1.0])
R = np.array([[0.1]])


def drake_file(name: str) -> Path:
    from pydrake.common import FindResourceOrThrow

    return Path(FindResourceOrThrow(f"drake/examples/{name}"))


def drake_own_plant(name: str):
    """Drake parsing Drake's own file (its own actuators, its own damping)."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(drake_file(name)))
    plant.Finalize()
    return plant


def linearize(plant, x, u):
    from pydrake.systems.primitives import Linearize

    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, x)
    plant.get_actuation_input_port().FixValue(context, u)
    lin = Linearize(plant, context, input_port_index=plant.get_actuation_input_port().get_index(),
                    output_port_index=plant.get_state_output_port().get_index(), equilibrium_check_tolerance=1e12)
    return lin.A(), lin.B(), context


def rel(a, b):
    return float(np.max(np.abs(a - b)) / max(1e-300, np.max(np.abs(b))))


def sie(A_c, B_c, dt):
    """The Jacobians of semi-implicit Euler (v+ = v + dt a, q+ = q + dt v+) from
    the continuous linearisation xdot = [v; a], A_c = [[0, I], [a_q, a_v]]."""
    n = A_c.shape[0] // 2
    a_x, a_u = A_c[n:], B_c[n:]
    fx = np.eye(2 * n)
    fx[n:] += dt * a_x
    fx[:n] = fx[:n] + dt * fx[n:]
    fu = np.vstack((dt * dt * a_u, dt * a_u))
    return fx, fu


@pytest.fixture(scope="module")
def acrobot():
    return models.load_arm("acrobot")


def test_the_shipped_copies_are_drakes_files():
    for name in ("acrobot/Acrobot.urdf", "pendulum/Pendulum.urdf"):
        assert bundled_path(name.split("/")[0]).read_bytes() == drake_file(name).read_bytes(), name
        assert (bundled_path(name.split("/")[0]).parent / "LICENSE.txt").is_file()


def test_drakes_file_loads_as_shipped():
    """From pydrake's own path: an undeclared "world" parent, the elbow's
    transmission (no effort limit in the file, so torque_limits is given)."""
    arm = models.load_arm(drake_file("acrobot/Acrobot.urdf"), torque_limits=20.0)
    assert arm.actuated_joints == ("elbow",) and (arm.nv, arm.nu) == (2, 1)
    plant = make_arm_plant(arm)
    assert plant.num_actuators() == 1
    actuator = plant.get_joint_actuator(plant.GetJointActuatorIndices()[0])
    assert actuator.joint().name() == "elbow" and actuator.effort_limit() == 20.0


@pytest.mark.parametrize("x_offset", [np.zeros(4), np.array([0.3, -0.4, 1.0, -2.0])])
def test_linearisation_equals_drakes(acrobot, x_offset):
    """Continuous (A, B) [4, 4], [4, 1] at upright (and away from it) equal
    Drake's ``Linearize`` of its own MultibodyPlant of Acrobot.urdf and of
    armstack's plant; the discrete (A, B) of the semi-implicit Euler step are
    that linearisation's (<= 1e-8)."""
    x, u = np.r_[UP, 0.0, 0.0] + x_offset, np.array([1.5])
    dyn = acrobot.discretize(0.01)
    A, B = dyn.continuous_derivatives(x, u)
    for plant in (drake_own_plant("acrobot/Acrobot.urdf"), make_arm_plant(acrobot)):
        A_d, B_d, _ = linearize(plant, x, u)
        assert A_d.shape == (4, 4) and B_d.shape == (4, 1)
        assert rel(A, A_d) < 1e-8 and rel(B, B_d) < 1e-8, (rel(A, A_d), rel(B, B_d))
        fx, fu = dyn.derivatives(x, u)
        fx_d, fu_d = sie(A_d, B_d, dyn.dt)
        assert rel(fx, fx_d) < 1e-8 and rel(fu, fu_d) < 1e-8, (rel(fx, fx_d), rel(fu, fu_d))


def test_lqr_gain_equals_drakes_regulator_on_the_plant(acrobot):
    """Continuous LQR: K equals Drake's ``LinearQuadraticRegulator`` of the
    MultibodyPlant itself (its controller's D = -K); discrete LQR equals
    ``DiscreteTimeLinearQuadraticRegulator`` on the plant's linearisation
    taken through the semi-implicit Euler step (<= 1e-8)."""
    from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator, LinearQuadraticRegulator

    x_g, u_g = acrobot.equilibrium(UP)
    dyn = acrobot.discretize(0.01)
    continuous = Stabiliser(dyn, x_g, u_g, Q, R, continuous=True)
    discrete = Stabiliser(dyn, x_g, u_g, Q, R)
    for plant in (drake_own_plant("acrobot/Acrobot.urdf"), make_arm_plant(acrobot)):
        A_d, B_d, context = linearize(plant, x_g, u_g)
        controller = LinearQuadraticRegulator(plant, context, Q, R,
                                              input_port_index=int(plant.get_actuation_input_port().get_index()))
        K_drake = -controller.D()
        assert K_drake.shape == (1, 4) and rel(continuous.K, K_drake) < 1e-8, rel(continuous.K, K_drake)
        K_dt, S_dt = DiscreteTimeLinearQuadraticRegulator(*sie(A_d, B_d, dyn.dt), Q, R)
        assert rel(discrete.K, K_dt) < 1e-8 and rel(discrete.S, S_dt) < 1e-8
        np.testing.assert_allclose(dlqr(discrete.A, discrete.B, Q, R)[0], discrete.K)
    # The regulator is stable on the plant's own linearisation (the issue's
    # fully actuated design was not: max Re lambda +2.67).
    A_d, B_d, _ = linearize(make_arm_plant(acrobot), x_g, u_g)
    assert np.max(np.linalg.eigvals(A_d - B_d @ continuous.K).real) < -0.1


def test_lqr_balances_it_upright_on_the_drake_plant(acrobot):
    """LQR at 100 Hz, elbow torque only, on the continuous Drake plant, from
    5 degrees off upright: it comes back within its torque limit."""
    x_g, u_g = acrobot.equilibrium(UP)
    st = Stabiliser(acrobot.discretize(0.01), x_g, u_g, Q, R)
    loop = build_closed_loop(acrobot, LQRController(st))
    trace = simulate(loop, x0=x_g + np.array([np.deg2rad(5.0), -np.deg2rad(5.0), 0.0, 0.0]), duration=6.0)
    assert trace.u_cmd.shape[1] == 1
    err = np.abs(trace.x[-1] - x_g)
    assert np.max(err) < 2e-3, f"acrobot ends {err} from upright"
    assert np.max(np.abs(trace.u)) <= acrobot.torque_limits[0] + 1e-12


def test_pid_on_the_elbow_runs_on_the_plant(acrobot):
    """A PD on the actuated elbow (the shoulder left free) drives a [1] torque port."""
    from armstack.stack.pid import PID
    from armstack.systems.controllers import PIDController

    import scipy.optimize

    from armstack.errors import ActuationError

    pid = PID.for_arm(acrobot, 0.001, kp=50.0, kd=5.0)
    # (0, 0.5) is no set-point of the elbow alone (gravity loads the shoulder: refused); the
    # shoulder angle that balances the elbow at 0.5 is (the PD's law reads only the elbow's entry).
    with pytest.raises(ActuationError, match="gravity loads the uncontrolled joints 'shoulder'"):
        pid.update(pid.initial_state(), np.zeros(4), [0.0, 0.5, 0.0, 0.0])
    q1 = scipy.optimize.brentq(lambda q: acrobot.gravity([q, 0.5])[0], -0.8, 0.0)
    block = PIDController(pid)
    assert block.nu == 1
    loop = build_closed_loop(acrobot, block, reference=np.array([q1, 0.5, 0.0, 0.0]))
    trace = simulate(loop, x0=np.zeros(4), duration=3.0)
    assert trace.u_cmd.shape[1] == 1 and np.all(np.isfinite(trace.x))
    assert abs(trace.x[-1, 1] - 0.5) < 0.2  # the elbow moves toward its reference; the shoulder swings along


@pytest.mark.parametrize("source", ["drake", "armstack"])
def test_pendulum_damping_agrees_on_both_sides(source):
    """Drake's Pendulum.urdf (damping 0.1 N·m·s/rad), parsed by Drake itself
    and by armstack's plant: the time derivatives equal the model's forward
    dynamics, and a 2 s free swing matches the model's RK4 rollout."""
    from pydrake.systems.analysis import Simulator

    arm = models.load_arm("pendulum")
    plant = drake_own_plant("pendulum/Pendulum.urdf") if source == "drake" else make_arm_plant(arm)
    assert plant.GetJointByName("theta").default_damping() == 0.1
    context = plant.CreateDefaultContext()
    for q, v, u in [(0.3, 2.0, 0.5), (-1.2, -3.0, 0.0), (2.5, 0.7, -1.0)]:
        plant.SetPositionsAndVelocities(context, [q, v])
        plant.get_actuation_input_port().FixValue(context, [u])
        xdot = plant.EvalTimeDerivatives(context).CopyToVector()
        np.testing.assert_allclose(xdot[1:], arm.forward_dynamics([q], [v], [u]), rtol=1e-12, atol=1e-12)
    plant.get_actuation_input_port().FixValue(context, [0.0])
    plant.SetPositionsAndVelocities(context, [2.0, 0.0])
    simulator = Simulator(plant, context)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    simulator.AdvanceTo(2.0)
    x_drake = plant.GetPositionsAndVelocities(context)
    x_model = arm.discretize(1e-3, "rk4").rollout(np.array([2.0, 0.0]), np.zeros((2000, 1)))[-1]
    np.testing.assert_allclose(x_drake, x_model, atol=1e-6)


def test_pendulum_without_damping_differs_and_both_sides_drop_it():
    """``joint_damping=False``: the model and armstack's plant both lose the
    damping (and agree again); the damped swing is measurably different."""
    from pydrake.systems.analysis import Simulator

    with pytest.warns(models.DampingWarning, match="'theta'"):
        arm = models.load_arm("pendulum", joint_damping=False)
    plant = make_arm_plant(arm)
    assert plant.GetJointByName("theta").default_damping() == 0.0
    context = plant.CreateDefaultContext()
    plant.get_actuation_input_port().FixValue(context, [0.0])
    plant.SetPositionsAndVelocities(context, [2.0, 0.0])
    simulator = Simulator(plant, context)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    simulator.AdvanceTo(2.0)
    x_model = arm.discretize(1e-3, "rk4").rollout(np.array([2.0, 0.0]), np.zeros((2000, 1)))[-1]
    np.testing.assert_allclose(plant.GetPositionsAndVelocities(context), x_model, atol=1e-6)
    damped = models.load_arm("pendulum").discretize(1e-3, "rk4").rollout(np.array([2.0, 0.0]), np.zeros((2000, 1)))
    assert np.max(np.abs(damped[-1] - x_model)) > 0.1
