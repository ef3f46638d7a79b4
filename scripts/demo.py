"""The first step of ``make demo`` (the swing-up, ``scripts/swingup.py``, is
the second): load an arm and summarise its model.

Prints the arm's dimensions, joint, position, velocity and torque limits, the
gravity torque at its reference posture, and the cost of one discrete step and
one Jacobian evaluation; writes the same summary to ``out/demo_ROBOT.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from armstack import models
from armstack.errors import ArmstackError
from armstack.experiments import cli
from armstack.models.files import atomic_write_text, check_writable


def summarise(arm: models.Arm, dt: float, repeats: int) -> dict:
    dyn = arm.discretize(dt)
    q = arm.reference_q
    x, u = np.concatenate((q, np.zeros(arm.nv))), arm.gravity(q)

    def per_call(fn) -> float:
        fn()
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn()
        return (time.perf_counter() - t0) / repeats * 1e6

    return {
        "arm": arm.name,
        "urdf": str(arm.urdf_path),
        "nq": arm.nq,
        "nv": arm.nv,
        "nu": arm.nu,
        "joint_names": list(arm.joint_names),
        "locked_joints": arm.locked_joints,
        "ee_frame": arm.ee_frame,
        "torque_limits_Nm": arm.torque_limits.tolist(),
        "torque_limit_source": arm.torque_limit_source,
        "position_lower": [None if not np.isfinite(v) else v for v in arm.position_lower],
        "position_upper": [None if not np.isfinite(v) else v for v in arm.position_upper],
        "velocity_limits": [None if not np.isfinite(v) else v for v in arm.velocity_limits],
        "reference_q": q.tolist(),
        "gravity_torque_at_reference_Nm": u.tolist(),
        "gravity_over_limit": (np.abs(u) / arm.torque_limits).tolist(),
        "ee_position_at_reference_m": arm.frame_position(q).tolist(),
        "timing_us": {
            "step": per_call(lambda: dyn.step(x, u)),
            "derivatives": per_call(lambda: dyn.derivatives(x, u)),
        },
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    parser.add_argument("--robot", default="ur5", help=f"arm name ({', '.join(models.registered_names())}) or URDF path")
    parser.add_argument("--dt", type=cli.step(), default=0.01,
                        help="time step of the discretised dynamics (s)")
    parser.add_argument("--json", default="auto", help="where to write the summary; 'auto': out/demo_ROBOT.json")
    parser.add_argument("--repeats", type=cli.count(1, cli.MAX_REPEATS), default=2000, help="calls per timing")
    args = parser.parse_args(argv)
    if args.json == "auto":
        args.json = f"out/demo_{Path(args.robot).stem}.json"
    try:
        check_writable(args.json)
        arm = models.load_arm(args.robot)
        summary = summarise(arm, args.dt, args.repeats)
    except ArmstackError as exc:
        parser.error(str(exc))
    atomic_write_text(args.json, json.dumps(summary, indent=2))
    print(f"{arm!r}: nq={arm.nq} nv={arm.nv} nu={arm.nu}, ee frame {arm.ee_frame!r}")
    for name, lim, g in zip(arm.joint_names, arm.torque_limits, summary["gravity_torque_at_reference_Nm"]):
        print(f"  {name:24s} |tau| <= {lim:7.2f} N·m   g(q_ref) = {g:+8.3f} N·m")
    t = summary["timing_us"]
    print(f"  step {t['step']:.1f} µs, derivatives {t['derivatives']:.1f} µs per call")
    print(f"wrote {args.json}")
    return summary


if __name__ == "__main__":
    main()
