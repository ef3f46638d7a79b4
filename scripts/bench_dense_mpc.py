"""Benchmark the condensed dense MPC QP (``stack.qp``, DAQP) against raw solver calls.

For each arm (default UR5 and Panda) and horizon (default 10, 20, 40) the
torque-limited MPC problem Q = diag(100 I, I), R = 0.01 I (``--q-position``,
``--r-weight``), P from the DARE at
the reference posture, hard torque bounds about the gravity torque, is run in
closed loop on the discrete model from a perturbed start (the torque bounds
are active in the first steps), with the dense QP, in two modes:

  lti  linearised once at the goal; each step loads x0 only;
  ltv  re-linearised at every step about the shifted previous solution
       (the A_k, B_k, c_k of that trajectory; the bounds and references in
       its deviations), so each step condenses and factorises anew.

Per step it reports (median and p99, ms): the dense step (``DenseQP.update``
+ ``solve``), its condensing part and its solver part (DAQP's calls); then,
replayed on the very same per-step data, the raw solver calls:

  daqp_stateless  ``daqp.solve(H, g, ...)`` on the condensed H, g (DAQP
                  factorises H itself; the call of a plain condensed MPC);
  daqp_model      a ``daqp.Model`` set up once, ``update`` + ``solve`` per step
                  (LTV: with the new H) -- the warm DAQP call alone;
  osqp            the sparse states-and-controls QP of ``stack.mpc`` with its
                  settings (eps 1e-7, polishing, warm start from the shifted
                  solution): ``update`` (LTV: also the matrix values) + ``solve``,
                  wall time and OSQP's own solve + polish time;

and the ratios of the dense step to each.  The LTV linearisation itself
(``derivatives_along`` and the N model steps for c_k) is timed apart: it is
the MPC's, the same for either backend.

``--crossover`` instead sweeps longer horizons, with and without soft joint
limits (every position and a +-1 rad/s velocity bound at every knot), timing
the dense step against the OSQP step, the measurement behind the "auto" rule
of ``stack.qp``.

Prints one JSON object.  Timings are wall-clock on this machine: run it on an
otherwise idle machine (and OPENBLAS_NUM_THREADS=1 when other jobs share it).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from armstack import models
from armstack.experiments.report import print_verdict, verdict
from armstack.stack import dlqr
from armstack.stack.qp import OSQP_DEFAULTS, DenseQP, condense

try:
    from armstack.experiments import cli
except ImportError:  # older layout
    from armstack.systems import cli

OSQP_SETTINGS = OSQP_DEFAULTS.settings()  # the MPC's sparse backend's settings


def _stats(seconds) -> dict:
    a = np.asarray(seconds, dtype=float) * 1e3
    return {"median": round(float(np.median(a)), 4), "p99": round(float(np.percentile(a, 99)), 4)}


class Problem:
    """The benchmark problem of one arm and horizon."""

    def __init__(self, arm, N: int, limits: bool, q_position: float = 100.0, r_weight: float = 0.01):
        self.arm, self.N = arm, N
        self.dyn = arm.discretize(0.01)
        self.x_g, self.u_g = arm.equilibrium(arm.reference_q)
        self.A, self.B = self.dyn.derivatives(self.x_g, self.u_g)
        self.nx, self.nu = self.dyn.nx, self.dyn.nu
        self.Q = np.diag(np.r_[q_position * np.ones(arm.nq), np.ones(arm.nv)])
        self.R = r_weight * np.eye(arm.nu)
        self.K, self.P = dlqr(self.A, self.B, self.Q, self.R)
        if limits:
            v = np.minimum(arm.velocity_limits, 1.0)
            self.x_lower, self.x_upper = np.r_[arm.position_lower, -v], np.r_[arm.position_upper, v]
        else:
            self.x_lower = self.x_upper = None


# ----------------------------------------------------------------- dense
def closed_loop(pb: Problem, mode: str, steps: int, seed: int) -> tuple[dict, list]:
    """The dense QP in closed loop; returns (timings, per-step data for the replays)."""
    N, nx, nu, dyn = pb.N, pb.nx, pb.nu, pb.dyn
    xbar, ubar = np.tile(pb.x_g, (N + 1, 1)), np.tile(pb.u_g, (N, 1))
    lim = pb.x_lower is not None
    qp = DenseQP(N=N, Q=pb.Q, R=pb.R, P=pb.P, A=pb.A, B=pb.B, mode=mode,
                 u_lower=dyn.u_lower - pb.u_g, u_upper=dyn.u_upper - pb.u_g,
                 x_lower=pb.x_lower - pb.x_g if lim else None, x_upper=pb.x_upper - pb.x_g if lim else None)
    rng = np.random.default_rng(seed)
    x = pb.x_g + np.r_[1.0 * rng.uniform(-1, 1, pb.arm.nq), np.zeros(pb.arm.nv)]
    As, Bs, cs = np.broadcast_to(pb.A, (N, nx, nx)), np.broadcast_to(pb.B, (N, nx, nu)), np.zeros((N, nx))
    step_t, cond_t, solve_t, lin_t, iters, data = [], [], [], [], [], []
    failures = 0
    for _ in range(steps):
        if mode == "ltv":
            t0 = time.perf_counter()
            As, Bs = dyn.derivatives_along(xbar, ubar)
            cs = np.array([dyn.step(xbar[k], ubar[k]) for k in range(N)]) - xbar[1:]
            lin_t.append(time.perf_counter() - t0)
        step = dict(x0=x - xbar[0], rx=pb.x_g - xbar, ru=pb.u_g - ubar, u_lower=dyn.u_lower - ubar,
                    u_upper=dyn.u_upper - ubar)
        if lim:
            step.update(x_lower=pb.x_lower - xbar[1:], x_upper=pb.x_upper - xbar[1:])
        if mode == "ltv":
            step.update(As=As, Bs=Bs, cs=cs)
        t0 = time.perf_counter()
        if mode == "lti":
            qp.update(step["x0"])  # regulation to the goal: everything else is the setup's
        else:
            qp.update(step["x0"], rx=step["rx"], ru=step["ru"], u_lower=step["u_lower"],
                      u_upper=step["u_upper"], x_lower=step.get("x_lower"), x_upper=step.get("x_upper"),
                      As=As, Bs=Bs, cs=cs)
        sol = qp.solve()
        step_t.append(time.perf_counter() - t0)
        cond_t.append(sol.condense_time_s)
        solve_t.append(sol.solve_time_s)
        iters.append(sol.iterations)
        step.update(As=np.array(As), Bs=np.array(Bs), cs=np.array(cs), xbar=xbar, ubar=ubar, du=sol.du,
                    dx=sol.dx)
        data.append(step)
        if sol.solved:
            u = np.clip(ubar[0] + sol.du[0], dyn.u_lower, dyn.u_upper)
            if mode == "ltv":
                X, U = xbar + sol.dx, ubar + sol.du
                xbar = np.vstack((X[1:], X[-1:]))
                ubar = np.clip(np.vstack((U[1:], U[-1:])), dyn.u_lower, dyn.u_upper)
        else:
            failures += 1
            u = np.clip(pb.u_g - pb.K @ (x - pb.x_g), dyn.u_lower, dyn.u_upper)
        x = dyn.step(x, u)
    out = {"step_ms": _stats(step_t), "condense_ms": _stats(cond_t), "solver_ms": _stats(solve_t),
           "iterations_median": float(np.median(iters)), "iterations_max": int(max(iters)),
           "failures": failures, "final_error_rad": float(np.max(np.abs(x - pb.x_g)[: pb.arm.nq]))}
    if lin_t:
        out["linearise_ms"] = _stats(lin_t)
    return out, data


# ------------------------------------------------------------- raw calls
def _dense_rows(pb: Problem, c, step):
    """Constraint rows of the condensed QP in U: (A [m_x, n], upper [m], lower [m], sense [m])."""
    N, nx = pb.N, pb.nx
    up, lo = [np.asarray(step["u_upper"], float).ravel()], [np.asarray(step["u_lower"], float).ravel()]
    if pb.x_lower is None:
        return np.zeros((0, N * pb.nu)), up[0], lo[0], np.zeros(N * pb.nu, dtype=np.intc)
    sel = np.flatnonzero(np.isfinite(np.broadcast_to(step["x_lower"], (N, nx)).ravel())
                         | np.isfinite(np.broadcast_to(step["x_upper"], (N, nx)).ravel()))
    xf = c.xf[1:].ravel()[sel]
    up.append(np.broadcast_to(step["x_upper"], (N, nx)).ravel()[sel] - xf)
    lo.append(np.broadcast_to(step["x_lower"], (N, nx)).ravel()[sel] - xf)
    sense = np.r_[np.zeros(N * pb.nu), 8 * np.ones(len(sel))].astype(np.intc)
    return (np.ascontiguousarray(c.Su[sel]), np.minimum(np.concatenate(up), 1e30),
            np.maximum(np.concatenate(lo), -1e30), sense)


def raw_daqp(pb: Problem, mode: str, data: list) -> dict:
    """DAQP alone on each step's condensed QP: stateless calls and one warm Model."""
    pre = []
    for step in data:
        c = condense(step["As"], step["Bs"], pb.Q, pb.R, pb.P, x0=step["x0"], cs=step["cs"], rx=step["rx"],
                     ru=step["ru"])
        pre.append((np.ascontiguousarray(c.H), c.g, *_dense_rows(pb, c, step)))
    out = {}
    if pb.x_lower is None:  # daqp.solve has no per-row soft weights: torque bounds only
        t, err = [], 0.0
        for (H, g, A, up, lo, sense), step in zip(pre, data):
            t0 = time.perf_counter()
            U, _, flag, _ = daqp.solve(H, g, A, up, lo, sense)
            t.append(time.perf_counter() - t0)
            err = max(err, float(np.abs(U[: pb.nu] - step["du"][0]).max()))
        out["daqp_stateless_ms"] = _stats(t)
        out["daqp_stateless_du0_vs_dense"] = err
    H, g, A, up, lo, sense = pre[0]
    model = daqp.Model()
    model.setup(H, g, A, up, lo, sense)
    if pb.x_lower is not None:
        m = len(up)
        model.soft_weights(rho_l=np.full(m, 1e-4), rho_u=np.full(m, 1e-4), w_l=np.full(m, 1e3),
                           w_u=np.full(m, 1e3))
    t, err = [], 0.0
    for (H, g, A, up, lo, _), step in zip(pre, data):
        kw = dict(f=g, bupper=up, blower=lo)
        if mode == "ltv":
            kw["H"] = H
            if len(A):
                kw["A"] = A
        t0 = time.perf_counter()
        model.update(**kw)
        U, _, flag, _ = model.solve()
        t.append(time.perf_counter() - t0)
        err = max(err, float(np.abs(U[: pb.nu] - step["du"][0]).max()))
    out["daqp_model_ms"] = _stats(t)
    out["daqp_model_du0_vs_dense"] = err
    return out


