#!/usr/bin/python3
"""How far a composed policy's plans move when its network runs in lower precision: dse-replan's
first plan from each start (--ticks 1, so every plan has the same observation and noise in every
network) with --network members, half and bf16 against fused, over several noise seeds, beside how
far a change of seed moves the fused plans. Prints a markdown table (rad, the largest joint
difference over a plan's waypoints); the plans are kept in OUT.

  scripts/plan_precision.py --members A.dsepol B.dsepol ... --start starts.npy [--seeds 7]
                            [--replan build/release/tools/dse_replan/dse-replan] [--out DIR]

The members are composed with equal weights (a manifest written into OUT). Needs NumPy.
"""
import argparse
import os
import pathlib
import subprocess
import sys

import numpy as np

NETWORKS = ["members", "half", "bf16"]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--members", nargs="+", required=True, help="member policy files (.dsepol)")
    parser.add_argument("--start", required=True, help="trajectory file whose first waypoints are the starts")
    parser.add_argument("--seeds", type=int, default=7, help="noise seeds 1..N (default 7)")
    parser.add_argument("--episodes", type=int, default=50, help="starts, one plan each per seed (default 50)")
    parser.add_argument("--replan", default="build/release/tools/dse_replan/dse-replan", help="the dse-replan binary")
    parser.add_argument("--out", default="out/plan-precision", help="where the manifest and plans go")
    args = parser.parse_args(argv)
    if args.seeds < 2 or args.episodes < 1:
        parser.error("--seeds needs at least 2 (the seed-to-seed spread) and --episodes at least 1")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / "equal.composed"
    weight = repr(1.0 / len(args.members))
    lines = ["dse-composed-policy 1"]
    for i, member in enumerate(args.members):
        lines.append(f"member {weight} {os.path.relpath(os.path.abspath(member), out.resolve())} member{i}")
    manifest.write_text("\n".join(lines) + "\n")

    plans = {}
    for network in ["fused"] + NETWORKS:
        for seed in range(1, args.seeds + 1):
            path = out / f"{network}-seed{seed}.npy"
            command = [args.replan, "--policy", str(manifest), "--start", args.start, "--episodes",
                       str(args.episodes), "--ticks", "1", "--seed", str(seed), "--network", network,
                       "--plans", str(path)]
            result = subprocess.run(command, capture_output=True, text=True)
            if result.returncode != 0:
                sys.exit(f"plan_precision.py: {' '.join(command)} failed:\n{result.stderr}")
            plans[network, seed] = np.load(path)

    def gaps(a, b):
        return np.abs(a - b).reshape(a.shape[0], -1).max(axis=1)

    print(f"{len(args.members)} members at weight {weight}, {args.episodes} starts from {args.start}, "
          f"seeds 1-{args.seeds}: the largest joint difference of each plan from the fused network's, rad\n")
    print("| network | plans | median | 90th percentile | max |")
    print("|---|---|---|---|---|")
    rows = [(n, np.concatenate([gaps(plans[n, s], plans["fused", s]) for s in range(1, args.seeds + 1)]))
            for n in NETWORKS]
    rows.append(("fused, seed s + 1 against seed s (the noise's own spread)",
                 np.concatenate([gaps(plans["fused", s + 1], plans["fused", s]) for s in range(1, args.seeds)])))
    for name, d in rows:
        print(f"| {name} | {len(d)} | {np.median(d):.2e} | {np.percentile(d, 90):.2e} | {d.max():.2e} |")


if __name__ == "__main__":
    main()
