"""The numba kernels: every signature the solvers use is compiled by the
install-time warm-up (so no solve compiles), and Pinocchio stays in models."""

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_warm_up_covers_every_kernel_signature_the_solvers_use(tmp_path):
    """In a fresh process: after ``_jit.warm()``, solving every shipped spec,
    an RK4 problem, a unicycle drive and an LQ problem (bounded and not)
    compiles nothing new."""
    code = textwrap.dedent(
        """
        import numpy as np
        from armstack import models
        from armstack.models import _jit, _kernels, _rbd_kernels
        from armstack.problems import spec_names, spec_path
        from armstack.stack import _ilqr_kernels
        from armstack.stack import solve_ilqr
        from armstack.stack.problem import load_problem, state_goal_problem, unicycle_problem

        _jit.warm()
        def signatures():
            out = {}
            for mod in (_kernels, _rbd_kernels, _ilqr_kernels):
                for name in dir(mod):
                    f = getattr(mod, name)
                    if hasattr(f, "signatures"):
                        out[mod.__name__ + "." + name] = set(f.signatures)
            return out
        before, compiled = signatures(), _jit.compile_seconds()
        for name in spec_names():
            solve_ilqr(load_problem(spec_path(name)), maxiter=5)
        arm = models.load_arm("panda")
        x0 = np.r_[arm.reference_q, np.zeros(arm.nv)]
        p = state_goal_problem(arm.discretize(0.01, "rk4"), x0, x0 + 0.1, N=10)
        solve_ilqr(p, maxiter=3)
        solve_ilqr(unicycle_problem(models.Unicycle(), [0, 0, 0], [1, 1, 0], N=20), maxiter=3)
        A, B = np.eye(2) + 0.1, np.array([[0.0], [0.1]])
        from armstack.stack.costs import ControlCost, CostSum, StateCost
        from armstack.stack.problem import Problem
        for bound in (None, 0.1):
            dyn = models.LinearDynamics(A, B, 0.1, None if bound is None else [-bound], None if bound is None else [bound])
            lq = Problem(dyn, np.ones(2), 5, CostSum([StateCost(2, np.zeros(2)), ControlCost(1)], 0.1),
                         CostSum([StateCost(2, np.zeros(2))]), dyn.u_lower, dyn.u_upper, np.zeros((5, 1)))
            solve_ilqr(lq, maxiter=5)
        after = signatures()
        new = {k: after[k] - before.get(k, set()) for k in after if after[k] - before.get(k, set())}
        assert _jit.compile_seconds() == compiled, new
        print("covered")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "covered" in out.stdout


def test_stack_does_not_call_pinocchio():
    """Pinocchio stays in models: no module of stack/ imports it."""
    for path in sorted((ROOT / "stack").glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            assert not any(n == "pinocchio" or n.startswith("pinocchio.") for n in names), \
                f"{path.name} imports {names}"
