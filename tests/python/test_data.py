"""Trajectory datasets, the normaliser and the temporal basis from Python."""

import numpy as np
import pytest

import dse


def test_arrays_in_and_out(circle):
    t = circle.trajectories
    assert t.shape == (24, 32, 7) and t.dtype == np.float64 and not t.flags.writeable
    assert np.shares_memory(t, circle.trajectories)  # a view of the dataset, not a copy
    np.testing.assert_array_equal(circle.observations, t[:, 0, :])
    assert circle.skill == "CircleX" and len(circle) == 24


@pytest.mark.parametrize("extension", [".npy", ".npz", ".csv"])
def test_save_load_round_trip_is_bit_identical(tmp_path, circle, extension):
    path = tmp_path / f"set{extension}"
    circle.save(path)
    loaded = dse.TrajectoryDataset.load(path, expected_dof=7)
    assert loaded.trajectories.tobytes() == circle.trajectories.tobytes()
    if extension == ".npz":
        assert (loaded.skill, loaded.dt) == (circle.skill, circle.dt)


def test_numpy_written_files_load(tmp_path):
    x = np.random.default_rng(0).uniform(-1, 1, (3, 5, 2))
    np.save(tmp_path / "mine.npy", x)
    np.testing.assert_array_equal(dse.TrajectoryDataset.load(tmp_path / "mine.npy").trajectories, x)
    fortran = np.asfortranarray(x)      # another layout: converted once on the way in
    np.testing.assert_array_equal(dse.TrajectoryDataset(fortran).trajectories, x)


def test_limits_are_checked_on_load(tmp_path, chain, circle):
    path = tmp_path / "set.npy"
    bad = np.array(circle.trajectories)
    bad[2, 3, 1] = 10.0
    dse.TrajectoryDataset(bad).save(path)
    with pytest.raises(dse.ParseError, match="set.npy"):
        dse.TrajectoryDataset.load(path, lower_limits=chain.lower_limits, upper_limits=chain.upper_limits)


def test_select_and_split(circle):
    picked = circle.select([3, 1, 3])
    np.testing.assert_array_equal(picked.trajectories, circle.trajectories[[3, 1, 3]])
    train, held = circle.split(5, seed=9)
    assert (train.count, held.count) == (19, 5)
    both = np.concatenate([train.trajectories, held.trajectories])
    assert sorted(map(bytes, both)) == sorted(map(bytes, circle.trajectories))
    again, _ = circle.split(5, seed=9)
    np.testing.assert_array_equal(again.trajectories, train.trajectories)


def test_normalizer_equals_numpy(circle):
    x = circle.trajectories
    n = dse.Normalizer.fit("minmax", x)
    lo, hi = x.min(axis=(0, 1)), x.max(axis=(0, 1))
    np.testing.assert_allclose(n.shift, (hi + lo) / 2, rtol=1e-15)
    np.testing.assert_allclose(n.scale, (hi - lo) / 2, rtol=1e-15)
    normalized = n.normalize(x)
    assert normalized.min() == pytest.approx(-1) and normalized.max() == pytest.approx(1)
    np.testing.assert_allclose(n.denormalize(normalized), x, atol=1e-15)
    g = dse.Normalizer.fit("gaussian", x)
    np.testing.assert_allclose(g.shift, x.reshape(-1, 7).mean(axis=0), rtol=1e-12)
    assert g.kind == "gaussian" and g == dse.Normalizer("gaussian", g.shift, g.scale)


def test_dct_basis_equals_numpy(circle):
    H, K = 32, 12
    b = dse.TemporalBasis.dct(H, K)
    h, k = np.arange(H)[:, None], np.arange(K)[None, :]
    phi = np.where(k == 0, np.sqrt(1 / H), np.sqrt(2 / H)) * np.cos(np.pi * (h + 0.5) * k / H)
    np.testing.assert_allclose(b.synthesis, phi, atol=1e-14)
    c = b.encode(circle.trajectories)
    assert c.shape == (24, K, 7)
    np.testing.assert_allclose(c, np.einsum("kh,bhj->bkj", phi.T, circle.trajectories), atol=1e-12)
    np.testing.assert_allclose(b.decode(c), np.einsum("hk,bkj->bhj", phi, c), atol=1e-12)


def test_schedule(schedule):
    assert schedule.num_train_steps == 100 and schedule.kind == "cosine"
    np.testing.assert_allclose(schedule.alpha_bars, np.cumprod(1 - schedule.betas), rtol=1e-12)