class SparseQP:
    """The sparse QP of ``stack.mpc`` (z = [dx_0..dx_N | du | s]) on OSQP, set up once."""

    def __init__(self, pb: Problem, step):
        N, nx, nu = pb.N, pb.nx, pb.nu
        self.pb, self.nX, self.nU = pb, (N + 1) * nx, N * nu
        self.nS = N * nx if pb.x_lower is not None else 0
        nz = self.nX + self.nU + self.nS
        blocks = [sp.kron(sp.eye(N), pb.Q), pb.P, sp.kron(sp.eye(N), pb.R)]
        blocks += [1e4 * sp.eye(self.nS)] if self.nS else []
        Pm = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
        # Every entry of the (A_k, B_k) blocks is structural (ones), as in stack.mpc.
        Ax = (sp.kron(sp.diags(np.r_[1.0, -np.ones(N)]), sp.eye(nx))
              + sp.kron(sp.eye(N + 1, k=-1), np.ones((nx, nx))))
        Bu = sp.kron(sp.vstack([sp.csr_matrix((1, N)), sp.eye(N)]), np.ones((nx, nu)))
        rows = [sp.hstack([Ax, Bu, sp.csr_matrix((self.nX, self.nS))]),
                sp.hstack([sp.csr_matrix((self.nU, self.nX)), sp.eye(self.nU),
                           sp.csr_matrix((self.nU, self.nS))])]
        if self.nS:
            Xk = sp.hstack([sp.csr_matrix((N * nx, nx)), sp.eye(N * nx), sp.csr_matrix((N * nx, self.nU))])
            S = sp.eye(self.nS)
            rows += [sp.hstack([Xk, S]), sp.hstack([Xk, -S]),
                     sp.hstack([sp.csr_matrix((self.nS, self.nX + self.nU)), S])]
        self.Amat = sp.vstack(rows, format="csc")
        self.Amat.sort_indices()
        n_con = self.Amat.shape[0]
        cols = np.repeat(np.arange(nz), np.diff(self.Amat.indptr))
        keys = cols * n_con + self.Amat.indices
        row = nx + np.arange(N)[:, None, None] * nx + np.arange(nx)[None, :, None]
        col_A = np.arange(N)[:, None, None] * nx + np.arange(nx)[None, None, :]
        col_B = self.nX + np.arange(N)[:, None, None] * nu + np.arange(nu)[None, None, :]
        self.A_pos = np.searchsorted(keys, col_A * n_con + row).reshape(N, nx * nx)
        self.B_pos = np.searchsorted(keys, col_B * n_con + row).reshape(N, nx * nu)
        self.data = self.Amat.data.copy()
        self.data[self.A_pos] = step["As"].reshape(N, -1)
        self.data[self.B_pos] = step["Bs"].reshape(N, -1)
        A = sp.csc_matrix((self.data, self.Amat.indices, self.Amat.indptr), shape=self.Amat.shape)
        q, lo, up = self.vectors(step)
        self.solver = osqp.OSQP()
        self.solver.setup(Pm, q, A, lo, up, **OSQP_SETTINGS)
        self.z = None

    def vectors(self, step):
        pb, N, nx = self.pb, self.pb.N, self.pb.nx
        rx, ru = step["rx"], step["ru"]
        q = np.concatenate(((-(rx[:N] @ pb.Q)).ravel(), -(pb.P @ rx[N]), (-(ru @ pb.R)).ravel(),
                            1e3 * np.ones(self.nS)))
        lo = [step["x0"], -step["cs"].ravel(), np.asarray(step["u_lower"]).ravel()]
        up = [step["x0"], -step["cs"].ravel(), np.asarray(step["u_upper"]).ravel()]
        if self.nS:
            xl = np.broadcast_to(step["x_lower"], (N, nx)).ravel()
            xh = np.broadcast_to(step["x_upper"], (N, nx)).ravel()
            inf = np.full(self.nS, np.inf)
            lo += [xl, -inf, np.zeros(self.nS)]
            up += [inf, xh, inf]
        return q, np.concatenate(lo), np.concatenate(up)

    def shift(self, z):
        N, nx, nu = self.pb.N, self.pb.nx, self.pb.nu
        X, U = z[: self.nX].reshape(N + 1, nx), z[self.nX : self.nX + self.nU].reshape(N, nu)
        parts = [np.vstack((X[1:], X[-1:])).ravel(), np.vstack((U[1:], U[-1:])).ravel()]
        if self.nS:
            S = z[self.nX + self.nU :].reshape(N, nx)
            parts.append(np.vstack((S[1:], S[-1:])).ravel())
        return np.concatenate(parts)


