"""armstack.systems: Drake systems around the arm (plant, controller blocks, diagrams)."""

from armstack.systems.plant import (
    MESHCAT_MESH_SUFFIXES,
    ArmPlant,
    add_arm_plant,
    arm_dof_indices,
    convert_mesh,
    default_cache_dir,
    drake_urdf,
    make_arm_plant,
    resolve_mesh_filename,
    strip_for_drake,
)

from armstack.systems.controllers import LQRController, MPCController, PIDController, SampledController, TrackingController
from armstack.systems.diagram import ClosedLoop, TorquePulse, Trace, build_closed_loop, simulate
from armstack.systems.faults import Faults

__all__ = [
    "MESHCAT_MESH_SUFFIXES",
    "ClosedLoop",
    "Faults",
    "LQRController",
    "MPCController",
    "PIDController",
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
