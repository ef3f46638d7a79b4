"""One built loop, many runs: a reused loop gives the runs of fresh loops,
number for number, and its memory stays flat; a discarded loop is never
freed by pydrake 1.51, which is why sweeps reuse theirs."""

import gc
import weakref

import numpy as np
import pytest

from armstack import models
from armstack.experiments import catalogue
from armstack.experiments.campaign import scenario_at
from armstack.experiments.sweeps import new_context, run
from armstack.systems.diagram import build_closed_loop, simulate

pytestmark = pytest.mark.drake


@pytest.fixture(scope="module")
def pendulum():
    return models.load_arm("double_pendulum", torque_limits=[0.3, 0.3])


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def _starts(rng, n):
    return [np.r_[0.15 * rng.uniform(-1, 1, 2), 0.0, 0.0] for _ in range(n)]


def _entry(arm, name):
    upright = np.zeros(4)
    if name == "MPC (LTV, about its previous solution)":
        from armstack.stack.mpc import MPC
        from armstack.systems.controllers import MPCController

        w = catalogue.UPRIGHT
        mpc = MPC(arm.discretize(0.01), N=20, Q=w.Q(arm), R=w.R(arm), x_goal=upright, u_goal=arm.gravity(np.zeros(2)),
                  mode="ltv", linearize_about="previous")
        return catalogue.Entry(MPCController(mpc), None)
    return catalogue.blocks_for(arm, upright, catalogue.PENDULUM, names=(name,))[name]


def _mpc_memory_outside_the_context() -> bool:
    """Whether this version's MPC block keeps its warm start and linearisation
    in the ``MPC`` object (then a reused loop carries them into its next run)
    rather than in the Context (``MPCController.memory(context)``)."""
    from armstack.systems.controllers import MPCController

    return not hasattr(MPCController, "memory")


# The LTI regulator's runs agree to the last bit either way (OSQP's polished
# solution does not depend on its warm start); the LTV MPC linearised about
# its previous solution carries that solution into the next run.
CONTROLLERS = ["PD", "PID", "LQR", "iLQR+TVLQR", "MPC", pytest.param(
    "MPC (LTV, about its previous solution)",
    marks=pytest.mark.xfail(_mpc_memory_outside_the_context(), strict=True, reason="MPC memory outside the Context"))]


@pytest.mark.parametrize("name", CONTROLLERS)
def test_a_reused_loop_runs_like_fresh_loops(pendulum, name, rng):
    """Runs 1..4 of one loop (different starts and noise seeds, faults on)
    equal, bit for bit, each run on a loop built for it alone."""
    arm, level = pendulum, 0.5
    block, reference = _entry(arm, name)
    loop = build_closed_loop(arm, block, scenario=scenario_at(level, arm, seed=0), reference=reference)
    for k, x0 in enumerate(_starts(rng, 4)):
        seed = 100 + k
        reused = run(loop, x0=x0, duration=1.0, noise_seed=seed)
        block, reference = _entry(arm, name)
        fresh = simulate(build_closed_loop(arm, block, scenario=scenario_at(level, arm, seed=seed),
                                           reference=reference), x0=x0, duration=1.0)
        for field in ("t", "x", "u_cmd", "u"):
            np.testing.assert_array_equal(getattr(reused, field), getattr(fresh, field),
                                          err_msg=f"{name}: run {k} (x0 {x0}, seed {seed}), {field}")


def test_new_context_seeds_every_random_block(pendulum):
    loop = build_closed_loop(pendulum, _entry(pendulum, "PD").block, reference=np.zeros(4),
                             scenario=scenario_at(1.0, pendulum, seed=0))
    noisy = new_context(loop, noise_seed=7)
    seeds = {s.get_name(): s for s in loop.diagram.GetSystems() if hasattr(s, "set_seed")}
    assert {"measurement_noise", "sensor_dropout", "actuator_delay"} <= set(seeds)
    noise = seeds["measurement_noise"]
    x = np.array([0.1, 0.0, 0.0, 0.0])
    loop.plant.SetPositionsAndVelocities(loop.plant.GetMyMutableContextFromRoot(noisy), x)
    noisy.SetTime(0.0123)
    measured = noise.get_output_port(0).Eval(noise.GetMyContextFromRoot(noisy))
    np.testing.assert_array_equal(measured, x + noise.noise(0.0123, seed=7))


@pytest.mark.slow
def test_a_hundred_runs_of_a_reused_loop_keep_memory_flat(pendulum, rng):
    """RSS grows by < 5 MiB over 100 runs of one loop (building a fresh loop
    for each run instead grows it by about 85 MiB: the next test says why)."""
    block, _ = _entry(pendulum, "LQR")
    loop = build_closed_loop(pendulum, block, scenario=scenario_at(0.25, pendulum, seed=0))
    starts = _starts(rng, 100)
    for x0 in starts[:10]:  # warm up: first-call allocations, caches
        run(loop, x0=x0, duration=1.0, noise_seed=1)
    gc.collect()
    before = _rss_mib()
    for k, x0 in enumerate(starts):
        run(loop, x0=x0, duration=1.0, noise_seed=k)
    gc.collect()
    grown = _rss_mib() - before
    assert grown < 5.0, f"100 runs of one LQR loop grew RSS by {grown:.2f} MiB (expected < 5 MiB)"


@pytest.mark.upstream
def test_pydrake_keeps_diagrams_with_python_systems_alive():
    """Documents pydrake 1.51: a Diagram holding a Python LeafSystem (even a
    bare subclass without ports) is never freed (Drake issues #22515, #23161,
    #23930), while one of C++ systems only is.  When this fails, pydrake
    frees such diagrams and sweeps may build loops per run again."""
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import ConstantVectorSource

    class Trivial(LeafSystem):
        pass

    def dropped(make_system):
        """A weak reference to a built, then discarded, diagram of one system."""
        builder = DiagramBuilder()
        builder.AddSystem(make_system())
        ref = weakref.ref(builder.Build())
        del builder
        gc.collect()
        return ref

    assert dropped(lambda: ConstantVectorSource([1.0]))() is None, "a diagram of C++ systems only was not freed"
    assert dropped(Trivial)() is not None, \
        "pydrake now frees diagrams with Python systems: the reuse workaround can be relaxed"
