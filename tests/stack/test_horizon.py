"""stack.horizon and the stack.qp seam: the horizon problem is one frozen,
checked record; MPC and NonlinearMPC implement the RecedingHorizon protocol
MPCController depends on; solver options are typed records; and another QP
solver plugs in through ``register_backend`` without touching ``MPC.update``
(a bounded least-squares backend on the condensed QP gives the dense
backend's u)."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from armstack.models import UnknownNameError
from armstack.stack.horizon import HorizonProblem, RecedingHorizon, StepInfo, horizon_problem
from armstack.stack.mpc import MPC
from armstack.stack.nmpc import NonlinearMPC
from armstack.stack.qp import (OSQP_DEFAULTS, DenseOptions, MPCMemory, OSQPOptions, StepResult, bound_activity,
                               condense, register_backend, unregister_backend)


@pytest.mark.parametrize("make", [lambda s: MPC(s["dyn"], **s["spec"]),
                                  lambda s: MPC(s["dyn"], mode="ltv", backend="osqp", **s["spec"]),
                                  lambda s: NonlinearMPC(s["dyn"], **s["spec"])], ids=["mpc", "mpc_osqp", "nmpc"])
def test_both_controllers_implement_the_receding_horizon_protocol(ur5_regulation, make):
    ctrl = make(ur5_regulation)
    assert isinstance(ctrl, RecedingHorizon)
    assert isinstance(ctrl.horizon, HorizonProblem)
    memory = ctrl.initial_memory()
    v = ctrl.pack_memory(memory)
    assert v.shape == (ctrl.memory_size,)
    u, info, memory = ctrl.update(ctrl.unpack_memory(v), ur5_regulation["x0"], workspace=ctrl.make_workspace())
    assert isinstance(info, StepInfo) and info.status == "solved" and not info.fallback
    assert u.shape == (ctrl.nu,) and ctrl.predicted_state(1, memory).shape == (ctrl.nx,)


def test_the_horizon_problem_is_checked_once_and_frozen(ur5_regulation):
    s = ur5_regulation
    pb = horizon_problem(s["dyn"], **s["spec"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        pb.N = 3
    mpc = MPC(s["dyn"], **s["spec"])
    np.testing.assert_array_equal(mpc.horizon.P, pb.P)
    assert mpc.horizon.layout.nz == mpc.nz and mpc.backend == "dense"  # "auto" at this size
    with pytest.raises(UnknownNameError, match="mode: unknown value 'nonlinear'"):
        MPC(s["dyn"], mode="nonlinear", **s["spec"])


def test_solver_options_are_records_and_unknown_keys_name_the_valid_ones(ur5_regulation):
    assert OSQP_DEFAULTS.settings() == dict(verbose=False, eps_abs=1e-7, eps_rel=1e-7, polishing=True,
                                            warm_starting=True, max_iter=20000)
    assert OSQPOptions.from_dict({"max_iter": 5}).settings()["max_iter"] == 5
    with pytest.raises(UnknownNameError, match="osqp_settings key: unknown value 'eps'; expected one of 'verbose'"):
        OSQPOptions.from_dict({"eps": 1e-3})
    with pytest.raises(ValueError, match=r"DenseOptions.max_iter"):
        DenseOptions(max_iter=0)
    s = ur5_regulation
    a = MPC(s["dyn"], backend="dense", dense_settings=DenseOptions(max_iter=50), **s["spec"])
    b = MPC(s["dyn"], backend="dense", dense_settings={"max_iter": 50}, **s["spec"])
    assert a.dense_options == b.dense_options == DenseOptions(max_iter=50)
    np.testing.assert_array_equal(a.control(s["x0"])[0], b.control(s["x0"])[0])


class _Scratch:
    """The workspace of the least-squares backend: nothing but what MPC.update reads."""

    def __init__(self):
        self.memory = self.lin = self.rows_cache = None

    def follow(self, memory):
        pass


class BoundedLeastSquares:
    """A QP backend in a few lines: the condensed QP of torque-bounded problems
    (no state limits or constraint rows), 1/2 U'HU + g'U = 1/2 |L'U + L^-1 g|^2 + const
    with H = LL', solved by scipy's bounded-variable least squares."""

    name, n_con, rho0 = "bvls", 0, 0.0

    def __init__(self, problem, options=()):
        assert not problem.has_limits and not problem.n_c
        self.pb = problem
        self.default_workspace = self.make_workspace()

    def make_workspace(self):
        return _Scratch()

    def load_dynamics(self, ws, lin):
        ws.lin = lin

    def row_name(self, i):
        return f"row {i}"

    def solve_step(self, ws, memory, x, lin, xs_ref, us_ref, rejected, rows):
        pb = self.pb
        N, nx, nu = pb.N, pb.nx, pb.nu
        As, Bs = (pb.A0, pb.B0) if lin.ab is None else (lin.As, lin.Bs)
        As, Bs = np.broadcast_to(As, (N, nx, nx)), np.broadcast_to(Bs, (N, nx, nu))
        c = condense(As, Bs, pb.Q, pb.R, pb.P, x0=x - lin.xbar[0], cs=lin.c, rx=xs_ref - lin.xbar,
                     ru=us_ref - lin.ubar)
        L = np.linalg.cholesky(c.H)
        lo, hi = (pb.u_lower - lin.ubar).ravel(), (pb.u_upper - lin.ubar).ravel()
        fit = scipy.optimize.lsq_linear(L.T, -scipy.linalg.solve_triangular(L, c.g, lower=True), bounds=(lo, hi),
                                        method="bvls", tol=1e-14)
        U = np.clip(fit.x, lo, hi)
        X = (c.Su @ U).reshape(N, nx) + c.xf[1:]
        z = np.concatenate((c.xf[0], X.ravel(), U))
        active = int(np.count_nonzero(bound_activity(U, lo, hi)))
        return StepResult(status="solved", ok=fit.success, z=z, y=np.zeros(0), iterations=int(fit.nit),
                          objective=float(0.5 * U @ c.H @ U + c.g @ U), active=(active, 0))


@pytest.fixture
def bvls_backend():
    register_backend("bvls", BoundedLeastSquares)
    yield "bvls"
    unregister_backend("bvls")


@pytest.mark.parametrize("mode", ["lti", "ltv"])
def test_a_registered_backend_plugs_into_mpc_update(ur5_regulation, bvls_backend, mode):
    """A closed loop from 1 rad off the goal, torque bounds active on most steps: the same u as "dense"."""
    s = ur5_regulation
    spec = dict(s["spec"], Q=1e3 * s["spec"]["Q"])
    ours, dense = MPC(s["dyn"], backend=bvls_backend, mode=mode, **spec), MPC(s["dyn"], backend="dense", mode=mode,
                                                                             **spec)
    assert ours.backend == "bvls" and isinstance(ours.memory, MPCMemory)
    x, active = s["x_g"] + np.r_[1.0 * np.ones(6), np.zeros(6)], 0
    for _ in range(15):
        u, info = ours.control(x)
        u_dense, info_dense = dense.control(x)
        assert info.backend == "bvls" and not info.fallback
        np.testing.assert_allclose(u, u_dense, atol=1e-6, err_msg=f"x = {x.tolist()}")
        assert info.active_torque_rows == info_dense.active_torque_rows
        active += info.bound_active
        x = s["dyn"].step(x, u)
    assert active >= 3, "the loop should run into the torque bounds"
