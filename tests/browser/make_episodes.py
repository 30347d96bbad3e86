"""The inputs of browser.fewshot_episodes (fewshot_episodes.test.mjs): what a user brings.

    python3 make_episodes.py DIR

writes DIR/demo.hdf5, a robomimic file of 10 episodes (data/demo_<k>/obs/robot0_joint_pos and
obs/timestamp) of 20, 23, ..., 47 samples at uneven time steps: FR3 joint trajectories of the skill
SpiralX from dse.generate_demonstrations, each resampled to its own length; DIR/prior.npy, 12
trajectories of the skill LineX as a prior dataset; DIR/reference.npy, 6 more of SpiralX. Prints
"python3-h5py is not installed" and exits 0 without h5py (the test then reports itself skipped)."""

import os
import sys

import numpy as np

try:
    import h5py
except ImportError:
    print("python3-h5py is not installed (scripts/setup.sh)")
    sys.exit(0)

import dse


def main(out):
    chain = dse.Chain.fr3()
    spiral = np.asarray(dse.generate_demonstrations(chain, "SpiralX", 16, seed=7).trajectories)
    rng = np.random.default_rng(7)
    with h5py.File(os.path.join(out, "demo.hdf5"), "w") as f:
        data = f.create_group("data")
        for e in range(10):
            samples = 20 + 3 * e
            # Uneven time stamps over the episode's 4 s; the joints interpolated linearly at them.
            times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 1.5, samples - 1))])
            times *= 4.0 / times[-1]
            grid = np.linspace(0.0, 4.0, spiral.shape[1])
            q = np.stack([np.interp(times, grid, spiral[e, :, j]) for j in range(spiral.shape[2])], axis=1)
            obs = data.create_group(f"demo_{e}").create_group("obs")
            obs.create_dataset("robot0_joint_pos", data=q)
            obs.create_dataset("timestamp", data=times)
    np.save(os.path.join(out, "reference.npy"), spiral[10:])
    np.save(os.path.join(out, "prior.npy"),
            np.asarray(dse.generate_demonstrations(chain, "LineX", 12, seed=8).trajectories))
    print(f"wrote {out}/demo.hdf5 (10 episodes of 20-47 samples), prior.npy, reference.npy")


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1].startswith("-"):
        print(__doc__)
        sys.exit(0 if sys.argv[1:2] in (["-h"], ["--help"]) else 2)
    main(sys.argv[1])
