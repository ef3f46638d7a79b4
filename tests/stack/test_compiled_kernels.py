"""The numba kernels: every signature the solvers use is compiled by the
install-time warm-up (so no solve compiles), a change of the shared numerics
recompiles the kernels that call it, the shared numerics are the only copy of
the Euler step, policy law, Cholesky and Riccati recursion, and Pinocchio
stays in models."""

import ast
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


# The solver paths of the tasks, short: every shipped spec, an RK4 problem, a
# unicycle drive, LQ problems (bounded and not), and the scripts' closed loops
# on the Drake plant (swing-up with TVLQR and with MPC, MPC reach, avoid with
# both QP backends).  Run after ``_jit.warm()`` in a fresh process, they print
# the kernel signatures they used beyond the warm-up's, as JSON.
TASK_PATHS = textwrap.dedent(
    """
    import importlib.util, json, sys
    import numpy as np
    from armstack import models
    from armstack.models import _jit, _kernels, _numerics, _rbd_kernels  # noqa: F401
    from armstack.problems import spec_names, spec_path
    from armstack.stack import _condensed_kernels, _constraint_kernels, _ilqr_kernels, _pid_kernels  # noqa: F401
    from armstack.stack.ilqr import solve
    from armstack.stack.problem import load_problem, state_goal_problem, unicycle_problem
    from armstack.stack.costs import ControlCost, CostSum, StateCost
    from armstack.stack.problem import Problem

    RECORD = sys.argv[1] == "record"
    _jit.warm()
    before, compiled = _jit.signatures_in_use(), _jit.compile_seconds()
    for name in spec_names():
        solve(load_problem(spec_path(name)), maxiter=5)
    arm = models.load_arm("panda")
    x0 = np.r_[arm.reference_q, np.zeros(arm.nv)]
    solve(state_goal_problem(arm.discretize(0.01, "rk4"), x0, x0 + 0.1, N=10), maxiter=3)
    solve(unicycle_problem(models.Unicycle(), [0, 0, 0], [1, 1, 0], N=20), maxiter=3)
    A, B = np.eye(2) + 0.1, np.array([[0.0], [0.1]])
    for bound in (None, 0.1):
        lo, hi = (None, None) if bound is None else ([-bound], [bound])
        dyn = models.LinearDynamics(A, B, 0.1, lo, hi)
        lq = Problem(dyn, np.ones(2), 5, CostSum([StateCost(2, np.zeros(2)), ControlCost(1)], 0.1),
                     CostSum([StateCost(2, np.zeros(2))]), dyn.u_lower, dyn.u_upper, np.zeros((5, 1)))
        solve(lq, maxiter=5)

    def script(name, *argv):
        spec = importlib.util.spec_from_file_location("task_" + name, f"scripts/{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        try:
            module.main([*argv, "--html", "", "--plot", "", "--json", ""])
        except SystemExit:  # a short run may miss its goal: only its kernels matter here
            pass

    short_swingup = ("--no-progress", "--horizon", "80", "--maxiter", "5", "--hold", "0.2")
    script("swingup", *short_swingup)
    script("swingup", *short_swingup, "--tracker", "mpc")
    script("reach", "--robot", "panda", "--controller", "mpc", "--duration", "0.2")
    script("reach", "--planner", "ilqr", "--duration", "0.2")
    script("avoid", "--duration", "0.2")
    script("avoid", "--duration", "0.2", "--qp-backend", "osqp")
    from armstack.stack.mpc import MPC
    from armstack.stack.task import FrameTarget
    ur5 = models.load_arm("ur5")
    xg, ug = ur5.equilibrium(ur5.reference_q)
    p0, R0 = ur5.frame_position(ur5.reference_q, rotation=True)
    for backend in ("dense", "osqp"):  # task-space MPC: per-knot stage weights
        for mode in ("lti", "ltv"):
            mpc = MPC(ur5.discretize(0.01), N=10, Q=1e-2 * np.eye(12), R=1e-3 * np.eye(6), x_goal=xg, u_goal=ug,
                      mode=mode, linearize_about="previous", backend=backend,
                      task=FrameTarget(ur5.ee_frame, position=p0 + 0.05, rotation=R0))
            x = xg.copy()
            for _ in range(3):
                x = mpc.dyn.step(x, mpc.control(x)[0])
    after = _jit.signatures_in_use()
    new = {k: sorted(set(v) - set(before.get(k, ()))) for k, v in after.items()}
    new = {k: v for k, v in new.items() if v}
    print("SIGNATURES " + json.dumps(after if RECORD else new))
    print("COMPILED", _jit.compile_seconds() - compiled)
    """
)


