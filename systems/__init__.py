"""armstack.systems: Drake systems around the arm (plant, controller blocks, diagrams)."""

from armstack.systems.meshes import MESHCAT_MESH_SUFFIXES, convert_mesh, default_cache_dir, resolve_mesh_filename
from armstack.systems.plant import ArmPlant, add_arm_plant, arm_dof_indices, make_arm_plant
from armstack.systems.urdf_for_drake import drake_urdf, strip_for_drake

from armstack.systems.controllers import LQRController, MPCController, PIDController, SampledController, TrackingController
from armstack.systems.diagram import ClosedLoop, Trace, build_closed_loop, simulate
from armstack.systems.scenario import PlantScenario, TorquePulse

__all__ = [
    "MESHCAT_MESH_SUFFIXES",
    "ClosedLoop",
    "LQRController",
    "MPCController",
    "PIDController",
    "PlantScenario",
    "SampledController",
    "TorquePulse",
    "Trace",
    "TrackingController",
    "build_closed_loop",
    "simulate",
    "ArmPlant",
    "add_arm_plant",
    "arm_dof_indices",
    "convert_mesh",
    "default_cache_dir",
    "drake_urdf",
    "make_arm_plant",
    "resolve_mesh_filename",
    "strip_for_drake",
]
