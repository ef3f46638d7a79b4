"""models.scene_files: scene files and the shipped scenes."""

import numpy as np
import pytest

from armstack.models import SCENES, errors, load_scene
from armstack.models.scene import Box, Capsule, ConvexMesh, Cylinder


def test_shipped_scenes_load():
    assert {"shelf", "table_post"} <= set(SCENES)
    shelf = load_scene("shelf")
    assert shelf["shelf_board_low"].position == pytest.approx((0.65, 0, 0.30))
    assert all(isinstance(o, Box) for o in shelf)
    assert isinstance(load_scene("table_post")["post"], Cylinder)


URDF = """<robot name="w"><link name="world"/>
<link name="a"><collision><origin xyz="0 0 0.5" rpy="0 0 1.5707963267948966"/>{geom}</collision></link>
<joint name="j" type="{jtype}"><parent link="world"/><child link="a"/><origin xyz="1 0 0"/></joint></robot>"""


def _write(tmp_path, geom="<geometry><box size='0.1 0.2 0.3'/></geometry>", jtype="fixed", name="w.urdf"):
    p = tmp_path / name
    p.write_text(URDF.format(geom=geom, jtype=jtype))
    return p


def test_urdf_poses_compose(tmp_path):
    s = load_scene(_write(tmp_path))
    (box,) = s
    assert np.allclose(box.position, [1, 0, 0.5]) and np.allclose(box.rpy, [0, 0, np.pi / 2])
    cap = load_scene(_write(tmp_path, "<geometry><drake:capsule xmlns:drake='http://drake.mit.edu' radius='0.1' "
                                      "length='0.2'/></geometry>"))
    assert isinstance(cap.obstacles[0], Capsule)


def test_mesh_element(tmp_path):
    import trimesh

    trimesh.creation.box((0.1, 0.1, 0.1)).export(tmp_path / "m.obj")
    s = load_scene(_write(tmp_path, "<geometry><mesh filename='m.obj' scale='2 2 2'/></geometry>"))
    assert isinstance(s.obstacles[0], ConvexMesh) and np.allclose(s.obstacles[0].vertices.max(0), 0.1)


@pytest.mark.parametrize("kwargs, match", [
    (dict(jtype="revolute"), "joint 'j'.*fixed"),
    (dict(geom="<geometry><cone radius='1'/></geometry>"), "link 'a'.*unknown geometry <cone>"),
    (dict(geom="<geometry><sphere radius='x'/></geometry>"), "link 'a'.*sphere radius"),
    (dict(geom="<geometry><box size='0.1 -1 0.1'/></geometry>"), "link 'a'.*size"),
])
def test_bad_elements_are_refused_naming_them(tmp_path, kwargs, match):
    with pytest.raises(errors.SpecError, match=match):
        load_scene(_write(tmp_path, **kwargs))


def test_unknown_scene_name_lists_the_shipped_ones():
    with pytest.raises(errors.UnknownNameError, match="shelf"):
        load_scene("kitchen")


def test_sdf(tmp_path):
    p = tmp_path / "w.sdf"
    p.write_text("""<sdf version="1.7"><world name="w"><model name="m"><static>true</static><pose>1 0 0 0 0 0</pose>
    <link name="l"><pose>0 0 0.5 0 0 0</pose><collision name="c"><geometry><capsule><radius>0.1</radius>
    <length>0.3</length></capsule></geometry></collision></link></model></world></sdf>""")
    (c,) = load_scene(p)
    assert isinstance(c, Capsule) and np.allclose(c.position, [1, 0, 0.5]) and c.name == "c"
