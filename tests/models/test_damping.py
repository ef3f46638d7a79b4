"""URDF joint damping <dynamics damping>: honoured by default in the model,
its derivatives and the compiled rollouts; dropped only with a warning."""

import warnings

import numpy as np
import pytest
from finite_differences import central_jacobian

from armstack import models
from armstack.models import DampingWarning, URDFError
from armstack.models.arm_dynamics import damping_rate


@pytest.fixture(scope="module")
def pendulum():
    return models.load_arm("pendulum")  # Drake's Pendulum.urdf: damping 0.1 N·m·s/rad


def central(f, x):
    return central_jacobian(f, x, rel_step=1e-6)


def test_pendulum_forward_dynamics_has_its_damping(pendulum):
    """Drake's pendulum: 1 kg (arm + arm_com, 0.5 kg each) at l = 0.5 m from the
    axis, no rotational inertia; m l² a = u - m g l sin q - b v, b = 0.1."""
    assert pendulum.joint_names == ("theta",) and pendulum.actuated_joints == ("theta",)
    np.testing.assert_array_equal(pendulum.damping, [0.1])
    m, l, g, b = 1.0, 0.5, 9.81, 0.1
    for q, v, u in [(0.3, 2.0, 0.5), (-1.2, -3.0, 0.0), (2.5, 0.7, -1.0)]:
        a = pendulum.forward_dynamics([q], [v], [u])
        np.testing.assert_allclose(a, [(u - m * g * l * np.sin(q) - b * v) / (m * l**2)], rtol=1e-12)
        np.testing.assert_allclose(pendulum.inverse_dynamics([q], [v], a), [u], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["pendulum", "acrobot"])
@pytest.mark.parametrize("integrator", ["semi_implicit_euler", "rk4"])
def test_damped_derivatives_match_finite_differences(rng, name, integrator):
    arm = models.load_arm(name)
    assert arm.damping.any()
    dyn = arm.discretize(0.005, integrator)
    for _ in range(3):
        x = np.r_[rng.uniform(-np.pi, np.pi, arm.nq), 2 * rng.standard_normal(arm.nv)]
        u = rng.uniform(-3, 3, arm.nu)
        fx, fu = dyn.derivatives(x, u)
        tol = np.sqrt(2 * np.finfo(float).eps) ** (1 / 3) * 1e-2
        np.testing.assert_allclose(fx, central(lambda x_: dyn.step(x_, u), x), rtol=tol, atol=tol)
        np.testing.assert_allclose(fu, central(lambda u_: dyn.step(x, u_), u), rtol=tol, atol=tol)
        da_dq, da_dv, da_du = arm.forward_dynamics_derivatives(x[:arm.nq], x[arm.nq:], u)
        q, v = x[:arm.nq], x[arm.nq:]
        np.testing.assert_allclose(da_dv, central(lambda v_: arm.forward_dynamics(q, v_, u), v), rtol=1e-6,
                                   atol=1e-6)
        A, _ = dyn.continuous_derivatives(x, u)
        np.testing.assert_allclose(A[arm.nq:, arm.nq:], da_dv, rtol=1e-12, atol=1e-12)


def test_damping_changes_the_jacobians_by_minus_minv_d(rng):
    """With and without damping, da/dv differs by exactly -M^-1 D."""
    damped = models.load_arm("acrobot")
    with pytest.warns(DampingWarning, match=r"'shoulder' 0.1 N·m·s/rad, 'elbow' 0.1 N·m·s/rad"):
        plain = models.load_arm("acrobot", joint_damping=False)
    assert not plain.damping.any()
    q, v, u = rng.standard_normal(2), rng.standard_normal(2), rng.standard_normal(1)
    _, dv_d, _ = damped.forward_dynamics_derivatives(q, v, u)
    _, dv_p, _ = plain.forward_dynamics_derivatives(q, v, u)
    # Same joint torque on both (the damped one at v has -D v in it): compare at v = 0.
    _, dv_d0, _ = damped.forward_dynamics_derivatives(q, np.zeros(2), u)
    _, dv_p0, _ = plain.forward_dynamics_derivatives(q, np.zeros(2), u)
    np.testing.assert_allclose(dv_d0 - dv_p0, -np.linalg.solve(damped.mass_matrix(q), np.diag(damped.damping)),
                               atol=1e-12)
    assert not np.allclose(dv_d, dv_p)


