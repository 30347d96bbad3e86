"""python3 -m dse.convert_episodes: an episode dataset (dse.read_episodes) as the .npy that dse-fewshot
reads. Its own module, so that running it does not import it twice (dse imports dse.episodes)."""

import argparse
import os
import sys
import tempfile

import numpy as np

from ._dse import Error
from .episodes import read_episodes


def main(argv=None):
    """python3 -m dse.convert_episodes IN KEY --horizon H --out OUT.npy: an episode file as the
    (count, horizon, dof) .npy that dse-fewshot's --demos and --prior read."""
    parser = argparse.ArgumentParser(prog="python3 -m dse.convert_episodes",
                                     description=main.__doc__.split(":", 1)[1].strip())
    parser.add_argument("path", help="a robomimic .hdf5 file or a Diffusion Policy .zarr folder")
    parser.add_argument("key", help="the joint positions' key (robomimic: under obs/; zarr: under data/)")
    parser.add_argument("--horizon", type=int, required=True, help="waypoints per trajectory (the policy's horizon)")
    parser.add_argument("--by", choices=("time", "phase"), help="resample in time or in phase (default: time when "
                        "every episode has time stamps, else phase)")
    parser.add_argument("--out", required=True, help="the .npy to write (atomically)")
    args = parser.parse_args(argv)
    try:
        episodes = read_episodes(args.path, args.key, args.horizon, by=args.by)
    except Error as e:
        print(f"dse.convert_episodes: {e}", file=sys.stderr)
        return 1
    out = os.path.abspath(args.out)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(out), prefix=".episodes-", suffix=".npy")
    try:
        with os.fdopen(fd, "wb") as f:
            np.save(f, episodes.dataset.trajectories)
        os.replace(tmp, out)
    except BaseException:
        os.unlink(tmp)
        raise
    shape = episodes.dataset.trajectories.shape
    print(f"{out}: {shape[0]} episodes of {min(episodes.lengths)}-{max(episodes.lengths)} samples, resampled in "
          f"{episodes.resampled_by} to {shape[1]} waypoints of {shape[2]} joints")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
