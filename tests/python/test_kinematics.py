"""Chains from URDF and forward kinematics of the control points, against the FR3's published
geometry (the positions of tests/kinematics/serial_chain_test.cpp) and finite differences."""

import numpy as np
import pytest

import dse

ZERO_POSE_ORIGINS = {"fr3_link1": (0, 0, 0.333), "fr3_link3": (0, 0, 0.649), "fr3_link4": (0.0825, 0, 0.649),
                     "fr3_link5": (0, 0, 1.033), "fr3_link7": (0.088, 0, 1.033), "fr3_link8": (0.088, 0, 0.926)}
READY_POSE_ORIGINS = {"fr3_link1": (0, 0, 0.333), "fr3_link3": (-0.2234, 0, 0.5564), "fr3_link4": (-0.1651, 0, 0.6148),
                      "fr3_link5": (0.2189, 0, 0.6973), "fr3_link7": (0.3069, 0, 0.6973)}


def test_urdf_file_gives_the_bundled_chain(chain):
    loaded = dse.Chain.from_urdf(dse.fr3_urdf_path())
    assert loaded.dof == 7 and loaded.joint_names == chain.joint_names
    assert loaded.link_names[-1] == "fr3_link8" and loaded.base_link == "fr3_link0"
    q = dse.fr3_ready_pose() + 0.1
    np.testing.assert_allclose(loaded.tip_pose(q), chain.tip_pose(q), atol=1e-12)


def test_zero_pose_matches_published_geometry(chain):
    for link, p in ZERO_POSE_ORIGINS.items():
        np.testing.assert_allclose(chain.link_pose(np.zeros(7), link)[:3, 3], p, atol=1e-12, err_msg=link)
    np.testing.assert_allclose(chain.link_pose(np.zeros(7), 7)[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def test_ready_pose_matches_published_geometry(chain):
    q = dse.fr3_ready_pose()
    np.testing.assert_allclose(q, [0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])
    tip = chain.tip_pose(q)
    np.testing.assert_allclose(tip[:3, 3], (0.3069, 0, 0.5903), atol=1e-4)
    np.testing.assert_allclose(tip[:3, :3], [[0.7071, -0.7071, 0], [-0.7071, -0.7071, 0], [0, 0, -1]], atol=1e-4)
    for link, p in READY_POSE_ORIGINS.items():
        np.testing.assert_allclose(chain.link_pose(q, link)[:3, 3], p, atol=1e-4, err_msg=link)


def test_control_points_are_link_origins_plus_offsets(chain):
    q = dse.fr3_ready_pose()
    points = chain.control_point_positions(q)
    assert points.shape == (chain.num_control_points, 3)
    for m, (frame, offset) in enumerate(zip(chain.control_point_frames, chain.control_point_offsets)):
        pose = chain.link_pose(q, frame)
        np.testing.assert_allclose(points[m], pose[:3, :3] @ offset + pose[:3, 3], atol=1e-12)
    np.testing.assert_allclose(chain.control_point_weights.sum(), 1.0)


def test_batched_positions_and_features_agree(chain, circle):
    x = circle.trajectories[:3]
    features = chain.fk_features(x)                       # (count, M, H, 3)
    M, H = chain.num_control_points, circle.horizon
    assert features.shape == (3, M, H, 3)
    batched = chain.control_point_positions(x)            # (count, H, M, 3)
    np.testing.assert_array_equal(features, batched.transpose(0, 2, 1, 3))


def test_jacobians_match_central_differences(chain):
    q = dse.fr3_ready_pose() + np.linspace(-0.2, 0.3, 7)
    J = chain.control_point_jacobians(q)
    h = 1e-6
    numeric = np.empty_like(J)
    for j in range(7):
        e = np.zeros(7)
        e[j] = h
        numeric[:, j] = (chain.control_point_positions(q + e) - chain.control_point_positions(q - e)).ravel() / (2 * h)
    np.testing.assert_allclose(J, numeric, atol=1e-8)


def test_custom_control_points(chain):
    custom = chain.with_control_points([dse.ControlPoint("fr3_link8", [0, 0, 0.1], 3.0),
                                        dse.ControlPoint(4, weight=1.0)])
    np.testing.assert_allclose(custom.control_point_weights, [0.75, 0.25])
    q = dse.fr3_ready_pose()
    tip = chain.tip_pose(q)
    np.testing.assert_allclose(custom.control_point_positions(q)[0], tip[:3, 3] + tip[:3, 2] * 0.1, atol=1e-12)
    with pytest.raises(dse.InvalidArgument, match="nowhere"):
        chain.with_control_points([dse.ControlPoint("nowhere")])
