"""Joint-position trajectories from the episode datasets diffusion-policy users record, resampled to
one horizon:

- robomimic's HDF5 (h5py, Debian's python3-h5py): data/demo_<k>/obs/<key>, one (T_k, dof) array an
  episode, the episodes in the order of k;
- Diffusion Policy's zarr replay buffer (zarr, python3-zarr): data/<key>, all episodes' samples
  end to end, (sum T_k, dof), with meta/episode_ends their cumulative ends.

    episodes = dse.read_episodes("demo.hdf5", "robot0_joint_pos", horizon=32)
    episodes.dataset                # a dse.TrajectoryDataset, (count, 32, dof)
    episodes.resampled_by           # "time" or "phase"

Episodes have different lengths and, where recorded, time stamps (robomimic: obs/timestamp or
demo_<k>/timestamp; the replay buffer: data/timestamp). Each is resampled to `horizon` waypoints
evenly spaced from its first sample to its last by linear interpolation of every joint: in time when
every episode has time stamps (or by="time" insists), else in phase, the sample index (by="phase").
Bad files get dse's typed errors naming the file, the episode and the key.

The C++ side reads robomimic files the same way (dse::readHdf5Episodes, dse/hdf5/episode_file.hpp,
with resample's rule in dse/data/episode_resampling.hpp; dse-fewshot --demos/--prior FILE.hdf5):
tests/hdf5 holds the two to the same trajectories on files h5py writes. Keep them in step.
"""

import os
import re
from dataclasses import dataclass

import numpy as np

from ._dse import InvalidArgument, IoError, ParseError, TrajectoryDataset

_TIME_KEYS = ("timestamp", "timestamps")


@dataclass(frozen=True)
class Episodes:
    dataset: TrajectoryDataset  # (count, horizon, dof), radians
    resampled_by: str  # "time" or "phase"
    lengths: tuple  # each episode's number of samples in the file


def resample(positions, horizon, times=None, *, who="resample"):
    """`horizon` waypoints of one episode (T, dof), evenly spaced from its first sample to its last:
    in time when `times` (T, strictly increasing) is given, else in phase (the sample index). Linear
    interpolation per joint; the first and last samples are kept exactly."""
    q = np.asarray(positions, dtype=np.float64)
    if q.ndim != 2 or q.shape[0] < 1 or q.shape[1] < 1:
        raise InvalidArgument(f"{who}: positions of shape {q.shape}, expected (samples, dof)")
    if not np.isfinite(q).all():
        sample, joint = np.argwhere(~np.isfinite(q))[0]
        raise InvalidArgument(f"{who}: sample {sample}, joint {joint} is {q[sample, joint]}")
    if horizon < 1:
        raise InvalidArgument(f"{who}: horizon = {horizon} < 1")
    if q.shape[0] == 1:
        if horizon != 1:
            raise InvalidArgument(f"{who}: one sample cannot be resampled to {horizon} waypoints")
        return q.copy()
    if times is None:
        source = np.arange(q.shape[0], dtype=np.float64)
    else:
        source = np.asarray(times, dtype=np.float64).reshape(-1)
        if source.shape[0] != q.shape[0]:
            raise InvalidArgument(f"{who}: {source.shape[0]} time stamps for {q.shape[0]} samples")
        steps = np.diff(source)
        if not np.isfinite(source).all() or not (steps > 0).all():
            bad = int(np.argmax(~(np.isfinite(source[1:]) & (steps > 0)))) + 1
            raise InvalidArgument(f"{who}: time stamps must increase strictly, sample {bad} has {source[bad]} after "
                                  f"{source[bad - 1]}")
    grid = np.linspace(source[0], source[-1], horizon)
    out = np.empty((horizon, q.shape[1]))
    for j in range(q.shape[1]):
        out[:, j] = np.interp(grid, source, q[:, j])
    out[0], out[-1] = q[0], q[-1]
    return out


def _time_key(*groups):
    """(group, name) of the first time-stamp array in the groups, in order, or None."""
    return next(((g, t) for g in groups for t in _TIME_KEYS if t in g), None)


def _demo_index(name):
    match = re.fullmatch(r"demo_(\d+)", name)
    return int(match.group(1)) if match else None


