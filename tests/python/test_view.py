"""dse.write_view: the 3-D viewer page of groups of trajectories, written from Python. The page's
scene is read back from the file (the JSON inside it) and checked against the chain's kinematics;
the page itself in a browser: tests/browser."""

import base64
import json
import re
import struct

import numpy as np
import pytest

import dse

SCENE = re.compile(r'<script id="dse-view-data" type="application/json">(.*?)</script>', re.S)


def scene_of(path):
    return json.loads(SCENE.search(path.read_text()).group(1))


def test_the_page_holds_every_group_in_order_with_its_figures(tmp_path):
    chain = dse.Chain.fr3()
    demos = dse.generate_demonstrations(chain, "LineX", 3, horizon=8, seed=1)
    rollouts = demos.trajectories + 0.01
    path = tmp_path / "view.html"
    dse.write_view(path, chain, {"demos": demos, "dse": rollouts}, figures={"dse": {"path error [mm]": [1.0, 2.5, 4.0]}},
                   title="from Python")
    text = path.read_text()
    assert "three.js 0.180.0" in text and "@DSE_VIEW_DATA@" not in text
    scene = scene_of(path)
    assert scene["title"] == "from Python"
    assert scene["robot"] == "fr3_link0 -> fr3_link8"
    assert [g["name"] for g in scene["groups"]] == ["demos", "dse"]
    dse_group = scene["groups"][1]["trajectories"]
    assert [t["figures"] for t in dse_group] == [[["path error [mm]", v]] for v in (1.0, 2.5, 4.0)]
    assert scene["groups"][0]["trajectories"][0]["figures"] == []
    # The last point of every waypoint is the flange: the tip of the chain's control points.
    xyz = np.asarray(dse_group[2]["xyz"]).reshape(8, 9, 3)
    tips = chain.control_point_positions(rollouts[2])[:, -1, :]
    np.testing.assert_allclose(xyz[:, -1, :], tips, atol=6e-5)  # 0.1 mm rounding
    np.testing.assert_array_equal(xyz[:, 0, :], 0.0)


def test_bad_groups_and_figures_name_what_is_wrong(tmp_path):
    chain = dse.Chain.fr3()
    q = np.tile(dse.fr3_ready_pose(), (2, 4, 1))
    out = tmp_path / "v.html"
    with pytest.raises(dse.DimensionMismatch, match="group 'x': 6 joints per waypoint, the chain has 7"):
        dse.write_view(out, chain, {"x": q[:, :, :6]})
    with pytest.raises(dse.DimensionMismatch, match="'x': figure 'e' has 3 values for 2 trajectories"):
        dse.write_view(out, chain, {"x": q}, figures={"x": {"e": [1, 2, 3]}})
    with pytest.raises(dse.InvalidArgument, match="figures of 'y', which is no group"):
        dse.write_view(out, chain, {"x": q}, figures={"y": {"e": [1, 2]}})
    bad = q.copy()
    bad[1, 2, 5] = np.nan
    with pytest.raises(dse.InvalidArgument, match="'x': trajectory 1, waypoint 2, joint 5 is nan"):
        dse.write_view(out, chain, {"x": bad})
    with pytest.raises(dse.InvalidArgument, match="no group to draw"):
        dse.write_view(out, chain, {})
    template = tmp_path / "t.html"
    template.write_text("<html></html>")
    with pytest.raises(dse.ParseError, match="t.html: not a viewer page template"):
        dse.write_view(out, chain, {"x": q}, page_template=template)
    assert not out.exists()


def test_the_urdfs_stl_meshes_go_into_the_page(tmp_path):
    # A two-joint arm whose upper link is an STL triangle of its package, found through mesh_path.
    mesh = tmp_path / "packages" / "pybot" / "meshes" / "tri.stl"
    mesh.parent.mkdir(parents=True)
    corners = [(0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.1, 0.0)]
    mesh.write_bytes(b"python test".ljust(80, b"\0") + struct.pack("<I", 1) + struct.pack("<3f", 0, 0, 1) +
                     b"".join(struct.pack("<3f", *c) for c in corners) + b"\0\0")
    urdf = tmp_path / "urdf" / "pybot.urdf"
    urdf.parent.mkdir()
    urdf.write_text("""<robot name="pybot"><link name="base"/>
      <link name="upper"><visual><geometry><mesh filename="package://pybot/meshes/tri.stl"/></geometry></visual></link>
      <link name="tip"/>
      <joint name="a" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.2"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="b" type="revolute"><parent link="upper"/><child link="tip"/><origin xyz="0 0 0.3"/>
        <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint></robot>""")
    chain = dse.Chain.from_urdf(urdf)
    q = np.zeros((1, 3, 2))
    q[0, :, 0] = [0.0, 0.5, 1.0]
    out = tmp_path / "view.html"
    dse.write_view(out, chain, {"g": q}, urdf=urdf)  # the package is not above the URDF: a note
    scene = scene_of(out)
    assert "meshes" not in scene and "quat" not in scene["groups"][0]["trajectories"][0]
    assert scene["notes"][0][0] == "upper" and "not found" in scene["notes"][0][1]
    dse.write_view(out, chain, {"g": q}, urdf=urdf, mesh_path=[tmp_path / "packages"])
    scene = scene_of(out)
    assert scene["posed"] == [1] and "notes" not in scene
    (m,) = scene["meshes"]
    assert (m["link"], m["point"], m["file"], m["vertexCount"], m["triangleCount"]) == ("upper", 1, "tri.stl", 3, 1)
    vertices = np.frombuffer(base64.b64decode(m["vertices"]), dtype="<f4").reshape(3, 3)
    np.testing.assert_array_equal(vertices, np.asarray(corners, dtype=np.float32))
    quat = np.asarray(scene["groups"][0]["trajectories"][0]["quat"]).reshape(3, 4)  # x y z w: a turn about z
    np.testing.assert_allclose(quat, [[0, 0, np.sin(a / 2), np.cos(a / 2)] for a in (0.0, 0.5, 1.0)], atol=1e-5)
