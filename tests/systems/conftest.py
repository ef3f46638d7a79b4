"""Fixtures shared by the Drake systems tests."""

import numpy as np
import pytest


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    """One mesh/URDF cache for the session, outside the user's home."""
    return tmp_path_factory.mktemp("armstack_cache")


@pytest.fixture(scope="session")
def panda():
    """The Panda as ``models.load_arm("panda")`` loads it, once per session."""
    from armstack import models

    return models.load_arm("panda")


# A cube's corners, with one corner cut off: a convex mesh that is no box.
POST = np.array([[x, y, z] for x in (-0.04, 0.04) for y in (-0.04, 0.04) for z in (-0.1, 0.1)][:-1]
                + [[0.04, 0.04, 0.02], [0.04, 0.0, 0.1], [0.0, 0.04, 0.1]])


def make_workspace_scene():
    """Obstacles of every kind around a Panda at its base: a shelf, a ball, a rod,
    a capsule and a post (a convex mesh), posed with rotations."""
    from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder, Scene, Sphere

    return Scene((
        Box(name="shelf", size=(0.3, 0.6, 0.02), position=(0.55, 0.0, 0.35), rpy=(0.05, -0.1, 0.3)),
        Sphere(name="ball", radius=0.06, position=(0.35, 0.35, 0.6)),
        Cylinder(name="rod", radius=0.025, length=0.5, position=(0.4, -0.35, 0.4), rpy=(1.2, 0.0, 0.4)),
        Capsule(name="pill", radius=0.04, length=0.2, position=(-0.3, 0.3, 0.7), rpy=(0.0, 0.7, 0.0)),
        ConvexMesh(name="post", vertices=POST, position=(-0.35, -0.35, 0.3), rpy=(0.2, 0.1, -0.5)),
    ), name="workspace")


@pytest.fixture(scope="session")
def workspace_scene():
    """``make_workspace_scene()``, once per session."""
    return make_workspace_scene()