def _read_hdf5(path, key):
    import h5py

    with h5py.File(path, "r") as f:
        if "data" not in f:
            raise ParseError(f"read_episodes: {path}: no group 'data' (robomimic's layout: data/demo_<k>/obs/<key>)")
        names = sorted((n for n in f["data"] if _demo_index(n) is not None), key=_demo_index)
        if not names:
            raise ParseError(f"read_episodes: {path}: data/ holds no demo_<k> group")
        episodes = []
        for name in names:
            demo = f["data"][name]
            if "obs" not in demo or key not in demo["obs"]:
                present = sorted(demo["obs"]) if "obs" in demo else []
                raise ParseError(f"read_episodes: {path}: data/{name}/obs has no '{key}' (it has {present})")
            stamps = _time_key(demo["obs"], demo)
            times = None if stamps is None else np.asarray(stamps[0][stamps[1]], dtype=np.float64)
            episodes.append((f"data/{name}", np.asarray(demo["obs"][key]), times))
        return episodes


def _read_zarr(path, key):
    import zarr

    try:
        root = zarr.open(path, mode="r")
    except Exception as e:  # zarr raises its own errors (or ValueError) for a store it cannot read
        raise ParseError(f"read_episodes: {path}: not a zarr store ({e})") from None
    if "data" not in root or key not in root["data"]:
        present = sorted(root["data"]) if "data" in root else []
        raise ParseError(f"read_episodes: {path}: no array data/{key} (data/ has {present})")
    if "meta" not in root or "episode_ends" not in root["meta"]:
        raise ParseError(f"read_episodes: {path}: no meta/episode_ends (Diffusion Policy's replay buffer)")
    data = np.asarray(root["data"][key])
    ends = np.asarray(root["meta"]["episode_ends"]).reshape(-1)
    if not np.issubdtype(ends.dtype, np.integer) or ends.size == 0 or (np.diff(ends) <= 0).any() or ends[0] <= 0 \
            or ends[-1] != data.shape[0]:
        raise ParseError(f"read_episodes: {path}: meta/episode_ends = {ends.tolist()[:8]}... must increase strictly "
                         f"to the {data.shape[0]} samples of data/{key}")
    times, stamps = None, _time_key(root["data"])
    if stamps is not None:
        t = stamps[1]
        times = np.asarray(root["data"][t], dtype=np.float64).reshape(-1)
        if times.shape[0] != data.shape[0]:
            raise ParseError(f"read_episodes: {path}: data/{t} has {times.shape[0]} entries, data/{key} "
                             f"{data.shape[0]}")
    starts = np.concatenate([[0], ends[:-1]])
    return [(f"episode {e}", data[b:f], None if times is None else times[b:f])
            for e, (b, f) in enumerate(zip(starts, ends))]


def read_episodes(path, key, horizon, *, by=None, robot="", skill="", joint_names=()):
    """Every episode of `key` (joint positions, radians) in the robomimic HDF5 file or Diffusion
    Policy zarr replay buffer at `path`, resampled to `horizon` waypoints (see the module's text):
    by=None resamples in time when every episode has time stamps, else in phase; "time" requires
    them; "phase" ignores them. dse.IoError for a missing path, dse.ParseError for a file of
    another layout or without `key`, dse.InvalidArgument for episodes that cannot be resampled."""
    path = os.fspath(path)
    if by not in (None, "time", "phase"):
        raise InvalidArgument(f"read_episodes: by = {by!r}, expected None, 'time' or 'phase'")
    if not os.path.exists(path):
        raise IoError(f"read_episodes: {path}: no such file or directory")
    if os.path.isdir(path):
        episodes = _read_zarr(path, key)
    else:
        import h5py

        if not h5py.is_hdf5(path):
            raise ParseError(f"read_episodes: {path}: neither an HDF5 file nor a zarr directory")
        episodes = _read_hdf5(path, key)
    stamped = all(times is not None for _, _, times in episodes)
    if by == "time" and not stamped:
        where = next(name for name, _, times in episodes if times is None)
        raise ParseError(f"read_episodes: {path}: {where} has no time stamps ({' or '.join(_TIME_KEYS)})")
    use_time = stamped if by is None else by == "time"
    dofs = {q.shape[-1] if q.ndim == 2 else None for _, q, _ in episodes}
    if len(dofs) != 1 or None in dofs:
        shapes = [q.shape for _, q, _ in episodes][:4]
        raise InvalidArgument(f"read_episodes: {path}: '{key}' must be (samples, dof) with one dof in every episode, "
                              f"got {shapes}...")
    trajectories = np.stack([
        resample(q, horizon, times if use_time else None, who=f"read_episodes: {path}: {name}")
        for name, q, times in episodes
    ])
    dataset = TrajectoryDataset(trajectories, robot=robot, skill=skill, joint_names=list(joint_names))
    return Episodes(dataset, "time" if use_time else "phase", tuple(q.shape[0] for _, q, _ in episodes))
