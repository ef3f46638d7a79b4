"""Follow a target moving on a circle past a sphere obstacle, on the Drake plant.

The arm (UR5 by default, --robot panda) starts at its reference posture with
its tool (the end-effector frame) at p0; the target runs from p0 around a
circle of --radius m in the vertical plane x = x0 (centre p0 - [0, radius, 0]),
at --frequency Hz:

    p*(t) = p0 + radius [0, cos(2 pi f t) - 1, sin(2 pi f t)]

The target comes from Drake systems: a preview
(``systems.targets.TrajectoryPreview`` of the circle as a ``PiecewisePolynomial``)
feeds the MPC block's ``target`` port the window of the next N+1 target
points (the MPC's knots), at every sample.

The obstacle: a sphere of --obstacle-radius m above the forearm (UR5: elbow
to wrist 1; Panda: joint 4 to joint 6) of the inverse-kinematics posture
where the target is half-way round (t = 1 / (2 f)), raised until the
deepest penetration of the arm's collision geometry into it along the IK
path of the first turn is --depth m.  The tool point itself stays clear of
it (its distance is in the JSON); the arm is redundant for a position
target (6 and 7 joints for 3 coordinates), so it can follow the target and
keep its forearm away.

Side by side, from the same start, on the same plant (discrete, 1 ms, the
sphere welded in and the arm's collision geometry: ``PlantScenario(scene=)``):

- PD + gravity compensation (the catalogue's, 1 kHz) on an IK reference: the
  baseline a user writes first.  Damped least-squares IK of the circle (a
  few Gauss-Newton steps per 10 ms sample, from the previous solution) into
  a joint trajectory (q, and v by central differences), blind to the sphere;
- LTV-QP MPC with the task-space cost (``stack.MPC(task=FrameTarget)``,
  w = --weight per m^2, 10 w at the last knot; Q = diag(1e-2 on q, 1 on v),
  R = 1e-3 I as regularisation) and hard clearance rows (``stack.Clearance(
  scene, margin, self_collision=True, activation)``), the window of target
  points from the preview, dt = --dt, horizon --horizon, LTV about the
  shifted previous plan;
- nonlinear MPC (``stack.NonlinearMPC(task=)``, box-iLQR, --iterations per
  solve, every --substeps block samples) with the same task cost, weights,
  preview window and ``ConstraintSet``, whose hard rows it holds with
  augmented-Lagrangian multipliers.

Metrics per run, after a settling time (--settle s, default 1 s: the MPCs'
start-up from rest; the target has moved off p0 by then):

- tracking RMS (mm): sqrt(mean |p_tool(t) - p*(t)|^2) over the logged
  samples t >= settle (200 Hz), and the largest distance (mm) there;
- lag (ms): the delay tau in [-0.25, 0.25] s (1 ms steps) that best explains
  the tool's path as the delayed target, argmin_tau RMS(p_tool(t) - p*(t - tau));
  positive: the tool trails the target;
- Drake's minimum clearance per pair kind (arm-scene, self;
  ``Trace.clearance``: SceneGraph's signed distances on the controller's
  collision model, at every logged sample);
- max |u|/limit, and compute per step (median, p99, ms; the nonlinear MPC's
  over its solving samples).

Reached when both MPC runs track with RMS <= --rms-limit (default 10 mm),
keep Drake's arm-scene clearance >= --margin - --tolerance throughout, never
touch themselves and keep |u| <= limit; otherwise "goal missed", exit 1
(e.g. a --radius the arm cannot reach).  Whether the PD baseline collided
(Drake clearance < 0) or tracked worse than the MPCs is measured and said.

Writes the LTV-QP MPC's replay (the obstacle drawn by the plant, the target
as an animated red sphere and its circle as a line) to --html, the tracking
error and Drake's clearance over time to --plot and the metrics to --json.
Measurements and the metrics' definitions: docs/track.md.
"""

from __future__ import annotations

import argparse

import numpy as np

from armstack.experiments import catalogue, cli
from armstack.experiments.report import add_task_arguments, finish_task, save_figure, task_outputs, torque_ok
from armstack.experiments.tasks import load_arm_or_exit
from armstack.models import CollisionModel
from armstack.models.scene import Scene, Sphere
from armstack.stack import MPC, Clearance, ConstraintSet, FrameTarget, NonlinearMPC
from armstack.systems import MPCController, PlantScenario, TrajectoryPreview, build_closed_loop, simulate

