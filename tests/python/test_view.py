"""dse.write_view: the 3-D viewer page of groups of trajectories, written from Python. The page's
scene is read back from the file (the JSON inside it) and checked against the chain's kinematics;
the page itself in a browser: tests/browser."""

import json
import re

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