def raw_osqp(pb: Problem, mode: str, data: list) -> dict:
    """OSQP on each step's sparse QP: update, warm start from the shifted solution, solve."""
    N = pb.N
    qp = SparseQP(pb, data[0])
    pre = [qp.vectors(step) for step in data]
    wall, own, iters, err, unsolved = [], [], [], 0.0, 0
    for (q, lo, up), step in zip(pre, data):
        t0 = time.perf_counter()
        if mode == "ltv":
            qp.data[qp.A_pos] = step["As"].reshape(N, -1)
            qp.data[qp.B_pos] = step["Bs"].reshape(N, -1)
            qp.solver.update(Ax=qp.data)
        qp.solver.update(q=q, l=lo, u=up)
        if qp.z is not None:
            qp.solver.warm_start(x=qp.shift(qp.z))
        res = qp.solver.solve(raise_error=False)
        wall.append(time.perf_counter() - t0)
        own.append(res.info.solve_time + (res.info.polish_time or 0.0))
        iters.append(res.info.iter)
        if res.info.status == "solved":
            qp.z = res.x
            err = max(err, float(np.abs(res.x[qp.nX : qp.nX + pb.nu] - step["du"][0]).max()))
        else:
            unsolved += 1
    return {"osqp_step_ms": _stats(wall), "osqp_solve_ms": _stats(own),
            "osqp_iterations_median": float(np.median(iters)), "osqp_unsolved": unsolved,
            "osqp_du0_vs_dense": err}


