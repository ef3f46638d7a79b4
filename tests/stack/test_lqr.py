"""stack.lqr: closed forms, Riccati identities, finite -> infinite horizon,
stabiliser about arm equilibria, and typed errors."""

import numpy as np
import pytest
import scipy.linalg

from armstack import models
from armstack.models import ActuationError, LimitError, NotStabilizableError, ShapeError, WeightError
from armstack.models.errors import ParameterError
from armstack.models.checks import check_weight
from armstack.stack.lqr import Stabiliser, dlqr, finite_horizon, lqr, tvlqr


def test_double_integrator_closed_form():
    """xdot = [v, u], Q = I, R = 1: K = [1, sqrt(3)] (Drake controllers_test)."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, S = lqr(A, B, np.eye(2), np.eye(1))
    np.testing.assert_allclose(K, [[1.0, np.sqrt(3.0)]], rtol=1e-10)
    np.testing.assert_allclose(S, [[np.sqrt(3), 1], [1, np.sqrt(3)]], rtol=1e-10)


def test_scalar_closed_form():
    """xdot = u, cost q x^2 + r u^2: S = sqrt(q r), K = sqrt(q / r)."""
    q, r = 4.0, 0.25
    K, S = lqr([[0.0]], [[1.0]], [[q]], [[r]])
    np.testing.assert_allclose(S, [[np.sqrt(q * r)]])
    np.testing.assert_allclose(K, [[np.sqrt(q / r)]])


def test_discrete_riccati_identity_and_stability(rng):
    nx, nu = 4, 2
    A = rng.standard_normal((nx, nx))
    B = rng.standard_normal((nx, nu))
    Q, R = np.diag([1.0, 2.0, 0.5, 1.0]), np.diag([0.3, 1.0])
    K, S = dlqr(A, B, Q, R)
    residual = Q + A.T @ S @ A - A.T @ S @ B @ np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A) - S
    assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(S))
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1


def test_finite_horizon_converges_to_dlqr(rng):
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005], [0.1]])
    Q, R = np.eye(2), np.array([[0.1]])
    K_inf, S_inf = dlqr(A, B, Q, R)
    Ks, Ss = finite_horizon(A, B, Q, R, np.zeros((2, 2)), N=400)
    assert Ks.shape == (400, 1, 2) and Ss.shape == (401, 2, 2)
    np.testing.assert_allclose(Ks[0], K_inf, rtol=1e-8)
    np.testing.assert_allclose(Ss[0], S_inf, rtol=1e-8)
    # Starting from S_N = S_inf the recursion stays there.
    Ks2, Ss2 = finite_horizon(A, B, Q, R, S_inf, N=5)
    np.testing.assert_allclose(Ss2, np.broadcast_to(S_inf, Ss2.shape), rtol=1e-10)


def test_finite_horizon_cost_to_go_matches_rollout(rng):
    """x0' S_0 x0 equals the summed cost of running u = -K_k x (time-varying)."""
    N, nx, nu = 30, 3, 2
    As = np.eye(nx) + 0.1 * rng.standard_normal((N, nx, nx))
    Bs = 0.1 * rng.standard_normal((N, nx, nu))
    Q, R, Qf = np.eye(nx), 0.5 * np.eye(nu), 3 * np.eye(nx)
    Ks, Ss = finite_horizon(As, Bs, Q, R, Qf)
    x = rng.standard_normal(nx)
    x0, cost = x.copy(), 0.0
    for k in range(N):
        u = -Ks[k] @ x
        cost += x @ Q @ x + u @ R @ u
        x = As[k] @ x + Bs[k] @ u
    cost += x @ Qf @ x
    np.testing.assert_allclose(x0 @ Ss[0] @ x0, cost, rtol=1e-10)


