"""Benchmark the models layer against raw Pinocchio calls in the same run.

For each arm, times (median over interleaved rounds, microseconds per knot):
raw ``pin.aba`` and ``pin.computeABADerivatives`` on precomputed inputs, and
armstack's ``step``, ``derivatives`` and ``derivatives_along`` (per knot, over
an N-knot trajectory).  Prints one JSON object with the times and the ratios
``derivatives / raw computeABADerivatives`` (target <= 1.5) and
``derivatives_along per knot / raw computeABADerivatives`` (target <= 1.2).
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
import pinocchio as pin

from armstack import models
from armstack.experiments import cli
from armstack.experiments.report import print_verdict, verdict


def _time_per_call(fn, inner: int) -> float:
    t0 = time.perf_counter()
    for _ in range(inner):
        fn()
    return (time.perf_counter() - t0) / inner


def bench_arm(name: str, *, horizon: int, rounds: int, inner: int, seed: int) -> dict:
    arm = models.load_arm(name)
    dyn = arm.discretize(0.01)
    rng = np.random.default_rng(seed)
    N, nq = horizon, arm.nq
    xs = np.concatenate(
        (arm.reference_q + 0.2 * rng.standard_normal((N + 1, nq)), rng.standard_normal((N + 1, arm.nv))), axis=1
    )
    us = arm.gravity(arm.reference_q) + rng.standard_normal((N, arm.nu))
    model, data = arm.model, arm.model.createData()
    q, v, u, x = xs[0, :nq].copy(), xs[0, nq:].copy(), us[0].copy(), xs[0].copy()
    qs, vs = [r[:nq] for r in xs[:N]], [r[nq:] for r in xs[:N]]

    def raw_along():
        for k in range(N):
            pin.computeABADerivatives(model, data, qs[k], vs[k], us[k])

    cases = {
        "raw_aba": (lambda: pin.aba(model, data, q, v, u), inner, 1),
        "raw_computeABADerivatives": (lambda: pin.computeABADerivatives(model, data, q, v, u), inner, 1),
        "raw_computeABADerivatives_loop": (raw_along, max(1, inner // N), N),
        "step": (lambda: dyn.step(x, u), inner, 1),
        "derivatives": (lambda: dyn.derivatives(x, u), inner, 1),
        "derivatives_along": (lambda: dyn.derivatives_along(xs, us), max(1, inner // N), N),
    }
    samples = {k: [] for k in cases}
    for fn, n_inner, _ in cases.values():  # warm up
        _time_per_call(fn, n_inner)
    for _ in range(rounds):
        for key, (fn, n_inner, per) in cases.items():
            samples[key].append(_time_per_call(fn, n_inner) / per * 1e6)
    us_per = {k: float(np.median(v)) for k, v in samples.items()}
    raw = us_per["raw_computeABADerivatives"]
    return {
        "nq": arm.nq,
        "horizon": N,
        "median_us_per_knot": {k: round(v, 3) for k, v in us_per.items()},
        "ratios": {
            "step_over_raw_aba": round(us_per["step"] / us_per["raw_aba"], 3),
            "derivatives_over_raw_computeABADerivatives": round(us_per["derivatives"] / raw, 3),
            "derivatives_along_over_raw_computeABADerivatives": round(us_per["derivatives_along"] / raw, 3),
            "derivatives_along_over_raw_loop": round(
                us_per["derivatives_along"] / us_per["raw_computeABADerivatives_loop"], 3
            ),
        },
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda"], help="arms to benchmark")
    parser.add_argument("--horizon", type=cli.count(1), default=100,
                        help="knots in the derivatives_along trajectory")
    parser.add_argument("--rounds", type=cli.count(1, cli.MAX_REPEATS), default=15,
                        help="interleaved timing rounds (median taken)")
    parser.add_argument("--inner", type=cli.count(1, cli.MAX_REPEATS), default=2000, help="calls per timing sample")
    parser.add_argument("--seed", type=cli.seed, default=0)
    args = parser.parse_args(argv)
    for name in args.robots:
        if name not in models.ARMS:
            parser.error(f"unknown robot {name!r}; known: {', '.join(models.registered_names())}")
    result = {
        "benchmark": "models",
        "python": platform.python_version(),
        "pinocchio": pin.__version__,
        "targets": {
            "derivatives_over_raw_computeABADerivatives": 1.5,
            "derivatives_along_over_raw_computeABADerivatives": 1.2,
        },
        "arms": {
            name: bench_arm(name, horizon=args.horizon, rounds=args.rounds, inner=args.inner, seed=args.seed)
            for name in args.robots
        },
    }
    targets = result["targets"]
    result["verdict"] = verdict([(f"{name}: {key}", arm["ratios"][key], target)
                                 for name, arm in result["arms"].items() for key, target in targets.items()],
                                note="targets of this benchmark's docstring")
    print_verdict(result["verdict"], "bench_models")
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