def run_task_paths(mode="check", env=None):
    """(signatures, compile seconds) of ``TASK_PATHS`` in a fresh process."""
    out = subprocess.run([sys.executable, "-c", TASK_PATHS, mode], cwd=ROOT, capture_output=True, text=True,
                         timeout=1800, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    sigs = json.loads(next(line for line in lines if line.startswith("SIGNATURES "))[len("SIGNATURES "):])
    compiled = float(next(line for line in lines if line.startswith("COMPILED ")).split()[1])
    return sigs, compiled, out.stderr


def test_no_solver_path_compiles_after_the_warm_up():
    """After ``make install`` (the warm-up, ``python -m armstack.stack._warm``),
    the task paths call no kernel signature outside ``models._signatures`` and
    compile nothing (numba's compile events, as ``_jit`` counts them)."""
    warm = subprocess.run([sys.executable, "-m", "armstack.stack._warm"], cwd=ROOT, capture_output=True,
                          text=True, timeout=900)
    assert warm.returncode == 0, warm.stderr[-3000:]
    new, compiled, err = run_task_paths()
    assert not new, f"signatures the warm-up misses (add them to models/_signatures.py): {json.dumps(new)}"
    assert compiled == 0.0 and "compiling the numba kernels" not in err, err[-3000:]


# What ``make demo`` runs after ``_warm --only ilqr``, and an iLQR solve of every
# shipped spec: after ``_jit.warm(ILQR_KERNELS)`` they load no other kernel.
ILQR_PATHS = textwrap.dedent(
    """
    import importlib.util, json, sys, tempfile
    from armstack.models import _jit
    from armstack.models._signatures import ILQR_KERNELS
    from armstack.problems import spec_names, spec_path
    from armstack.stack.ilqr import solve
    from armstack.stack.problem import load_problem

    _jit.warm(ILQR_KERNELS)

    def script(name, *argv):
        spec = importlib.util.spec_from_file_location("task_" + name, f"scripts/{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        try:
            module.main(list(argv))
        except SystemExit:  # the short swing-up misses its goal: only its kernels matter here
            pass

    script("demo", "--repeats", "10", "--json", tempfile.mkdtemp() + "/demo.json")
    script("swingup", "--no-progress", "--horizon", "80", "--maxiter", "5", "--hold", "0.2", "--html", "",
           "--plot", "", "--json", "")
    for name in spec_names():
        solve(load_problem(spec_path(name)), maxiter=5)
    print("SIGNATURES " + json.dumps(sorted(set(_jit.signatures_in_use()) - set(ILQR_KERNELS))))
    """
)


def test_the_ilqr_warm_up_covers_the_demo_and_every_spec_solve():
    """``_warm --only ilqr`` (``make demo``) compiles ``ILQR_KERNELS``: the demo's
    scripts and an iLQR solve of every shipped spec call no kernel outside it, so
    none compiles in them; every name in it is in the signature table."""
    from armstack.models._signatures import ILQR_KERNELS, SIGNATURES

    assert set(ILQR_KERNELS) <= set(SIGNATURES), sorted(set(ILQR_KERNELS) - set(SIGNATURES))
    out = subprocess.run([sys.executable, "-c", ILQR_PATHS], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(line for line in out.stdout.splitlines() if line.startswith("SIGNATURES "))
    extra = json.loads(line[len("SIGNATURES "):])
    assert not extra, f"kernels outside ILQR_KERNELS (add them to models/_signatures.py): {extra}"


def test_signature_table_names_kernels_that_exist():
    """Every entry of the table is a kernel of its module, and its text parses."""
    import importlib

    from armstack.models import _jit
    from armstack.models._signatures import SIGNATURES

    for qualname, sigs in SIGNATURES.items():
        modname, name = qualname.rsplit(".", 1)
        kernels = _jit.kernels_of(importlib.import_module(modname))
        assert name in kernels, f"{qualname}: not a kernel of {modname}"
        for text in sigs:
            assert _jit.signature_source(_jit._parse(text)) == text, qualname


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


def test_a_change_of_the_shared_numerics_recompiles_its_callers_in_other_modules(tmp_path):
    """numba keys a cached kernel on its own file only; ``_jit.kernel`` adds the
    shared module's source, so a caller in another file sees the callee change."""
    shared, caller = tmp_path / "shared_numerics.py", tmp_path / "caller_kernels.py"
    shared.write_text("from armstack.models._jit import kernel\n\n\n@kernel\ndef f(x):\n    return x + 1.0\n")
    caller.write_text(textwrap.dedent(
        f"""
        from armstack.models._jit import kernel
        import shared_numerics


        @kernel(deps=[{str(shared)!r}])
        def g(x):
            return shared_numerics.f(x)
        """))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(ROOT)]))

    def run():
        code = "import caller_kernels as c; print(c.g(1.0), sum(c.g.stats.cache_hits.values()))"
        out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                             timeout=300, env=env)
        assert out.returncode == 0, out.stderr[-3000:]
        value, hits = out.stdout.split()
        return float(value), hits

    assert run()[0] == 2.0
    value, hits = run()
    assert value == 2.0 and hits == "1", "the second process should load g from the cache"
    stamp = shared.stat().st_mtime
    shared.write_text(shared.read_text().replace("x + 1.0", "x + 2.0"))  # same size
    os.utime(shared, (stamp + 10, stamp + 10))
    assert run()[0] == 3.0, "the caller kept its cached code after the shared callee changed"


# Text that only the one copy of each piece of numerics contains (the shared
# module), in every module of models/ and stack/.
ONE_COPY = {
    "semi-implicit Euler": "dt * v_next",
    "policy law": "min(max(s, lower[i]), upper[i])",
    "Cholesky": "s -= L[j, p] * L[j, p]",
    "triangular solves": "/ L[i, i]",
    "Riccati gains": "M[a, j] = -Qux[idx[a], j]",
    "Riccati value update": "VF[i, j] += c * K[a, j]",
}


def test_the_numerics_exist_once():
    sources = {path.relative_to(ROOT).as_posix(): path.read_text()
               for layer in ("models", "stack") for path in sorted((ROOT / layer).rglob("*.py"))}
    for what, text in ONE_COPY.items():
        where = sorted(name for name, src in sources.items() if text in src)
        assert where == ["models/_numerics.py"], f"{what} ({text!r}) in {where}"
    import inspect

    from armstack.stack.lqr import finite_horizon

    assert "_ilqr_kernels.backward(" in inspect.getsource(finite_horizon)
