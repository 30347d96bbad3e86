"""Property tests of the bindings (Debian's python3-hypothesis): whatever the dtype, memory layout,
shape or size of an array a user passes, a binding either computes what it computes on the
contiguous float64 copy, bit for bit, or raises a typed dse error that names what was wrong:
never a crash, a silent NaN or an untyped exception."""

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis", reason="python3-hypothesis is not installed (scripts/setup.sh)")
from hypothesis import given, settings, strategies as st  # noqa: E402

import dse  # noqa: E402

CHAIN = dse.Chain.fr3()
READY = np.asarray(dse.fr3_ready_pose(), dtype=np.float64)
# Few examples a property, no deadline (the first call of a session warms the pool), no database
# written into the tree; the same examples on every run.
PROPERTY = settings(max_examples=40, deadline=None, database=None, derandomize=True)

DTYPES = [np.float64, np.float32, np.int64, np.int32, np.int16]
LAYOUTS = ["c", "fortran", "strided", "reversed"]


def configurations(count, horizon, seed):
    """Joint trajectories near the ready pose, within the joint limits."""
    rng = np.random.default_rng(seed)
    return READY + 0.3 * rng.standard_normal((count, horizon, READY.size))


def in_layout(x, layout):
    """The same values as x in another memory layout (each a view or copy numpy users make)."""
    if layout == "fortran":
        return np.asfortranarray(x)
    if layout == "strided":  # every other element of a larger buffer
        wide = np.zeros(x.shape[:-1] + (2 * x.shape[-1],), dtype=x.dtype)
        wide[..., ::2] = x
        return wide[..., ::2]
    if layout == "reversed":  # negative strides on the first two axes
        return np.ascontiguousarray(x[::-1, ::-1])[::-1, ::-1]
    return np.ascontiguousarray(x)


shapes = st.tuples(st.integers(0, 4), st.integers(1, 6))


@PROPERTY
@given(shape=shapes, dtype=st.sampled_from(DTYPES), layout=st.sampled_from(LAYOUTS), seed=st.integers(0, 2**31))
def test_fk_features_see_the_values_whatever_the_dtype_and_layout(shape, dtype, layout, seed):
    values = configurations(*shape, seed)
    if np.issubdtype(dtype, np.integer):
        values = np.round(values)  # integer radians: what the user's array holds after the cast
    x = in_layout(values.astype(dtype), layout)
    expected = CHAIN.fk_features(np.ascontiguousarray(x, dtype=np.float64))
    got = CHAIN.fk_features(x)
    assert got.shape == (shape[0], CHAIN.num_control_points, shape[1], 3)
    assert np.array_equal(got, expected)
    assert np.isfinite(got).all()


@PROPERTY
@given(shape=st.tuples(st.integers(1, 4), st.integers(1, 6)), data=st.data(),
       bad=st.sampled_from([np.nan, np.inf, -np.inf]), layout=st.sampled_from(LAYOUTS))
def test_a_non_finite_joint_is_named(shape, data, bad, layout):
    x = configurations(*shape, 7)
    i = data.draw(st.integers(0, shape[0] - 1))
    k = data.draw(st.integers(0, shape[1] - 1))
    j = data.draw(st.integers(0, READY.size - 1))
    x[i, k, j] = bad
    with pytest.raises(dse.InvalidArgument, match=f"trajectory {i}, waypoint {k}, joint {j} is"):
        CHAIN.fk_features(in_layout(x, layout))
    with pytest.raises(dse.InvalidArgument):
        dse.TrajectoryDataset(in_layout(x, layout))


@PROPERTY
@given(joints=st.integers(0, 12).filter(lambda n: n != 7), rank=st.sampled_from([2, 3]))
def test_a_wrong_number_of_joints_is_a_dimension_mismatch(joints, rank):
    x = np.zeros((2, 3, joints)) if rank == 3 else np.zeros((3, joints))
    with pytest.raises(dse.DimensionMismatch):
        CHAIN.fk_features(x)


@PROPERTY
@given(n=st.integers(2, 5), m=st.integers(2, 5), horizon=st.integers(1, 5), seed=st.integers(0, 2**31),
       layout=st.sampled_from(LAYOUTS), gamma=st.floats(1.0, 1e3))
def test_mmd_fk_is_symmetric_order_free_and_layout_free(n, m, horizon, seed, layout, gamma):
    x, y = configurations(n, horizon, seed), configurations(m, horizon, seed + 1)
    value = dse.mmd_fk(CHAIN, x, y, gamma)
    assert np.isfinite(value)
    assert dse.mmd_fk(CHAIN, in_layout(x, layout), in_layout(y, layout), gamma) == value
    assert dse.mmd_fk(CHAIN, y, x, gamma) == pytest.approx(value, rel=1e-12, abs=1e-15)
    order = np.random.default_rng(seed).permutation(n)
    assert dse.mmd_fk(CHAIN, x[order], y, gamma) == pytest.approx(value, rel=1e-12, abs=1e-15)
    # The V-statistic is a squared norm in the kernel's feature space: never negative.
    assert dse.mmd_fk(CHAIN, x, y, gamma, statistic="v") >= -1e-15


@PROPERTY
@given(gamma=st.sampled_from([0.0, -1.0, np.nan, np.inf, -np.inf]))
def test_a_bad_kernel_width_is_named(gamma):
    x = configurations(3, 4, 1)
    with pytest.raises(dse.InvalidArgument, match="gamma"):
        dse.mmd_fk(CHAIN, x, x, gamma)


@PROPERTY
@given(shape=shapes.filter(lambda s: s[0] > 0), dtype=st.sampled_from(DTYPES), layout=st.sampled_from(LAYOUTS),
       seed=st.integers(0, 2**31))
def test_a_dataset_holds_the_values_it_was_given(shape, dtype, layout, seed):
    x = in_layout(configurations(*shape, seed).astype(dtype), layout)
    dataset = dse.TrajectoryDataset(x)
    assert np.array_equal(dataset.trajectories, np.asarray(x, dtype=np.float64))


@PROPERTY
@given(count=st.one_of(st.integers(-3, 0), st.integers(10**11, 10**15)))
def test_a_demonstration_count_out_of_reach_is_refused_before_allocating(count):
    with pytest.raises(dse.InvalidArgument, match="count"):
        dse.generate_demonstrations(CHAIN, "LineX", count)