@pytest.mark.parametrize("name", ["ur5", "panda", "double_pendulum"])
def test_stabiliser_about_arm_equilibrium(arms, name):
    arm = arms[name]
    nx = arm.nq + arm.nv
    dyn = arm.discretize(0.01)
    x_g, u_g = arm.equilibrium(arm.reference_q)
    np.testing.assert_array_equal(x_g, np.r_[arm.reference_q, np.zeros(arm.nv)])
    np.testing.assert_array_equal(u_g, arm.gravity(arm.reference_q))
    st = Stabiliser(dyn, x_g, u_g, np.diag([100.0] * arm.nq + [1.0] * arm.nv), 0.01 * np.eye(arm.nu))
    assert st.Q.shape == (nx, nx) and st.dt == dyn.dt
    np.testing.assert_allclose(st.u_goal, arm.gravity(arm.reference_q))
    np.testing.assert_allclose(st.control(st.x_goal), st.u_goal)
    assert np.max(np.abs(st.closed_loop_eigenvalues())) < 1
    # The discrete model in closed loop converges from a small perturbation.
    x = st.x_goal + np.r_[0.02 * np.ones(arm.nq), np.zeros(arm.nv)]
    values = []
    for _ in range(300):
        x = dyn.step(x, st.control(x))
        values.append(st.cost_to_go(x))
    assert np.max(np.abs(x - st.x_goal)) < 1e-6
    assert np.all(np.diff(values) <= 1e-12), "the LQR value must decrease along the closed loop"


def test_discrete_design_converges_to_continuous_as_dt_shrinks(arms):
    arm = arms["double_pendulum"]
    up = arm.equilibrium([0.0, 0.0])
    # The continuous design as a reference gain only: held for 10 ms it would not hold the pendulum.
    K_c = Stabiliser(arm.discretize(0.01), *up, continuous=True, check_sampling=False).K
    errs = [np.linalg.norm(Stabiliser(arm.discretize(dt), *up).K - K_c) / np.linalg.norm(K_c) for dt in (1e-3, 1e-4)]
    assert errs[1] < errs[0] / 3 and errs[1] < 0.08, f"relative gain errors {errs}"


def test_tvlqr_along_constant_equilibrium_equals_finite_horizon(arms):
    arm = arms["double_pendulum"]
    dyn = arm.discretize(0.01)
    N = 20
    x_g, u_g = arm.equilibrium([0.0, 0.0])  # upright, held by its gravity torque (~6e-6 N·m)
    xs = np.tile(x_g, (N + 1, 1))
    us = np.tile(u_g, (N, 1))
    policy = tvlqr(dyn, xs, us, np.eye(4), np.eye(2), np.eye(4))
    A, B = dyn.derivatives(xs[0], us[0])
    Ks, _ = finite_horizon(A, B, np.eye(4), np.eye(2), np.eye(4), N=N)
    np.testing.assert_allclose(policy.Ks, Ks, rtol=1e-12)
    x = np.array([0.01, -0.01, 0, 0])
    np.testing.assert_allclose(policy.control(0, x), np.clip(u_g - Ks[0] @ x, -2, 2))
    assert policy.index(0.095) == 9 and policy.index(10.0) == N - 1


# ------------------------------------------------------------- bad input
def test_weight_not_symmetric():
    with pytest.raises(WeightError, match=r"Q: expected a symmetric matrix, but Q\[0,1\] = 1.0 != Q\[1,0\] = 0.0"):
        dlqr(np.eye(2), np.eye(2), [[1.0, 1.0], [0.0, 1.0]], np.eye(2))


def test_weight_not_psd():
    with pytest.raises(WeightError, match="Q: expected a positive semidefinite matrix, smallest eigenvalue -1"):
        dlqr(np.eye(2), np.eye(2), np.diag([1.0, -1.0]), np.eye(2))


def test_r_not_positive_definite():
    with pytest.raises(WeightError, match="R: expected a positive definite matrix, smallest eigenvalue 0"):
        lqr(np.zeros((2, 2)), np.eye(2), np.eye(2), np.diag([1.0, 0.0]))


