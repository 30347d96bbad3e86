"""The robomimic HDF5 files of tests/hdf5, written by h5py (not by dse), and what python/dse/episodes.py's
read_episodes gives for each, as .npy: the reference the C++ reader (dse/hdf5/episode_file.hpp) must match.

    /usr/bin/python3 tests/hdf5/write_episode_files.py OUT_DIR

ctest runs it once as the fixture hdf5.write_episode_files; the tests run it themselves when OUT_DIR/complete
is missing. Episodes sample an analytic trajectory, q_j(t) = ready_j + a_j sin(w_j t + phase), at uneven time
steps (or evenly, without time stamps); OUT_DIR/analytic.npy holds (ready, a, w), <name>.episodes.npy each
episode's (first time, last time, longest step, phase), <name>.h<H>[.<by>].npy read_episodes' trajectories and
.txt the resampling it chose. The bad_*.hdf5 files each break one rule.
"""

import argparse
import importlib.util
import os
import pathlib
import sys
import types

import h5py
import numpy as np

SOURCE = pathlib.Path(__file__).resolve().parents[2] / "python" / "dse" / "episodes.py"
READY = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])  # dse::fr3ReadyPose
AMPLITUDE = 0.2 * np.linspace(0.5, 1.0, READY.size)
FREQUENCY = 2.0 * np.pi * np.linspace(0.3, 0.6, READY.size)  # rad/s
KEY = "robot0_joint_pos"


def python_reader():
    """python/dse/episodes.py as it is, with a stand-in for the compiled dse._dse it imports (dse's
    errors and TrajectoryDataset), so that the reference needs no build of the Python package."""
    package = types.ModuleType("dse")
    package.__path__ = [str(SOURCE.parent)]
    native = types.ModuleType("dse._dse")
    native.Error = type("Error", (Exception,), {})
    for name in ("InvalidArgument", "IoError", "ParseError"):
        setattr(native, name, type(name, (native.Error,), {}))

    class TrajectoryDataset:
        def __init__(self, trajectories, robot="", skill="", joint_names=()):
            self.trajectories = np.array(trajectories, dtype=np.float64)

    native.TrajectoryDataset = TrajectoryDataset
    sys.modules["dse"], sys.modules["dse._dse"] = package, native
    spec = importlib.util.spec_from_file_location("dse.episodes", SOURCE)
    module = importlib.util.module_from_spec(spec)
    sys.modules["dse.episodes"] = module
    spec.loader.exec_module(module)
    return module


def analytic(t, phase):
    return READY + AMPLITUDE * np.sin(FREQUENCY * np.asarray(t)[:, None] + phase)


def uneven(count, seed):
    """(times, phase) of `count` episodes of 20, 23, ... samples at uneven steps of 0.05..0.15 s."""
    rng = np.random.default_rng(seed)
    out = []
    for e in range(count):
        steps = rng.uniform(0.05, 0.15, 20 + 3 * e - 1)
        out.append((0.5 * e + np.concatenate([[0.0], np.cumsum(steps)]), 0.3 * e))
    return out


def summary(episodes):
    return np.array([[t[0], t[-1], np.diff(t).max(), phase] for t, phase in episodes])


def write_timed(path):
    """12 episodes (demo_0..demo_11: name order is not numeric order) with time stamps in each of the
    places python's _time_key looks, decoys where it looks later, float32 and gzip-compressed episodes,
    and members of data/ that are not episodes."""
    episodes = uneven(12, seed=3)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = '{"env_name": "Lift"}'
        data.create_group("mask").create_dataset("train", data=np.array([b"demo_0", b"demo_1"]))
        data.create_group("demo_x")
        for e, (t, phase) in enumerate(episodes):
            demo = data.create_group(f"demo_{e}")
            obs = demo.create_group("obs")
            q = analytic(t, phase)
            if e == 7:
                obs.create_dataset(KEY, data=q.astype(np.float32), compression="gzip")
            elif e == 8:
                obs.create_dataset(KEY, data=q, chunks=(5, 7), compression="gzip", shuffle=True)
            else:
                obs.create_dataset(KEY, data=q)
            obs.create_dataset("robot0_eef_pos", data=np.zeros((t.size, 3)))
            demo.create_dataset("actions", data=np.zeros((t.size, 7)))
            decoy = t[::-1].copy()  # decreasing: used, it would be an error
            if e % 3 == 0:
                obs.create_dataset("timestamp", data=t)
                obs.create_dataset("timestamps", data=decoy)
                demo.create_dataset("timestamp", data=decoy)
            elif e % 3 == 1:
                obs.create_dataset("timestamps", data=t[:, None])  # (T, 1): any shape of T numbers
                demo.create_dataset("timestamp", data=decoy)
            elif e == 2:
                demo.create_dataset("timestamps", data=t)
            else:
                demo.create_dataset("timestamp", data=t)
                demo.create_dataset("timestamps", data=decoy)
    return episodes


def write_untimed(path):
    """5 evenly sampled episodes of different rates and lengths, no time stamps: resampled in phase,
    which for even sampling is the time grid, so the analytic check holds."""
    episodes = []
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        for e in range(5):
            t = np.linspace(0.0, 1.0 + 0.2 * e, 25 + 5 * e)
            q = analytic(t, 0.1 * e)
            data.create_group(f"demo_{e}").create_group("obs").create_dataset(KEY, data=q)
            episodes.append((t, 0.1 * e))
    return episodes