#: The plant's step (s): a discrete plant with contact, as scripts/shelf.py's.
PLANT_STEP = 1e-3
#: Every run is logged (and its clearance measured by Drake) at 200 Hz.
LOG_PERIOD = 0.005
#: The IK reference's sample step (s); the PD's reference interpolates it linearly.
IK_DT = 0.01
#: The links the obstacle sits above: (joint, joint) whose origins span the forearm.
FOREARM = {"ur5": ("elbow_joint", "wrist_1_joint"), "panda": ("panda_joint4", "panda_joint6")}
PD_LABEL = "PD + gravity on the IK reference"
QP_LABEL = "LTV-QP MPC (task cost, clearance rows)"
NMPC_LABEL = "nonlinear MPC (task cost, clearance rows as augmented Lagrangian)"
MPCS = (QP_LABEL, NMPC_LABEL)
KINDS = ("scene", "self")


def circle(t, p0, radius: float, frequency: float) -> np.ndarray:
    """p*(t) [..., 3] (m) of times t [...] (s): the module docstring's circle."""
    a = 2 * np.pi * frequency * np.asarray(t, dtype=float)
    return np.asarray(p0) + radius * np.stack([np.zeros_like(a), np.cos(a) - 1.0, np.sin(a)], -1)


def ik_path(arm, q0, points, *, steps: int = 5, damping: float = 1e-6) -> np.ndarray:
    """qs [K, nq]: damped least-squares IK of the tool at each of points [K, 3]
    (m), ``steps`` Gauss-Newton steps per point from the previous solution (q0
    for the first), clipped into the joint limits."""
    qs, q = [], np.asarray(q0, dtype=float).copy()
    for p in points:
        for _ in range(steps):
            pc, J = arm.frame_position(q, jacobian=True)
            q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + damping * np.eye(3), p - pc), arm.position_lower,
                        arm.position_upper)
        qs.append(q.copy())
    return np.array(qs)


def ik_reference(qs, dt: float) -> np.ndarray:
    """xs [K, nx]: the IK postures qs [K, nq] at step dt with central-difference velocities."""
    return np.hstack([qs, np.gradient(qs, dt, axis=0)])