def test_shapes_named():
    with pytest.raises(ShapeError, match=r"Q: expected \(2, 2\), got \(3, 3\)"):
        dlqr(np.eye(2), np.ones((2, 1)), np.eye(3), np.eye(1))
    with pytest.raises(ShapeError, match=r"B: expected \(2, nu\), got \(3, 1\)"):
        dlqr(np.eye(2), np.ones((3, 1)), np.eye(2), np.eye(1))
    with pytest.raises(ShapeError, match=r"R: expected \(1, 1\), got \(2, 2\)"):
        lqr(np.eye(2), np.ones((2, 1)), np.eye(2), np.eye(2))
    with pytest.raises(ShapeError, match=r"Bs: expected \(2, 1\) or \(4, 2, 1\), got \(5, 2, 1\)"):
        finite_horizon(np.zeros((4, 2, 2)), np.zeros((5, 2, 1)), np.eye(2), np.eye(1), np.eye(2))


def test_non_finite_entries():
    with pytest.raises(models.NonFiniteError, match=r"A: expected finite values, got nan at index \(0, 1\)"):
        dlqr([[1.0, np.nan], [0.0, 1.0]], np.eye(2), np.eye(2), np.eye(2))


def test_not_stabilizable_names_the_mode():
    # Second state unstable (eigenvalue 2) and not actuated.
    A = np.diag([0.5, 2.0])
    B = np.array([[1.0], [0.0]])
    with pytest.raises(NotStabilizableError, match=r"mode lambda = 2 .*eigenvector \[0\.? 1\.?\]"):
        dlqr(A, B, np.eye(2), np.eye(1))
    with pytest.raises(NotStabilizableError, match="Re"):
        lqr(np.diag([-1.0, 1.0]), B, np.eye(2), np.eye(1))


def test_goal_beyond_torque_limits_names_joint():
    arm = models.load_arm("double_pendulum", torque_limits=[0.3, 0.3])
    with pytest.raises(LimitError, match=r"holding torque of -0.7493 N·m at joint 'joint1', outside its bounds \[-0.3, 0.3\] N·m"):
        Stabiliser(arm.discretize(0.01), *arm.equilibrium([np.pi / 2, 0.0]))
    # The bounds are the dynamics': the same goal within wider ones is fine.
    Stabiliser(arm.with_torque_limits([1.0, 1.0]).discretize(0.01), *arm.equilibrium([np.pi / 2, 0.0]))


def test_check_weight_accepts_psd_singular():
    np.testing.assert_array_equal(check_weight(np.diag([1.0, 0.0]), 2, "Q", definite=False), np.diag([1.0, 0.0]))
    with pytest.raises(ValueError, match="N: expected an integer >= 1, got 0"):
        finite_horizon(np.eye(2), np.ones((2, 1)), np.eye(2), np.eye(1), np.eye(2), N=0)
    assert isinstance(scipy.linalg.solve_discrete_are, object)


# ------------------------------------ rounded weights and complex input
# CAREX example 3 (Benner, Laub & Mehrmann, "A collection of benchmark examples
# for the numerical solution of algebraic Riccati equations I: continuous-time
# case", 1995; scipy's solve_continuous_are tests): Q is printed with three
# decimals and has an eigenvalue -5.1e-4 (||Q||_2 = 6.5).
CAREX3_A = np.array([[0, 1, 0, 0], [0, -1.89, 0.39, -5.53], [0, -0.034, -2.98, 2.43],
                     [0.034, -0.0011, -0.99, -0.21]])
CAREX3_B = np.array([[0, 0], [0.36, -1.6], [-0.95, -0.032], [0.03, 0]])
CAREX3_Q = np.array([[2.313, 2.727, 0.688, 0.023], [2.727, 4.271, 1.148, 0.323],
                     [0.688, 1.148, 0.313, 0.102], [0.023, 0.323, 0.102, 0.083]])


def _zoh(A, B, dt):
    """Exact zero-order-hold discretisation (A_d, B_d) of xdot = A x + B u."""
    nx, nu = B.shape
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((nu, nx + nu))]]) * dt)
    return M[:nx, :nx], M[:nx, nx:]