def test_compiled_rollouts_include_damping(pendulum, rng):
    """The compiled rollout (``_rbd_kernels``) and the Pinocchio-per-knot one
    step the damped pendulum as the single-step map does; the fused
    linearisation equals the single-knot Jacobians."""
    dyn = pendulum.discretize(0.01)
    assert dyn._rb is not None and not dyn._plain
    N = 40
    x0 = np.array([2.0, 3.0])
    us_ff = rng.uniform(-1, 1, (N, 1))
    Ks, xs_ref = np.zeros((N, 1, 2)), np.zeros((N + 1, 2))
    xs = dyn.rollout(x0, us_ff)
    for fused in (dyn.rollout_policy, dyn._rollout_policy_pinocchio):
        traj = dyn.trajectory(N, frames=("arm",), gravity=True)
        assert fused(x0, us_ff, xs_ref, Ks, dyn.u_lower, dyn.u_upper, traj)
        np.testing.assert_allclose(traj.xs, xs, rtol=1e-12, atol=1e-12)
        dyn.linearize(traj)
        fxs, fus = dyn.derivatives_along(xs, us_ff)
        np.testing.assert_allclose(traj.fxs, fxs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(traj.fus, fus, rtol=1e-12, atol=1e-12)
    # Energy: undriven and damped, the pendulum loses energy every step it moves.
    free = dyn.rollout(np.array([2.0, 0.0]), np.zeros((300, 1)))
    E = 0.5 * 0.25 * free[:, 1] ** 2 - 4.905 * np.cos(free[:, 0])
    assert E[-1] < E[0] - 0.5


def test_damping_dropped_only_with_a_warning():
    with pytest.warns(DampingWarning, match=r"pendulum: URDF joint damping dropped \(joint_damping=False\).*'theta'"):
        arm = models.load_arm("pendulum", joint_damping=False)
    assert not arm.damping.any()
    # The curated double pendulum is undamped (as the seed's tasks and problem
    # specs), by the registry's documented default: no warning.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dp = models.load_arm("double_pendulum")
    assert not dp.damping.any()
    with pytest.warns(DampingWarning, match=r"double_pendulum: .*\(joint_damping=False\).*'joint1' 0.05 N·m·s/rad, "
                                            r"'joint2' 0.05"):
        models.load_arm("double_pendulum", joint_damping=False)  # asked for: warned
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert models.load_arm("double_pendulum", joint_damping=True).damping.tolist() == [0.05, 0.05]


@pytest.mark.parametrize("name", ["double_pendulum", "xarm7", "z1"])
def test_a_curated_arm_that_drops_its_damping_by_design_loads_without_warning(name):
    """The registry's arms whose URDF damping is dropped by design
    (``ArmSpec.joint_damping=False``, said in their notes) load silently."""
    from armstack.models.registry import ARMS

    assert not ARMS[name].joint_damping and "damping" in ARMS[name].notes.lower()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        arm = models.load_arm(name)
    assert not arm.damping.any()


def test_a_step_too_coarse_for_the_damping_warns_naming_the_joints():
    """Explicit steps are unstable for dt·lambda beyond 2 (semi-implicit Euler)
    on the fastest damping mode (the double pendulum's URDF damping: 133 1/s)."""
    arm = models.load_arm("double_pendulum", joint_damping=True)
    lam, _ = damping_rate(arm)
    assert lam == pytest.approx(132.9, rel=1e-3)
    with pytest.warns(DampingWarning, match=r"dt = 0.02 s is too coarse for its URDF joint damping: the damping of "
                                            r"'joint2' \(0.05 N·m·s/rad\).*use dt < 0.015"):
        arm.discretize(0.02)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        arm.discretize(0.01)


def test_malformed_damping_is_a_urdf_error(tmp_path):
    text = (models.loading.bundled_path("pendulum").read_text()
            .replace('<dynamics damping="0.1"/>', '<dynamics damping="-1"/>'))
    path = tmp_path / "Pendulum.urdf"
    path.write_text(text)
    with pytest.raises(URDFError, match=r"joint 'theta': expected <dynamics damping> a finite number >= 0"):
        models.load_arm(path, torque_limits=1.0)


@pytest.mark.parametrize("attr, text", [("damping", "nan"), ("damping", "1e308"), ("damping", "inf"),
                                        ("friction", "nan"), ("friction", "-0.5"), ("damping", "a lot")])
def test_bad_joint_dynamics_is_a_urdf_error_naming_the_joint_before_pinocchio(tmp_path, attr, text):
    """A NaN or non-physical <dynamics damping/friction> is refused before
    Pinocchio parses the file (whose error would be a generic "not a valid
    URDF"), naming the joint, the attribute, its range and the value."""
    text_urdf = models.loading.bundled_path("pendulum").read_text()
    assert '<dynamics damping="0.1"/>' in text_urdf
    edited = '<dynamics damping="0.1"/>' if attr == "friction" else f'<dynamics damping="{text}"/>'
    if attr == "friction":
        edited = f'<dynamics damping="0.1" friction="{text}"/>'
    path = tmp_path / "Pendulum.urdf"
    path.write_text(text_urdf.replace('<dynamics damping="0.1"/>', edited))
    unit = "N·m·s/rad" if attr == "damping" else "N·m"
    with pytest.raises(URDFError, match=rf"joint 'theta': expected <dynamics {attr}> a finite number >= 0 and "
                                        rf"<= 1000 \({unit}\), got '{text}'"):
        models.load_arm(path, torque_limits=1.0)
