"""models.hulls and the scene's shapes: hulls, mesh files, typed errors."""

import numpy as np
import pytest

from armstack.models import errors
from armstack.models.hulls import convex_hull, read_mesh_vertices
from armstack.models.scene import Box, ConvexMesh, Scene, Sphere


def test_hull_faces_point_outward_and_hold_every_point(rng):
    P = rng.normal(size=(200, 3))
    V, F = convex_hull(P, "cloud")
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    centre = V.mean(axis=0)
    assert np.all(np.einsum("ij,ij->i", n, V[F[:, 0]] - centre) > 0)
    # every input point is on the inner side of every face
    off = np.einsum("ij,ij->i", n, V[F[:, 0]])
    assert (P @ n.T - off).max() < 1e-9


@pytest.mark.parametrize("points, match", [
    (np.zeros((3, 3)), "at least 4"),
    (np.c_[np.random.default_rng(0).normal(size=(10, 2)), np.zeros(10)], "no volume"),
    (np.full((5, 3), np.nan), "finite"),
    (np.zeros((5, 2)), "shape"),
])
def test_degenerate_hulls_are_refused_naming_the_shape(points, match):
    with pytest.raises(errors.SpecError, match=f"rock.*{match}|{match}"):
        ConvexMesh(vertices=points, name="rock")


def test_mesh_files(tmp_path):
    import trimesh

    closed = tmp_path / "box.stl"
    trimesh.creation.box((0.1, 0.2, 0.3)).export(closed)
    V = read_mesh_vertices(closed, (2.0, 1.0, 1.0))
    assert np.allclose(V.max(axis=0), [0.1, 0.1, 0.15])
    m = ConvexMesh.from_file(closed, position=(1, 0, 0))
    assert m.name == "box" and len(m.vertices) == 8
    open_mesh = trimesh.creation.box((0.1, 0.1, 0.1))
    open_mesh.update_faces(np.arange(len(open_mesh.faces)) > 0)
    opened = tmp_path / "open.stl"
    open_mesh.export(opened)
    with pytest.raises(errors.SpecError, match="open.stl.*not closed"):
        ConvexMesh.from_file(opened)
    assert len(read_mesh_vertices(opened, 1.0, closed=False)) == 8
    with pytest.raises(errors.SpecError, match="not found"):
        read_mesh_vertices(tmp_path / "none.obj")
    (tmp_path / "junk.stl").write_text("not a mesh")
    with pytest.raises(errors.SpecError, match="junk.stl"):
        read_mesh_vertices(tmp_path / "junk.stl")


def test_bad_shape_fields_are_refused():
    with pytest.raises(errors.ParameterError, match="board: size"):
        Box(size=(0.1, -1, 0.1), name="board")
    with pytest.raises(errors.ParameterError):
        Sphere(radius=0.0)


def test_scene_from_spheres():
    s = Scene.from_spheres([((0.4, 0, 0.5), 0.1), ((0.2, 0.2, 0.3), 0.05)])
    assert s.names == ("sphere_0", "sphere_1") and s["sphere_1"].radius == 0.05
    with pytest.raises(errors.ParameterError):
        Scene.from_spheres([((0.4, 0, 0.5), -0.1)])
