"""armstack.systems: Drake systems around the arm (plant, controller blocks, diagrams)."""

from systems.plant import (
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

__all__ = [
    "MESHCAT_MESH_SUFFIXES",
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