# ------------------------------------------------------------------ runs
@contextlib.contextmanager
def c_stdout_to_stderr():
    """Send what C code prints to stdout to stderr meanwhile: OSQP 1.x prints "Polishing
    not needed ..." with verbose=False, which would break the JSON on stdout."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def run(arm, N: int, mode: str, steps: int, seed: int, limits: bool = False, raw: bool = True,
        q_position: float = 100.0, r_weight: float = 0.01) -> dict:
    pb = Problem(arm, N, limits, q_position, r_weight)
    dense, data = closed_loop(pb, mode, steps, seed)
    out = {"robot": arm.name, "horizon": N, "controls": N * pb.nu, "mode": mode,
           "state_rows": N * pb.nx if limits else 0, "dense": dense}
    if raw:
        out.update(raw_daqp(pb, mode, data))
    out.update(raw_osqp(pb, mode, data))
    step = dense["step_ms"]["median"]
    out["ratios_median"] = {k.replace("_ms", ""): round(step / out[k]["median"], 3)
                            for k in ("daqp_stateless_ms", "daqp_model_ms", "osqp_step_ms", "osqp_solve_ms")
                            if k in out}
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda"])
    parser.add_argument("--horizons", nargs="+", type=cli.int_range(1, 400), default=None,
                        help="MPC horizons (steps); default 10 20 40, or 10 20 40 80 120 with --crossover")
    parser.add_argument("--modes", nargs="+", choices=("lti", "ltv"), default=["lti", "ltv"])
    parser.add_argument("--steps", type=cli.count(2), default=None,
                        help="closed-loop steps timed per run (default 200, 40 with --crossover)")
    parser.add_argument("--seed", type=cli.seed, default=0)
    parser.add_argument("--q-position", type=cli.positive_float(at_most=cli.MAX_WEIGHT), default=100.0,
                        help="joint-position weight of Q (velocities weigh 1)")
    parser.add_argument("--r-weight", type=cli.positive_float(at_most=cli.MAX_WEIGHT), default=0.01, help="R = r I")
    parser.add_argument("--crossover", action="store_true",
                        help="sweep horizons with and without soft joint limits: dense step vs OSQP step")
    args = parser.parse_args(argv)
    if args.steps is None:
        args.steps = 40 if args.crossover else 200
    arms = []
    for name in args.robots:
        try:
            arms.append(models.load_arm(name))
        except models.ArmstackError as exc:
            parser.error(str(exc))
    horizons = args.horizons or ([10, 20, 40, 80, 120] if args.crossover else [10, 20, 40])
    results = []
    with c_stdout_to_stderr():
        _runs(args, arms, horizons, results)
    report = {"benchmark": "dense_mpc_crossover" if args.crossover else "dense_mpc", "steps": args.steps,
              "seed": args.seed, "q_position": args.q_position, "r_weight": args.r_weight, "results": results}
    report["verdict"] = verdict([], note="no target stated: a measurement (the dense step against raw DAQP and "
                                "OSQP calls, and the crossover behind the 'auto' backend rule)")
    print_verdict(report["verdict"], "bench_dense_mpc")
    print(json.dumps(report, indent=2))
    return report


def _runs(args, arms, horizons, results):
    for arm in arms:
        for N in horizons:
            for mode in args.modes:
                for limits in ((False, True) if args.crossover else (False,)):
                    t0 = time.perf_counter()
                    r = run(arm, N, mode, args.steps, args.seed, limits=limits, raw=not args.crossover,
                            q_position=args.q_position, r_weight=args.r_weight)
                    dense_ms, osqp_ms = r["dense"]["step_ms"]["median"], r["osqp_step_ms"]["median"]
                    print(f"{arm.name} N={N} {mode}{' limits' if limits else ''}: dense {dense_ms:.3f} ms, "
                          f"osqp {osqp_ms:.3f} ms ({time.perf_counter() - t0:.0f} s)", file=sys.stderr,
                          flush=True)
                    if args.crossover:
                        dense, osqp_ = r["dense"]["step_ms"], r["osqp_step_ms"]
                        r = {k: r[k] for k in ("robot", "horizon", "controls", "mode", "state_rows")}
                        r.update(dense_step_ms=dense, osqp_step_ms=osqp_,
                                 faster="dense" if dense["median"] <= osqp_["median"] else "osqp")
                    results.append(r)


if __name__ == "__main__":
    main()
