"""Every dse failure reaches Python as a subclass of dse.Error with the C++ message."""

import numpy as np
import pytest

import dse


def test_hierarchy_mirrors_the_cpp_one():
    assert issubclass(dse.InvalidArgument, dse.Error) and issubclass(dse.InvalidArgument, ValueError)
    assert issubclass(dse.DimensionMismatch, dse.InvalidArgument)
    assert issubclass(dse.ParseError, dse.Error)
    assert issubclass(dse.IoError, dse.Error) and issubclass(dse.IoError, OSError)
    assert issubclass(dse.NumericalError, dse.Error) and issubclass(dse.NumericalError, ArithmeticError)
    assert not issubclass(dse.ParseError, dse.InvalidArgument)


def test_missing_file_is_an_io_error_naming_it(tmp_path):
    path = tmp_path / "absent.npy"
    with pytest.raises(dse.IoError, match="absent.npy"):
        dse.TrajectoryDataset.load(path)


def test_malformed_npy_is_a_parse_error_naming_file_and_field(tmp_path):
    path = tmp_path / "two_d.npy"
    np.save(path, np.zeros((3, 7)))  # a trajectory file must be (count, horizon, dof)
    with pytest.raises(dse.ParseError) as caught:
        dse.TrajectoryDataset.load(path)
    assert "two_d.npy" in str(caught.value) and "(count, horizon, dof)" in str(caught.value)


def test_wrong_dof_names_the_file(tmp_path):
    path = tmp_path / "six.npy"
    np.save(path, np.zeros((2, 4, 6)))
    with pytest.raises(dse.ParseError, match="six.npy"):
        dse.TrajectoryDataset.load(path, expected_dof=7)


def test_bad_urdf_is_a_parse_error_naming_the_element():
    xml = "<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='banana'>" \
          "<parent link='a'/><child link='b'/></joint></robot>"
    with pytest.raises(dse.ParseError, match="my.urdf"):
        dse.Chain.from_urdf_string(xml, source_name="my.urdf")


def test_corrupt_policy_file_is_a_parse_error(tmp_path, circle_policy):
    path = tmp_path / "p.dsepol"
    circle_policy.save(path)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(dse.ParseError, match="p.dsepol"):
        dse.Policy.load(path)


def test_shape_errors_are_dimension_mismatches(chain):
    with pytest.raises(dse.DimensionMismatch, match="joints per waypoint"):
        chain.fk_features(np.zeros((2, 5, 6)))
    with pytest.raises(dse.DimensionMismatch):
        chain.control_point_positions(np.zeros(6))


def test_domain_errors_are_invalid_arguments(chain, circle):
    with pytest.raises(dse.InvalidArgument, match="gamma"):
        dse.mmd_fk(chain, circle.trajectories, circle.trajectories, -1.0)
    with pytest.raises(dse.InvalidArgument, match="statistic"):
        dse.mmd_fk(chain, circle.trajectories, circle.trajectories, 1.0, statistic="w")
    with pytest.raises(dse.InvalidArgument, match="unknown skill"):
        dse.generate_demonstrations(chain, "NoSuchSkill", 2)
    # Refused before anything is allocated (it was MemoryError from std::bad_alloc).
    with pytest.raises(dse.InvalidArgument, match="count = 1000000000000 of 1792 bytes each"):
        dse.generate_demonstrations(chain, "CircleX", 10**12)


def test_numerical_error_for_coinciding_trajectories(chain, circle):
    same = np.repeat(circle.trajectories[:1], 4, axis=0)
    with pytest.raises(dse.NumericalError, match="median"):
        dse.median_heuristic_gamma(chain, same)
