"""The unicycle in Drake: a continuous-time plant LeafSystem, its drive-to-goal
block, closed loops with any armstack controller block, and a Meshcat replay
of a box driving on the ground plane.

    controller --[v, omega]--> saturation --> UnicyclePlant --x--> controller
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, Saturation

from armstack.models.checks import expect_positive, expect_vector
from armstack.models.unicycle import Unicycle
from armstack.systems.builder import build_diagram
from armstack.systems.controllers import SampledController
from armstack.systems.diagram import Trace, log_samples


class UnicyclePlant(LeafSystem):
    """xdot = [v cos(theta), v sin(theta), omega].

    .. pydrake_system::

        name: UnicyclePlant
        input_ports:
        - control
        output_ports:
        - state
    """

    def __init__(self):
        super().__init__()
        self._u = self.DeclareVectorInputPort("control", 2)
        self._x = self.DeclareContinuousState(3)
        self.DeclareStateOutputPort("state", self._x)
        self.set_name("unicycle")

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        derivatives.get_mutable_vector().SetFromVector(Unicycle.continuous(x, self._u.Eval(context)))


class DriveController(SampledController):
    """``stack.drive.DriveToGoal`` as a block (state -> [v, omega]).

    .. pydrake_system::

        name: DriveController
        input_ports:
        - state
        output_ports:
        - torque
        - compute_time
    """

    def __init__(self, drive, *, period: float = 0.05, name: str = "drive_to_goal"):
        self.drive = drive
        super().__init__(3, 2, period, has_desired_state=False)
        self.set_name(name)

    def compute(self, t, x, x_ref, memory):
        return self.drive.control(x), memory


def simulate_unicycle(controller, *, x0, duration: float, unicycle: Unicycle, log_period: float = 0.05) -> Trace:
    """Run a controller block on the unicycle plant; the control is saturated
    at the unicycle's bounds.  Returns a ``Trace`` (u as [v, omega]; the
    block's ``compute_time`` and, for an MPC block, ``diagnostics`` per sample)."""
    x0 = expect_vector(x0, 3, "x0")
    duration = expect_positive(duration, "duration")
    builder = DiagramBuilder()
    plant = builder.AddSystem(UnicyclePlant())
    builder.AddSystem(controller)
    sat = builder.AddNamedSystem("saturation", Saturation(unicycle.u_lower, unicycle.u_upper))
    builder.Connect(plant.get_output_port(), controller.get_state_input_port())
    builder.Connect(controller.get_torque_output_port(), sat.get_input_port())
    builder.Connect(sat.get_output_port(), plant.get_input_port())
    logs = {k: LogVectorOutput(p, builder, log_period) for k, p in
            {"x": plant.get_output_port(), "u_cmd": controller.get_torque_output_port(), "u": sat.get_output_port()}.items()}
    samples = {controller.get_name(): log_samples(builder, controller)}
    diagram = build_diagram(builder, name=f"unicycle_{controller.get_name()}")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.GetMyMutableContextFromRoot(context).SetContinuousState(x0)
    simulator.AdvanceTo(duration)
    return Trace.from_logs(logs, context, unicycle.u_upper, samples=samples)


def write_unicycle_replay(path, runs: dict, goal, *, fps: int = 20):
    """A Meshcat replay of the runs (label -> Trace): one coloured box per run
    driving on the ground, the goal as a sphere; written atomically."""
    from pydrake.geometry import Box, MeshcatAnimation, Rgba, Sphere
    from pydrake.math import RigidTransform, RotationMatrix

    from armstack.systems.files import atomic_write_text, check_writable
    from armstack.systems.replay import frame_path, make_meshcat

    check_writable(path)
    meshcat = make_meshcat()
    colors = [Rgba(0.12, 0.47, 0.71, 1), Rgba(1.0, 0.5, 0.05, 1), Rgba(0.17, 0.63, 0.17, 1), Rgba(0.84, 0.15, 0.16, 1)]
    meshcat.SetObject("/goal", Sphere(0.05), Rgba(0.9, 0.1, 0.1, 1))
    meshcat.SetTransform("/goal", RigidTransform([goal[0], goal[1], 0.05]))
    anim = MeshcatAnimation(fps)
    T = max(tr.t[-1] for tr in runs.values())
    frames = int(T * fps) + 1
    for i, (label, tr) in enumerate(runs.items()):
        name = f"/robots/{i}"
        meshcat.SetObject(name, Box(0.2, 0.12, 0.06), colors[i % len(colors)])
        for f in range(frames):
            x = tr.x[min(np.searchsorted(tr.t, f / fps), len(tr.t) - 1)]
            anim.SetTransform(f, name, RigidTransform(RotationMatrix.MakeZRotation(x[2]), [x[0], x[1], 0.03]))
    meshcat.SetAnimation(anim)
    for i, tr in enumerate(runs.values()):  # each run's path, drawn on the ground in its box's colour
        meshcat.SetLine(f"/paths/{i}", np.c_[tr.x[:, :2], np.full(len(tr.t), 0.005)].T, 2.0, colors[i % len(colors)])
    xs = np.concatenate([tr.x[:, :2] for tr in runs.values()] + [np.asarray(goal)[None, :2]])
    frame_path(meshcat, xs)  # camera target and distance from the paths' bounding box
    return atomic_write_text(path, meshcat.StaticHtml())