def write_mixed(path):
    """3 uneven episodes, demo_1 without time stamps: resampled in phase unless by=time, an error."""
    episodes = uneven(3, seed=5)
    with h5py.File(path, "w") as f:
        for e, (t, phase) in enumerate(episodes):
            obs = f.create_group(f"data/demo_{e}/obs")
            obs.create_dataset(KEY, data=analytic(t, phase))
            if e != 1:
                obs.create_dataset("timestamp", data=t)
    return episodes


def write_bad(out):
    """One file per rule broken; the C++ test knows what each must raise."""
    good = [analytic(t, phase) for t, phase in uneven(4, seed=7)]
    times = [t for t, _ in uneven(4, seed=7)]

    def robomimic(name, change, stamps=False):
        with h5py.File(out / f"bad_{name}.hdf5", "w") as f:
            for e, q in enumerate(good):
                obs = f.create_group(f"data/demo_{e}/obs")
                if stamps:
                    obs.create_dataset("timestamp", data=times[e])
                change(e, obs, q)

    (out / "bad_not_hdf5.hdf5").write_bytes(b"robomimic? no: a text file named .hdf5\n" * 8)
    with h5py.File(out / "bad_no_data.hdf5", "w") as f:
        f.create_group("episodes/demo_0/obs").create_dataset(KEY, data=good[0])
    with h5py.File(out / "bad_no_demos.hdf5", "w") as f:
        f.create_group("data/mask")
        f.create_group("data/demo_x")
        f.create_group("data/demo_")
    robomimic("missing_key", lambda e, obs, q: obs.create_dataset(KEY if e != 1 else "robot0_eef_pos", data=q))
    robomimic("wrong_rank", lambda e, obs, q: obs.create_dataset(KEY, data=q if e != 2 else q[:, 0]))
    robomimic("rank_3", lambda e, obs, q: obs.create_dataset(KEY, data=q if e != 0 else q[:, None, :]))
    robomimic("dof_6", lambda e, obs, q: obs.create_dataset(KEY, data=q[:, :6]))
    robomimic("dof_differs", lambda e, obs, q: obs.create_dataset(KEY, data=q if e != 1 else q[:, :6]))
    robomimic("one_sample", lambda e, obs, q: obs.create_dataset(KEY, data=q if e != 1 else q[:1]))
    robomimic("no_samples", lambda e, obs, q: obs.create_dataset(KEY, data=q if e != 1 else q[:0]))
    robomimic("strings", lambda e, obs, q: obs.create_dataset(KEY, data=q if e != 2 else np.array([b"q"] * 7)))

    def nan(e, obs, q):
        if e == 3:
            q = q.copy()
            q[5, 2] = np.nan
        obs.create_dataset(KEY, data=q)

    robomimic("nonfinite", nan)

    def outside(e, obs, q):
        if e == 0:
            q = q.copy()
            q[3, 3] = 0.5  # the FR3's joint 4 ends at -0.0698 rad
        obs.create_dataset(KEY, data=q)

    robomimic("outside_limits", outside)

    def repeated(e, obs, q):
        obs.create_dataset(KEY, data=q)
        if e == 1:
            t = obs["timestamp"][()]
            t[4] = t[3]
            del obs["timestamp"]
            obs.create_dataset("timestamp", data=t)

    robomimic("repeated_time", repeated, stamps=True)

    def short_times(e, obs, q):
        obs.create_dataset(KEY, data=q)
        if e == 0:
            t = obs["timestamp"][()]
            del obs["timestamp"]
            obs.create_dataset("timestamp", data=t[:-1])

    robomimic("time_count", short_times, stamps=True)

    def huge(e, obs, q):
        if e == 0:  # 2^40 samples declared, none written: a few kB on disk, 61 TB in memory
            obs.create_dataset(KEY, shape=(2**40, 7), dtype=np.float64, chunks=(1024, 7))
        else:
            obs.create_dataset(KEY, data=q)

    robomimic("huge", huge)


def main():
    parser = argparse.ArgumentParser(description="Writes tests/hdf5's episode files (h5py) and python/dse/episodes.py's "
                                     "reading of them into OUT_DIR.")
    parser.add_argument("out_dir", help="the directory to write (created if missing)")
    out = pathlib.Path(parser.parse_args().out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stamp = out / "complete"
    if stamp.exists():
        stamp.unlink()
    np.save(out / "analytic.npy", np.stack([READY, AMPLITUDE, FREQUENCY]))
    reader = python_reader()
    for name, write, runs in [
        ("timed", write_timed, [(32, None), (32, "phase"), (7, None), (1, None)]),
        ("untimed", write_untimed, [(32, None), (16, None)]),
        ("mixed", write_mixed, [(32, None), (32, "phase")]),
    ]:
        path = out / f"{name}.hdf5"
        np.save(out / f"{name}.episodes.npy", summary(write(path)))
        for horizon, by in runs:
            got = reader.read_episodes(path, KEY, horizon, by=by)
            stem = f"{name}.h{horizon}" + (f".{by}" if by else "")
            np.save(out / f"{stem}.npy", got.dataset.trajectories)
            (out / f"{stem}.txt").write_text(f"{got.resampled_by} {' '.join(map(str, got.lengths))}\n")
    write_bad(out)
    with open(stamp, "w") as f:
        f.write("written by h5py " + h5py.__version__ + " (HDF5 " + h5py.version.hdf5_version + ")\n")
        f.flush()
        os.fsync(f.fileno())


if __name__ == "__main__":
    main()
