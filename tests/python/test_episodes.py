"""Episode datasets (dse.read_episodes): robomimic HDF5 and Diffusion Policy zarr files written by
h5py and zarr themselves, episodes of different lengths and uneven time stamps, resampled to one
horizon and checked against the analytic trajectory they sample."""

import numpy as np
import pytest

h5py = pytest.importorskip("h5py", reason="python3-h5py is not installed (scripts/setup.sh)")
zarr = pytest.importorskip("zarr", reason="python3-zarr is not installed (scripts/setup.sh)")

import dse  # noqa: E402

READY = np.asarray(dse.fr3_ready_pose(), dtype=np.float64)
AMPLITUDE = 0.2 * np.linspace(0.5, 1.0, READY.size)
FREQUENCY = 2.0 * np.pi * np.linspace(0.3, 0.6, READY.size)  # rad/s, per joint
HORIZON = 32


def analytic(t, phase):
    """q(t) per joint: a slow sine about the ready pose, shifted per episode."""
    return READY + AMPLITUDE * np.sin(FREQUENCY * np.asarray(t)[:, None] + phase)


def recorded(count=10, seed=3):
    """(times, positions, phase) of `count` episodes of 20..47 samples at uneven time steps."""
    rng = np.random.default_rng(seed)
    episodes = []
    for e in range(count):
        samples = 20 + 3 * e
        times = 0.5 * e + np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.15, samples - 1))])
        phase = 0.3 * e
        episodes.append((times, analytic(times, phase), phase))
    return episodes


# Linear interpolation errs by at most h^2 / 8 max|q''| between samples h apart.
def interpolation_bound(times):
    h = np.diff(times).max()
    return h * h / 8 * (AMPLITUDE * FREQUENCY**2).max()


def write_robomimic(path, episodes, *, with_times=True, key="robot0_joint_pos"):
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        for e, (times, q, _) in enumerate(episodes):
            obs = data.create_group(f"demo_{e}").create_group("obs")
            obs.create_dataset(key, data=q)
            obs.create_dataset("robot0_eef_pos", data=np.zeros((q.shape[0], 3)))
            if with_times:
                obs.create_dataset("timestamp", data=times)


def write_replay_buffer(path, episodes, *, with_times=True, key="joint_pos"):
    root = zarr.open_group(str(path), mode="w")
    root.create_group("data").array(key, np.concatenate([q for _, q, _ in episodes]))
    if with_times:
        root["data"].array("timestamp", np.concatenate([t for t, _, _ in episodes]))
    root.create_group("meta").array("episode_ends", np.cumsum([q.shape[0] for _, q, _ in episodes]).astype(np.int64))


@pytest.mark.parametrize("layout", ["robomimic", "zarr"])
def test_episodes_are_resampled_in_time_to_the_analytic_trajectory(tmp_path, layout):
    episodes = recorded()
    if layout == "robomimic":
        path, key = tmp_path / "demo.hdf5", "robot0_joint_pos"
        write_robomimic(path, episodes)
    else:
        path, key = tmp_path / "replay.zarr", "joint_pos"
        write_replay_buffer(path, episodes)
    got = dse.read_episodes(path, key, HORIZON)
    assert got.resampled_by == "time"
    assert got.lengths == tuple(20 + 3 * e for e in range(10))
    q = got.dataset.trajectories
    assert q.shape == (10, HORIZON, 7)
    for e, (times, samples, phase) in enumerate(episodes):
        exact = analytic(np.linspace(times[0], times[-1], HORIZON), phase)
        error = np.abs(q[e] - exact).max()
        assert error <= interpolation_bound(times), (e, error)
        assert error > 0  # the grid falls between samples: interpolated, not copied
        assert np.array_equal(q[e, 0], samples[0]) and np.array_equal(q[e, -1], samples[-1])


def test_without_time_stamps_episodes_are_resampled_in_phase(tmp_path):
    # Evenly sampled episodes: the phase grid is the time grid, so the analytic check still holds.
    episodes = []
    for e in range(4):
        times = np.linspace(0.0, 1.0 + 0.2 * e, 25 + 5 * e)
        episodes.append((times, analytic(times, 0.1 * e), 0.1 * e))
    path = tmp_path / "demo.hdf5"
    write_robomimic(path, episodes, with_times=False)
    got = dse.read_episodes(path, "robot0_joint_pos", HORIZON)
    assert got.resampled_by == "phase"
    for e, (times, _, phase) in enumerate(episodes):
        exact = analytic(np.linspace(times[0], times[-1], HORIZON), phase)
        assert np.abs(got.dataset.trajectories[e] - exact).max() <= interpolation_bound(times)
    with pytest.raises(dse.ParseError, match="data/demo_0 has no time stamps"):
        dse.read_episodes(path, "robot0_joint_pos", HORIZON, by="time")
    # Uneven stamps resampled in phase are not the time grid: the choice matters, and is honoured.
    uneven = tmp_path / "uneven.hdf5"
    write_robomimic(uneven, recorded(3))
    by_time = dse.read_episodes(uneven, "robot0_joint_pos", HORIZON).dataset.trajectories
    by_phase = dse.read_episodes(uneven, "robot0_joint_pos", HORIZON, by="phase").dataset.trajectories
    assert np.abs(by_time - by_phase).max() > 1e-3


