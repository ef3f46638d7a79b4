"""armstack.systems: Drake systems around the arm (plant, controller blocks, diagrams, replays).

The face: the controller blocks (``PIDController``, ``LQRController``,
``TrackingController``, ``MPCController``, all ``SampledController`` s; the
same PD from Drake's C++ systems, ``DrakePDController``; the unicycle's
``DriveController``), the fault blocks (``MeasurementNoise``,
``SampleAndHold``), the closed loop (``build_closed_loop`` on a
``PlantScenario`` with ``TorquePulse`` disturbances, ``simulate`` giving a
``Trace``), the plant (``add_arm_plant``, ``make_arm_plant``) and the replay
of a run (``make_meshcat``, ``add_replay_recorder`` or
``add_meshcat_visualizer`` with ``start_recording``, then ``frame_run`` and
``write_replay``; ``add_goal_marker``, ``add_scene_points``, ``camera_pose``,
``frame_camera``, ``frame_path``); the scene in the plant (``add_scene``,
``add_arm_collision``; ``PlantScenario(scene=...)`` does both) and the
clearance of a run with Drake's own queries (``measure_clearance``, a
``MeasuredClearance``; ``simulate`` fills ``Trace.clearance``); a moving
task-space target for an MPC's ``target`` port (``TrajectoryPreview``,
``build_closed_loop(..., target=)``).
Meshes and URDF rewriting for Drake are imported from their modules
(``systems.meshes``, ``systems.urdf_for_drake``).
"""

from armstack.systems.controllers import LQRController, MPCController, PIDController, SampledController, TrackingController
from armstack.systems.clearance import MeasuredClearance, measure_clearance
from armstack.systems.diagram import ClosedLoop, Trace, build_closed_loop, simulate
from armstack.systems.drake_pd import DrakePDController
from armstack.systems.faults import MeasurementNoise, SampleAndHold
from armstack.systems.plant import ArmPlant, add_arm_plant, arm_dof_indices, make_arm_plant
from armstack.systems.replay import (add_goal_marker, add_meshcat_visualizer, add_replay_recorder, add_scene_points,
                                     camera_pose, frame_camera, frame_path, frame_run, make_meshcat, start_recording,
                                     write_replay)
from armstack.systems.scenario import PlantScenario, TorquePulse
from armstack.systems.scene import add_arm_collision, add_scene
from armstack.systems.targets import TrajectoryPreview
from armstack.systems.unicycle import DriveController, UnicyclePlant, simulate_unicycle, write_unicycle_replay

__all__ = [
    "ArmPlant",
    "MeasuredClearance",
    "ClosedLoop",
    "DrakePDController",
    "DriveController",
    "LQRController",
    "MPCController",
    "MeasurementNoise",
    "PIDController",
    "PlantScenario",
    "SampleAndHold",
    "SampledController",
    "TorquePulse",
    "Trace",
    "TrackingController",
    "TrajectoryPreview",
    "UnicyclePlant",
    "add_arm_collision",
    "add_arm_plant",
    "add_goal_marker",
    "add_meshcat_visualizer",
    "add_replay_recorder",
    "add_scene",
    "add_scene_points",
    "arm_dof_indices",
    "build_closed_loop",
    "camera_pose",
    "frame_camera",
    "frame_path",
    "frame_run",
    "make_meshcat",
    "make_arm_plant",
    "measure_clearance",
    "simulate",
    "simulate_unicycle",
    "start_recording",
    "write_replay",
    "write_unicycle_replay",
]