def place_obstacle(arm, qs, t, args) -> tuple[Sphere, float]:
    """(the sphere, its offset above the forearm (m)): above the forearm of the IK
    posture half-way round, raised (bisection) until the IK path qs [K, nq] at
    times t [K] (one turn) penetrates it by --depth."""
    joints = FOREARM.get(arm.name, (arm.joint_names[arm.nq // 2 - 1], arm.joint_names[arm.nq // 2]))
    k = int(np.argmin(np.abs(t - 0.5 / args.frequency)))
    a, b = arm.frame_position(qs[k], joints)
    axis = (b - a) / np.linalg.norm(b - a)
    up = np.array([0.0, 0.0, 1.0]) - axis[2] * axis
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-6 else np.array([1.0, 0.0, 0.0])
    mid = 0.5 * (a + b)
    qs = np.ascontiguousarray(qs)

    def sphere(d):
        return Sphere(radius=args.obstacle_radius, position=tuple(mid + d * up), name="obstacle")

    def depth(d):
        model = CollisionModel(arm, Scene((sphere(d),)), self_collision=False)
        return -float(model.distances_along(qs)[0].min())

    lo, hi = 0.0, 1.0  # offsets (m): depth(lo) > --depth > depth(hi)
    for _ in range(30):
        d = 0.5 * (lo + hi)
        lo, hi = (d, hi) if depth(d) > args.depth else (lo, d)
    return sphere(hi), hi


def lag_s(t, p, p0, args, *, span: float = 0.25, step: float = 1e-3) -> float:
    """The delay tau (s) in [-span, span] minimising RMS(p(t) - p*(t - tau)) of the tool positions p [T, 3]."""
    taus = np.arange(-span, span + step / 2, step)
    rms = [np.sqrt(np.mean(np.sum((p - circle(t - tau, p0, args.radius, args.frequency)) ** 2, axis=1)))
           for tau in taus]
    return float(taus[int(np.argmin(rms))])


def run_metrics(arm, trace, name: str, p0, args, *, solving=None) -> dict:
    """One run's numbers: tracking after the settling time, Drake's clearance per kind, torque, compute."""
    p = arm.frames_along(np.ascontiguousarray(trace.x[:, : arm.nq]), (arm.ee_frame,))[:, 0]
    e = np.linalg.norm(p - circle(trace.t, p0, args.radius, args.frequency), axis=1)
    after = trace.t >= args.settle - 1e-9
    drake = trace.clearance.summary()
    ms = 1e3 * np.asarray(trace.compute_time.get(name, []))
    if solving is not None and len(solving) == len(ms):
        ms = ms[solving]
    ratio = float(np.max(np.abs(trace.u_cmd) / trace.torque_limits))
    diag = trace.diagnostics.get(name)
    scene_min, self_min = drake["scene"]["min_m"], drake["self"]["min_m"]
    return {
        "tracking_rms_mm": 1e3 * float(np.sqrt(np.mean(e[after] ** 2))),
        "tracking_max_mm": 1e3 * float(e[after].max()),
        "lag_ms": 1e3 * lag_s(trace.t[after], p[after], p0, args),
        "drake_clearance": drake,
        "drake_min_clearance_m": {"scene": scene_min, "self": self_min},
        "collided": bool((scene_min is not None and scene_min < 0) or (self_min is not None and self_min < 0)),
        "margin_kept": bool(scene_min is None or scene_min >= args.margin - args.tolerance),
        "max_u_over_limit": ratio,
        "torque_limits_respected": torque_ok(ratio),
        "compute_ms_median": float(np.median(ms)) if len(ms) else float("nan"),
        "compute_ms_p99": float(np.percentile(ms, 99)) if len(ms) else float("nan"),
        "samples": int(len(ms)),
        "fallbacks": int(np.nansum(diag[:, 3])) if diag is not None else None,
        "_error_m": e,
    }


def plot(path, runs, results, args, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_e, ax_c) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for label, tr in runs.items():
        ax_e.plot(tr.t, np.maximum(1e3 * results[label]["_error_m"], 1e-2), label=label)
        ax_c.plot(tr.clearance.t, tr.clearance.of_kind("scene"), label=label)
    ax_e.axvline(args.settle, color="grey", ls=":", lw=0.8, label=f"settled ({args.settle:g} s)")
    ax_e.axhline(1e3 * args.rms_limit, color="k", ls="--", lw=0.8, label=f"RMS limit {1e3 * args.rms_limit:g} mm")
    ax_e.set_ylabel("|tool - target| (mm, from 0.01)")
    ax_e.set_yscale("log")
    ax_c.axhline(args.margin, color="k", ls="--", lw=0.8, label=f"margin {args.margin:g} m")
    ax_c.axhline(0.0, color="r", ls=":", lw=0.8)
    ax_c.set_ylabel("arm-obstacle clearance, Drake (m)")
    ax_c.set_xlabel("t (s)")
    for ax in (ax_e, ax_c):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    ax_e.set_title(title)
    fig.tight_layout()
    return save_figure(path, fig, dpi=90)


def _fmt(value, spec="+.4f") -> str:
    return "-" if value is None or not np.isfinite(value) else format(value, spec)


def table(results: dict) -> list[str]:
    """The runs as a markdown table."""
    lines = ["| run | tracking RMS (mm) | max error (mm) | lag (ms) | Drake arm-obstacle (m) | Drake self (m) | "
             "max u/lim | step ms (med) | step ms (p99) |", "|---|---|---|---|---|---|---|---|---|"]
    for label, m in results.items():
        d = m["drake_min_clearance_m"]
        lines.append(f"| {label} | {m['tracking_rms_mm']:.2f} | {m['tracking_max_mm']:.2f} | {m['lag_ms']:+.0f} | "
                     f"{_fmt(d['scene'])} | {_fmt(d['self'])} | {m['max_u_over_limit']:.2f} | "
                     f"{_fmt(m['compute_ms_median'], '.3f')} | {_fmt(m['compute_ms_p99'], '.3f')} |")
    return lines


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=cli.HelpFormatter)
    add_task_arguments(parser, "track", seed=False)
    parser.add_argument("--radius", type=cli.length(), default=0.15, help="the target's circle radius (m)")
    parser.add_argument("--frequency", type=cli.positive_float(at_most=5.0), default=0.25,
                        help="the target's turns per second (Hz)")
    parser.add_argument("--duration", type=cli.duration(), default=5.0, help="simulated seconds")
    parser.add_argument("--settle", type=cli.duration(allow_zero=True), default=1.0,
                        help="tracking is measured from this time on (s)")
    parser.add_argument("--obstacle-radius", type=cli.length(), default=0.05, help="the sphere's radius (m)")
    parser.add_argument("--depth", type=cli.length(), default=0.03,
                        help="the IK path's deepest penetration into the sphere (m): places it")
    parser.add_argument("--margin", type=cli.length(allow_zero=True), default=0.02,
                        help="clearance margin to the obstacle and between links (m)")
    parser.add_argument("--activation", type=cli.length(), default=0.1,
                        help="pairs farther apart than this (m) are left out of a solve")
    parser.add_argument("--weight", type=cli.positive_float(at_most=1e8), default=1e4,
                        help="the LTV-QP MPC's task weight w (per m^2)")
    parser.add_argument("--dt", type=cli.step(), default=0.02, help="the MPCs' model step (s)")
    parser.add_argument("--horizon", type=cli.count(1, 1000), default=20, help="the MPCs' horizon (steps of --dt)")
    parser.add_argument("--iterations", type=cli.count(1, cli.MAX_ITERATIONS), default=1,
                        help="nonlinear MPC: iLQR iterations per solve")
    parser.add_argument("--substeps", type=cli.count(1, 1000), default=2,
                        help="nonlinear MPC: block samples per model step (feedback between solves)")
    parser.add_argument("--qp-backend", choices=("osqp", "dense", "auto"), default="auto",
                        help="the LTV-QP MPC's QP backend (stack.mpc)")
    parser.add_argument("--rms-limit", type=cli.length(), default=0.01, help="the MPCs' largest tracking RMS (m)")
    parser.add_argument("--tolerance", type=cli.length(allow_zero=True), default=0.002,
                        help="allowed shortfall of Drake's clearance below the margin (m)")
    return parser


def qp_task(arm, p0, args) -> FrameTarget:
    """Both MPCs' task: the tool at the target, w = --weight per m^2, 10 w at the last knot."""
    return FrameTarget(arm.ee_frame, position=p0, weight=args.weight, terminal_weight=10.0)


def controllers(arm, cs, q0, p0, xs_ik, args) -> dict:
    """{label: (block, joint reference or None, target source or None)}: the PD on the IK
    reference xs_ik [K, nx] (at ``IK_DT``), the two MPCs on the preview of the circle."""
    x0, u0 = arm.equilibrium(q0)
    pd = catalogue.pid_block(arm, q0, name="pd")
    dyn = arm.discretize(args.dt)
    nq = arm.nq
    qp = MPC(dyn, N=args.horizon, Q=np.diag(np.r_[1e-2 * np.ones(nq), np.ones(arm.nv)]), R=1e-3 * np.eye(arm.nu),
             x_goal=x0, u_goal=u0, mode="ltv", linearize_about="previous", constraints=cs, backend=args.qp_backend,
             task=qp_task(arm, p0, args))
    from pydrake.trajectories import PiecewisePolynomial

    ts = np.arange(0.0, args.duration + (args.horizon + 2) * args.dt, 0.005)
    path = PiecewisePolynomial.FirstOrderHold(ts, circle(ts, p0, args.radius, args.frequency).T)
    nmpc = NonlinearMPC(dyn, N=args.horizon, Q=qp.Q, R=qp.R, x_goal=x0, u_goal=u0, constraints=cs,
                        iterations=args.iterations, substeps=args.substeps, task=qp_task(arm, p0, args))
    return {
        PD_LABEL: (pd, (xs_ik, IK_DT), None),
        QP_LABEL: (MPCController(qp, name="ltv_qp", target_window=True), None,
                   TrajectoryPreview(path, args.horizon, args.dt)),
        NMPC_LABEL: (MPCController(nmpc, period=args.dt / args.substeps, name="nmpc", target_window=True), None,
                     TrajectoryPreview(path, args.horizon, args.dt)),
    }


def draw_target(meshcat, visualizer, trace, p0, args) -> None:
    """The target as a red sphere animated along the run (the recording's frames)
    and its circle as a thin line."""
    from pydrake.geometry import Rgba
    from pydrake.geometry import Sphere as DrakeSphere
    from pydrake.math import RigidTransform

    from armstack.systems import add_scene_points

    a = np.linspace(0.0, 1.0 / args.frequency, 181)
    line = circle(a, p0, args.radius, args.frequency)
    meshcat.SetLine("/scene/target_circle", line.T, 2.0, Rgba(0.9, 0.1, 0.1, 0.8))
    meshcat.SetObject("/scene/target", DrakeSphere(0.015), Rgba(0.9, 0.1, 0.1, 0.9))
    add_scene_points(meshcat, line)
    animation = visualizer.get_mutable_recording()
    for t in np.arange(0.0, float(trace.t[-1]) + 1e-9, 1.0 / 64):
        X = RigidTransform(circle(t, p0, args.radius, args.frequency))
        animation.SetTransform(animation.frame(t), "/scene/target", X)
    meshcat.SetTransform("/scene/target", RigidTransform(circle(trace.t[-1], p0, args.radius, args.frequency)))


def main(argv=None) -> dict:
    parser = make_parser()
    args = parser.parse_args(argv)
    arm = load_arm_or_exit(parser, args.robot)
    if args.settle >= args.duration:
        parser.error(f"--settle {args.settle:g}: expected a time before --duration {args.duration:g} s")
    outputs = task_outputs(parser, args)

    q0 = arm.reference_q.copy()
    p0 = arm.frame_position(q0)
    t_ik = np.arange(0.0, args.duration + (args.horizon + 2) * args.dt + IK_DT / 2, IK_DT)
    qs_ik = ik_path(arm, q0, circle(t_ik, p0, args.radius, args.frequency))
    p_ik = arm.frames_along(np.ascontiguousarray(qs_ik), (arm.ee_frame,))[:, 0]
    ik_error = float(np.linalg.norm(p_ik - circle(t_ik, p0, args.radius, args.frequency), axis=1).max())
    turn = t_ik <= 1.0 / args.frequency + 1e-9  # one turn places the sphere, whatever the duration
    sphere, offset = place_obstacle(arm, qs_ik[turn], t_ik[turn], args)
    scene = Scene((sphere,), name="track")
    cs = ConstraintSet(arm, [Clearance(scene, margin=args.margin, self_collision=True, activation=args.activation,
                                       name="clearance")])

    blocks = controllers(arm, cs, q0, p0, ik_reference(qs_ik, IK_DT), args)
    scenario = PlantScenario(scene=scene, time_step=PLANT_STEP)
    x0 = np.r_[q0, np.zeros(arm.nv)]
    runs, results = {}, {}
    for label, (block, ref, target) in blocks.items():
        record = label == QP_LABEL and "html" in outputs
        meshcat = None
        if record:
            from armstack.systems import frame_camera, make_meshcat

            meshcat = make_meshcat()
            frame_camera(meshcat, arm)
        loop = build_closed_loop(arm, block, reference=ref, scenario=scenario, meshcat=meshcat, log_period=LOG_PERIOD,
                                 target=target)
        runs[label] = trace = simulate(loop, x0=x0, duration=args.duration)
        if record:
            from armstack.systems import frame_run, write_replay
            from armstack.systems.scene import framing_points

            draw_target(meshcat, loop.visualizer, trace, p0, args)
            qs = trace.x[:, : arm.nq]
            frame_run(meshcat, arm, qs, extra_points=framing_points(scene, arm, qs))
            write_replay(meshcat, loop.visualizer, outputs["html"])
        name = block.get_name()
        solving = trace.diagnostics[name][:, 1] > 0 if label == NMPC_LABEL else None  # samples that ran iLQR
        results[label] = run_metrics(arm, trace, name, p0, args, solving=solving)

    errors = {label: m.pop("_error_m") for label, m in results.items()}
    model = CollisionModel(arm, scene, self_collision=False)
    ik_clearance = float(model.distances_along(np.ascontiguousarray(qs_ik))[0].min())
    tool_to_sphere = float(np.linalg.norm(p_ik - np.asarray(sphere.position), axis=1).min() - sphere.radius)
    ok = {label: bool(results[label]["tracking_rms_mm"] <= 1e3 * args.rms_limit and results[label]["margin_kept"]
                      and not results[label]["collided"] and results[label]["torque_limits_respected"])
          for label in MPCS}
    pd = results[PD_LABEL]
    baseline_worse = {"collided": pd["collided"],
                      "larger_rms": all(pd["tracking_rms_mm"] > results[label]["tracking_rms_mm"] for label in MPCS)}
    summary = {"task": "track", "robot": arm.name, "p0_m": p0, "q0": q0,
               "circle": {"radius_m": args.radius, "frequency_hz": args.frequency, "plane": "x = x0",
                          "speed_m_s": 2 * np.pi * args.radius * args.frequency},
               "obstacle": {"center_m": sphere.position, "radius_m": sphere.radius,
                            "above_forearm_m": offset, "placement_depth_m": args.depth,
                            "ik_path_min_clearance_m": ik_clearance,
                            "ik_tool_point_clearance_m": tool_to_sphere},
               "ik_reference": {"dt": IK_DT, "max_error_m": ik_error},
               "margin_m": args.margin, "tolerance_m": args.tolerance, "settle_s": args.settle,
               "rms_limit_mm": 1e3 * args.rms_limit, "plant_time_step_s": PLANT_STEP,
               "mpc": {"dt": args.dt, "horizon": args.horizon, "task_weight": args.weight,
                       "qp_backend": blocks[QP_LABEL][0].mpc.backend, "activation_m": args.activation,
                       "nmpc_iterations": args.iterations, "nmpc_substeps": args.substeps,
                       "nmpc_lagrangian": blocks[NMPC_LABEL][0].mpc.lagrangian},
               "constraint_rows": cs.m, "runs": results, "mpc_reached": ok,
               "baseline_worse": baseline_worse, "outputs": outputs}
    lines = [f"{arm.name}: target on a circle r = {args.radius:g} m at {args.frequency:g} Hz "
             f"({summary['circle']['speed_m_s']:.3f} m/s) from p0 = {np.round(p0, 3).tolist()}; sphere r = "
             f"{sphere.radius:g} m at {np.round(sphere.position, 3).tolist()} (the IK reference's clearance "
             f"{ik_clearance:+.3f} m over the run, its tool point's {tool_to_sphere:+.3f} m); margin {args.margin:g} m, tracking "
             f"from t = {args.settle:g} s", *table(results)]
    if ik_error > 1e-3:
        lines.append(f"the IK reference misses the circle by up to {1e3 * ik_error:.1f} mm: out of reach")
    lines.append(f"{PD_LABEL}: " + ("collided" if pd["collided"] else "did not collide") +
                 f" (Drake clearance {_fmt(pd['drake_min_clearance_m']['scene'])} m), tracking RMS "
                 f"{pd['tracking_rms_mm']:.2f} mm: " + (
                     "larger than both MPCs'" if baseline_worse["larger_rms"] else "not larger than both MPCs'"))
    for label in MPCS:
        if not ok[label]:
            lines.append(f"{label}: missed (RMS {results[label]['tracking_rms_mm']:.2f} mm, Drake clearance "
                         f"{_fmt(results[label]['drake_min_clearance_m']['scene'])} m)")
    criterion = (f"both MPC runs: tracking RMS <= {1e3 * args.rms_limit:g} mm after {args.settle:g} s, Drake's "
                 f"arm-obstacle clearance >= {args.margin:g} - {args.tolerance:g} m and self clearance > 0 "
                 "throughout, |u| <= limit")
    title = f"{arm.name}: follow a target on a circle past a sphere (Drake plant)"
    return finish_task(outputs, summary, reached=all(ok.values()), criterion=criterion, lines=lines,
                       plot=lambda path: plot(path, runs, {k: {"_error_m": v} for k, v in errors.items()}, args,
                                              title))


if __name__ == "__main__":
    main()