def test_rounded_q_is_accepted_and_clipped():
    lo = np.linalg.eigvalsh(CAREX3_Q)[0]
    assert -6e-4 < lo < -5e-4, "the benchmark's Q is slightly indefinite"
    Qc = check_weight(CAREX3_Q, 4, "Q", definite=False)
    assert np.linalg.eigvalsh(Qc)[0] >= -1e-15
    assert np.max(np.abs(Qc - CAREX3_Q)) < 5e-4, "clipping stays within the rounding of the data"
    np.testing.assert_allclose(Qc, Qc.T, rtol=0, atol=0)


def test_rounded_q_solves_like_scipy():
    """lqr / dlqr on CAREX 3: the gains of scipy's Riccati solvers on the
    unclipped Q, up to the effect of the rounding-level clip."""
    R = np.eye(2)
    K, S = lqr(CAREX3_A, CAREX3_B, CAREX3_Q, R)
    S_scipy = scipy.linalg.solve_continuous_are(CAREX3_A, CAREX3_B, CAREX3_Q, R)
    np.testing.assert_allclose(K, CAREX3_B.T @ S_scipy, rtol=1e-3, atol=1e-4)
    assert np.all(np.linalg.eigvals(CAREX3_A - CAREX3_B @ K).real < 0)
    Ad, Bd = _zoh(CAREX3_A, CAREX3_B, 0.1)
    Kd, Sd = dlqr(Ad, Bd, CAREX3_Q, R)
    Sd_scipy = scipy.linalg.solve_discrete_are(Ad, Bd, CAREX3_Q, R)
    Kd_scipy = np.linalg.solve(R + Bd.T @ Sd_scipy @ Bd, Bd.T @ Sd_scipy @ Ad)
    np.testing.assert_allclose(Kd, Kd_scipy, rtol=1e-3, atol=1e-4)
    # The clipped Q is what the regulators use: the same gains exactly.
    Qc = check_weight(CAREX3_Q, 4, "Q", definite=False)
    np.testing.assert_array_equal(dlqr(Ad, Bd, Qc, R)[0], Kd)
    Ks, _ = finite_horizon(Ad, Bd, CAREX3_Q, R, Qc, N=3)
    np.testing.assert_array_equal(Ks, finite_horizon(Ad, Bd, Qc, R, Qc, N=3)[0])