def test_resampling_keeps_the_ends_and_a_straight_line(tmp_path):
    line = np.linspace(0.0, 1.0, 7)[:, None] * np.ones((1, 3))
    out = dse.resample_episode(line, 13)
    assert np.allclose(out[:, 0], np.linspace(0.0, 1.0, 13), rtol=0, atol=1e-15)
    assert np.array_equal(dse.resample_episode(line, 7), line)
    assert dse.resample_episode(line[:1], 1).shape == (1, 3)


def test_the_episodes_feed_the_rest_of_dse(tmp_path):
    path = tmp_path / "replay.zarr"
    write_replay_buffer(path, recorded())
    demos = dse.read_episodes(path, "joint_pos", HORIZON, skill="sine").dataset
    chain = dse.Chain.fr3()
    gamma = dse.median_heuristic_gamma(chain, demos.trajectories)
    assert dse.mmd_fk(chain, demos.trajectories[:5], demos.trajectories[5:], gamma) < 0.5
    assert demos.skill == "sine"


def test_bad_files_get_typed_errors_naming_them(tmp_path):
    with pytest.raises(dse.IoError, match="missing.hdf5"):
        dse.read_episodes(tmp_path / "missing.hdf5", "q", 8)
    text = tmp_path / "notes.txt"
    text.write_text("not a dataset")
    with pytest.raises(dse.ParseError, match="neither an HDF5 file nor a zarr directory"):
        dse.read_episodes(text, "q", 8)
    good = tmp_path / "demo.hdf5"
    write_robomimic(good, recorded(2))
    with pytest.raises(dse.ParseError, match=r"data/demo_0/obs has no 'joints' \(it has \["):
        dse.read_episodes(good, "joints", 8)
    with pytest.raises(dse.InvalidArgument, match="by = 'fast'"):
        dse.read_episodes(good, "robot0_joint_pos", 8, by="fast")
    nan = recorded(2)
    nan[1][1][4, 2] = np.nan
    bad = tmp_path / "nan.hdf5"
    write_robomimic(bad, nan)
    with pytest.raises(dse.InvalidArgument, match="data/demo_1: sample 4, joint 2 is nan"):
        dse.read_episodes(bad, "robot0_joint_pos", 8)
    backwards = recorded(2)
    backwards[0][0][6] = backwards[0][0][5]
    stamps = tmp_path / "stamps.hdf5"
    write_robomimic(stamps, backwards)
    with pytest.raises(dse.InvalidArgument, match="data/demo_0: time stamps must increase strictly, sample 6"):
        dse.read_episodes(stamps, "robot0_joint_pos", 8)
    ends = tmp_path / "ends.zarr"
    write_replay_buffer(ends, recorded(2))
    zarr.open_group(str(ends), mode="a")["meta"]["episode_ends"][-1] = 5
    with pytest.raises(dse.ParseError, match="episode_ends"):
        dse.read_episodes(ends, "joint_pos", 8)
    with pytest.raises(dse.ParseError, match=r"no array data/q \(data/ has \['joint_pos', 'timestamp'\]\)"):
        dse.read_episodes(tmp_path / "ends.zarr", "q", 8)


def test_the_command_writes_what_dse_fewshot_reads(tmp_path, capsys):
    from dse import convert_episodes as episodes

    path = tmp_path / "demo.hdf5"
    write_robomimic(path, recorded())
    out = tmp_path / "demos.npy"
    assert episodes.main([str(path), "robot0_joint_pos", "--horizon", "32", "--out", str(out)]) == 0
    assert "10 episodes of 20-47 samples, resampled in time to 32 waypoints of 7 joints" in capsys.readouterr().out
    assert np.array_equal(np.load(out), dse.read_episodes(path, "robot0_joint_pos", 32).dataset.trajectories)
    assert episodes.main([str(path), "nothing", "--horizon", "32", "--out", str(tmp_path / "x.npy")]) == 1
    assert "data/demo_0/obs has no 'nothing'" in capsys.readouterr().err
    assert not (tmp_path / "x.npy").exists()
    with pytest.raises(SystemExit) as unknown:
        episodes.main([str(path), "k", "--horizon", "3", "--out", "y.npy", "--fast"])
    assert unknown.value.code == 2
    with pytest.raises(SystemExit) as helped:
        episodes.main(["--help"])
    assert helped.value.code == 0