@pytest.mark.drake
def test_rounded_q_gains_equal_drake():
    """Drake's LinearQuadraticRegulator solves CAREX 3 as given; its
    DiscreteTimeLinearQuadraticRegulator requires a PSD Q (LDLT), which the
    clipped Q is."""
    from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator, LinearQuadraticRegulator

    R = np.eye(2)
    K, S = lqr(CAREX3_A, CAREX3_B, CAREX3_Q, R)
    K_drake, _ = LinearQuadraticRegulator(CAREX3_A, CAREX3_B, CAREX3_Q, R)
    np.testing.assert_allclose(K, K_drake, rtol=1e-3, atol=1e-4)
    Qc = check_weight(CAREX3_Q, 4, "Q", definite=False)
    K_drake, S_drake = LinearQuadraticRegulator(CAREX3_A, CAREX3_B, Qc, R)
    np.testing.assert_allclose(K, K_drake, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(S, S_drake, rtol=1e-8, atol=1e-10)
    Ad, Bd = _zoh(CAREX3_A, CAREX3_B, 0.1)
    Kd, Sd = dlqr(Ad, Bd, CAREX3_Q, R)
    Kd_drake, Sd_drake = DiscreteTimeLinearQuadraticRegulator(Ad, Bd, Qc, R)
    np.testing.assert_allclose(Kd, Kd_drake, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(Sd, Sd_drake, rtol=1e-8, atol=1e-10)


def test_clearly_indefinite_q_is_still_refused():
    Q = CAREX3_Q.copy()
    Q[3, 3] -= 0.05  # smallest eigenvalue -0.044 = -7e-3 ||Q||_2, far beyond rounding
    with pytest.raises(WeightError, match=r"Q: expected a positive semidefinite matrix, smallest eigenvalue -0.0\d+ "
                                          r"\(below the rounding tolerance -0.001·‖Q‖₂ = -0.00649\)"):
        lqr(CAREX3_A, CAREX3_B, Q, np.eye(2))
    # R gets no rounding tolerance: it must be positive definite.
    with pytest.raises(WeightError, match="R: expected a positive definite matrix, smallest eigenvalue -1e-05"):
        lqr(CAREX3_A, CAREX3_B, CAREX3_Q, np.diag([1.0, -1e-5]))


@pytest.mark.parametrize("name", ["A", "B", "Q", "R"])
def test_complex_input_is_refused(name):
    args = {"A": CAREX3_A, "B": CAREX3_B, "Q": np.eye(4), "R": np.eye(2)}
    args[name] = args[name] + 1e-3j * np.ones_like(args[name])
    with pytest.raises(models.errors.DTypeError, match=rf"{name}: expected real numbers, got dtype complex128 "
                                                       r"with largest imaginary part 0.001"):
        lqr(**args)
    with pytest.raises(models.errors.DTypeError, match=rf"{name}: expected real numbers"):
        dlqr(**args)
    # A zero imaginary part is refused too: pass M.real to mean the real part.
    args[name] = args[name].real.astype(complex)
    with pytest.raises(models.errors.DTypeError, match=rf"{name}: .* largest imaginary part 0.0; pass {name}.real"):
        lqr(**args)


def test_complex_input_to_finite_horizon_is_refused():
    with pytest.raises(models.errors.DTypeError, match="As: expected real numbers"):
        finite_horizon(np.eye(2) + 0j, np.ones((2, 1)), np.eye(2), np.eye(1), np.eye(2), N=3)
    with pytest.raises(models.errors.DTypeError, match="Qf: expected real numbers"):
        finite_horizon(np.eye(2), np.ones((2, 1)), np.eye(2), np.eye(1), np.eye(2) * (1 + 1j), N=3)


# ------------------------------------------------------------ sampling check
def test_zoh_of_the_double_integrator_is_its_closed_form():
    from armstack.stack.lqr import zoh

    dt = 0.3
    Phi, Gamma = zoh([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], dt)
    np.testing.assert_allclose(Phi, [[1.0, dt], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(Gamma, [[dt**2 / 2], [dt]], atol=1e-15)


def test_a_finely_sampled_design_is_what_the_plant_sees(ur5):
    """At dt = 1 ms the design's closed-loop radius is the sampled loop's."""
    arm = ur5
    st = Stabiliser(arm.discretize(0.001), *arm.equilibrium(arm.reference_q))
    design = np.max(np.abs(st.closed_loop_eigenvalues()))
    assert st.sampling.dt_lambda < 0.01
    assert abs(st.sampling.sampled_radius - design) < 1e-4, (st.sampling, design)


def test_a_gain_that_diverges_once_held_for_dt_is_refused(ur5):
    """UR5 at dt = 0.5 s: the design claims radius 0.73, the gain held for
    0.5 s on the continuous arm has radius 2.0 (the loop ends tens of rad off)."""
    from armstack.models.errors import ParameterError

    arm = ur5
    goal = arm.equilibrium(arm.reference_q)
    with pytest.raises(ParameterError, match=r"dt: 0.5 s is too coarse for this LQR: .*spectral radius of the "
                                             r"sampled loop 1\.99[0-9]* >= 1, the design claims 0\.73"):
        Stabiliser(arm.discretize(0.5), *goal)
    st = Stabiliser(arm.discretize(0.5), *goal, check_sampling=False)  # on the discrete model itself: fine
    assert st.sampling is None and np.max(np.abs(st.closed_loop_eigenvalues())) < 0.74


def test_a_coarse_dt_for_the_fastest_mode_warns(double_pendulum):
    """The upright double pendulum (fastest mode 19.9 1/s) at dt = 0.5 s: the
    sampled loop still converges, at radius 0.99, not the design's 0.61."""
    import warnings

    from armstack.stack.lqr import MAX_DT_LAMBDA, CoarseSamplingWarning

    arm = double_pendulum
    up = arm.equilibrium([np.pi, 0.0])
    with pytest.warns(CoarseSamplingWarning, match=r"dt = 0.5 s is coarse .* dt·\|lambda\| = 9\.9[0-9]* > 1.*"
                                                   r"radius is 0\.99[0-9]* \(the design claims 0\.60"):
        st = Stabiliser(arm.discretize(0.5), *up)
    assert st.sampling.dt_lambda > MAX_DT_LAMBDA and 0.99 < st.sampling.sampled_radius < 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fine = Stabiliser(arm.discretize(0.5 / MAX_DT_LAMBDA / 20), *up)  # dt |lambda| = 0.5
    assert fine.sampling.dt_lambda < MAX_DT_LAMBDA


# ------------------------------------------------------------- closed-loop check
def _drake_undetectable_12x12():
    """Drake's must-refuse CARE case (continuous_algebraic_riccati_equation_test.cc,
    RobotLocomotion/drake#19191): (A, Q) not detectable, modes on the imaginary axis."""
    A = np.zeros((12, 12))
    A[:6, 6:] = np.eye(6)
    A[6, 0], A[6, 4], A[7, 5] = -12.0, 9.0, -9.0
    B = np.zeros((12, 4))
    B[8:] = [[1, 1, 1, 1], [7, -7, 7, -7], [-59, 0, 59, 0], [0, 99, 0, -99]]
    Q = np.zeros((12, 12))
    Q[0, 0] = Q[1, 1] = Q[2, 2] = 10.0
    return A, B, Q, np.eye(4)


def test_an_undetectable_pair_is_refused_by_its_closed_loop():
    # scipy's solver fails on it or returns a "solution" keeping the modes at 0, by
    # rounding (LAPACK build, CPU): either way the design is refused naming the cause
    with pytest.raises(NotStabilizableError, match=r"Re\(lambda\).*detectable"):
        lqr(*_drake_undetectable_12x12())
    # the double integrator with only its velocity weighed: the position mode stays at 0
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    with pytest.raises(NotStabilizableError, match=r"Re\(lambda\) = 0"):
        lqr(A, B, np.diag([0.0, 1.0]), np.eye(1))
    # its discretisation: the position mode stays at lambda = 1
    Ad, Bd = np.eye(2) + 0.1 * A, np.array([[0.005], [0.1]])
    with pytest.raises(NotStabilizableError, match=r"\|lambda\| = 1"):
        dlqr(Ad, Bd, np.diag([0.0, 1.0]), np.eye(1))


def test_a_failed_riccati_solve_names_the_undetectable_boundary_mode():
    from armstack.stack.riccati import check_detectable, riccati
    A, B, Q, R = _drake_undetectable_12x12()
    # at lambda = 0 the position 3 is a mode Q does not weigh (4 and 5 are moved by A); +-i sqrt(12) are weighed
    with pytest.raises(NotStabilizableError,
                       match=r"lambda = 0\+0j of A \(Re\(lambda\) = 0.*eigenvector \[0\., 0\., 0\., 1\., (0\., ){7}0\.\] is not weighed"):
        check_detectable(A, Q, discrete=False)
    Q_all = np.diag([10.0] * 6 + [0.0] * 6)
    check_detectable(A, Q_all, discrete=False)
    np.testing.assert_allclose(riccati(A, B, Q_all, R, discrete=False),
                               scipy.linalg.solve_continuous_are(A, B, Q_all, R))
    # the double integrator's discretisation: lambda = 1 twice (defective), position unweighed
    Ad = np.array([[1.0, 0.1], [0.0, 1.0]])
    with pytest.raises(NotStabilizableError, match=r"\|lambda\| = 1"):
        check_detectable(Ad, np.diag([0.0, 1.0]), discrete=True)
    check_detectable(Ad, np.diag([1.0, 0.0]), discrete=True)  # the position seen: detectable
    # off the boundary, an unobservable mode (lambda = 1, continuous) is not the solver's problem
    check_detectable(np.array([[1.0, 2], [0, 2]]), np.diag([0.0, 1]), discrete=False)


def test_detectable_and_marginal_but_stable_designs_are_kept():
    # Drake's detectable-not-observable case (drake#19222) and its undetectable mode off the axis
    A = np.array([[0.0, 1, 0], [0, 0, 1], [-1, -1, -1]])
    K, _ = lqr(A, np.array([[0.0], [0], [1]]), np.array([[1.0, 1, 0], [1, 1, 0], [0, 0, 0]]), np.eye(1))
    assert np.max(np.linalg.eigvals(A - np.array([[0.0], [0], [1]]) @ K).real) < 0
    A2, B2 = np.array([[1.0, 2], [0, 2]]), np.array([[1.0], [1]])
    K2, _ = lqr(A2, B2, np.diag([0.0, 1]), np.eye(1))
    assert np.max(np.linalg.eigvals(A2 - B2 @ K2).real) < 0
    # a barely weighed integrator: closed loop at -1e-6, slow but strictly stable at its own scale
    K3, _ = lqr([[0.0]], [[1.0]], [[1e-12]], [[1.0]])
    np.testing.assert_allclose(K3, [[1e-6]], rtol=1e-8)
    # a discrete design at dt = 1e-4: |lambda| = 1 - 1e-4 or so
    Ad, Bd = np.array([[1.0, 1e-4], [0, 1]]), np.array([[5e-9], [1e-4]])
    Kd, _ = dlqr(Ad, Bd, np.eye(2), np.eye(1))
    assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ Kd))) < 1


# ------------------------------------------------------------- goals that are not equilibria
@pytest.fixture(scope="module")
def acrobot():
    return models.load_arm("acrobot")


def test_a_goal_that_is_no_equilibrium_is_refused_naming_the_joints(arms, acrobot):
    """On the acrobot (elbow-only) q = (0.5, 0) is no equilibrium (gravity loads the shoulder):
    the stabiliser, the MPC and the nonlinear MPC refuse it, naming the shoulder's velocity."""
    from armstack.errors import EquilibriumError
    from armstack.stack.mpc import MPC
    from armstack.stack.nmpc import NonlinearMPC

    arm = acrobot
    dyn = arm.discretize(0.01)
    with pytest.raises(ActuationError, match="shoulder"):
        arm.equilibrium([0.5, 0.0])
    match = r"no equilibrium of the model: one step of dt = 0.01 s changes v\['elbow'\] by 0.07071 .*v\['shoulder'\]"
    with pytest.raises(EquilibriumError, match=match):
        Stabiliser(dyn, [0.5, 0, 0, 0], [0.0], np.eye(4), np.eye(1))
    with pytest.raises(EquilibriumError, match=match):
        MPC(dyn, N=10, Q=np.eye(4), R=np.eye(1), x_goal=[0.5, 0, 0, 0])
    with pytest.raises(EquilibriumError, match=match):
        NonlinearMPC(dyn, N=10, Q=np.eye(4), R=np.eye(1), x_goal=[0.5, 0, 0, 0], u_goal=[0.0])
    # a fully actuated arm without its holding torque
    ur5 = arms["ur5"]
    x_g, u_g = ur5.equilibrium(ur5.reference_q)
    with pytest.raises(EquilibriumError, match=r"v\['shoulder_lift_joint'\]"):
        Stabiliser(ur5.discretize(0.01), x_g, np.zeros(6))
    # a state with a velocity is no equilibrium either
    with pytest.raises(EquilibriumError, match=r"changes q\['elbow_joint'\] by 0.0009996 "):
        MPC(ur5.discretize(0.01), N=5, Q=np.eye(12), R=np.eye(6), x_goal=x_g + np.r_[np.zeros(8), 0.1, 0, 0, 0],
            u_goal=u_g)


@pytest.mark.parametrize("name, q", [("ur5", None), ("panda", None), ("double_pendulum", (0.0, 0.0)),
                                     ("acrobot", (0.0, 0.0))])
def test_the_tasks_goals_are_equilibria(arms, acrobot, name, q):
    from armstack.stack.lqr import check_equilibrium
    from armstack.stack.mpc import MPC

    arm = acrobot if name == "acrobot" else arms[name]
    x_g, u_g = arm.equilibrium(arm.reference_q if q is None else q)
    for dt in (0.01, 1e-3):
        dyn = arm.discretize(dt)
        check_equilibrium(dyn, x_g, u_g)
        MPC(dyn, N=5, Q=np.eye(dyn.nx), R=np.eye(dyn.nu), x_goal=x_g, u_goal=u_g)
    unicycle = models.Unicycle(0.05)
    check_equilibrium(unicycle, [1.5, -0.5, 0.3], [0.0, 0.0])


# ------------------------------------------------------------- plans that break the dynamics
def test_tvlqr_refuses_a_plan_that_breaks_the_dynamics(ur5):
    """q held with zero torque under gravity is no plan of the model: the worst knot is named."""
    from armstack.errors import DefectError

    dyn = ur5.discretize(0.01)
    N = 20
    xs = np.tile(np.r_[ur5.reference_q, np.zeros(6)], (N + 1, 1))
    us = np.zeros((N, 6))
    with pytest.raises(DefectError, match=r"the plan breaks the dynamics: the worst knot k = 0 has defect .*"
                                          r"v\['wrist_1_joint'\] -0.2445.*20 of 20 knots exceed"):
        tvlqr(dyn, xs, us, np.eye(12), np.eye(6), np.eye(12))
    # one bad knot in an otherwise exact rollout
    x_g, u_g = ur5.equilibrium(ur5.reference_q)
    us = np.tile(u_g, (N, 1)) + 0.5
    xs = dyn.rollout(x_g, us)
    tvlqr(dyn, xs, us, np.eye(12), np.eye(6), np.eye(12))
    xs[7, 3] += 1e-3
    with pytest.raises(DefectError, match=r"worst knot k = [67] has defect .*q\['wrist_1_joint'\] -?0.001.*2 of 20 knots"):
        tvlqr(dyn, xs, us, np.eye(12), np.eye(6), np.eye(12))


def test_tvlqr_takes_ilqr_plans(arms, acrobot):
    """iLQR's plans are rollouts of the model: defects at rounding level (the swing-ups, a reach,
    the unicycle), far inside the tolerance."""
    from armstack.stack.ilqr import solve
    from armstack.stack.lqr import check_defects
    from armstack.stack.problem import reach_problem, swingup_problem, unicycle_problem

    ur5 = arms["ur5"]
    unicycle = models.Unicycle(0.05)
    problems = [swingup_problem(arms["double_pendulum"].discretize(0.01), N=100),
                swingup_problem(acrobot.discretize(0.01), N=100),
                reach_problem(ur5.discretize(0.01), ur5.frame_position(ur5.reference_q) + [0.05, 0.0, -0.05], N=30),
                unicycle_problem(unicycle, np.zeros(3), (1.0, 0.5, 0.0), N=40)]
    for problem in problems:
        plan = solve(problem, maxiter=20)
        dyn = problem.dynamics
        defects = check_defects(dyn, plan.xs, plan.us)
        assert np.max(np.abs(defects)) < 1e-12 * max(1.0, np.max(np.abs(plan.xs))), problem.name
        nx, nu = dyn.nx, dyn.nu
        policy = tvlqr(dyn, plan.xs, plan.us, np.eye(nx), np.eye(nu), np.eye(nx))
        assert policy.Ks.shape == (len(plan.us), nu, nx)


def test_a_sample_period_too_small_for_a_discrete_design_is_named(ur5):
    """dt = 1e-9 s: not "not stabilisable" but a sample period below the design's range."""
    x_g, u_g = ur5.equilibrium(ur5.reference_q)
    with pytest.raises(ParameterError, match=r"dt: 1e-09 s is too small for a discrete LQR design.*"
                                             r"expected dt >= 2.23e-08 s \(and <= .* s"):
        Stabiliser(ur5.discretize(1e-9), x_g, u_g)
    Stabiliser(ur5.discretize(1e-7), x_g, u_g)  # still a design
    Stabiliser(ur5.discretize(1e-9), x_g, u_g, continuous=True)  # the continuous design has no such limit
