#!/usr/bin/env python3
"""How much of the bound's gain a weight search can recover from K trajectories, per few-shot cell
of a few_shot runs.csv written with --oracle-sizes: the bound (weights searched against the
reference), DSE (its cross-fitted search on the demos) and each oracle (DSE's objective on K
independent trajectories that no member saw, its member trained on every demo), each as excess
MMD-FK over the floor (mean over seeds), as the share of the bound's gain over the better baseline
it recovers, and paired against the better baseline (mean difference with a seeded bootstrap 95 %
CI). If the oracle with K = the number of demos recovers little, no search of that form on the
demos can: the oracle loses nothing to cross-fitting and sees independent data."""
import argparse
import collections
import random
import statistics
import sys

from few_shot_runs import load_runs


def bootstrap_ci(d, draws=4000, seed=1):
    rng = random.Random(seed)
    means = sorted(statistics.mean(rng.choice(d) for _ in d) for _ in range(draws))
    return means[int(0.025 * draws)], means[int(0.975 * draws) - 1]


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("runs_csv", help="runs.csv written by tools/few_shot --oracle-sizes ...")
    args = parser.parse_args()
    rows = load_runs(args.runs_csv, {"skill", "demos", "seed", "method", "excess"}, "few_shot_oracle_table")
    runs = collections.defaultdict(dict)
    oracle_names = []
    for r in rows:
        name = r["method"]
        if name.startswith("Oracle"):
            name = "oracle K=" + name.split("on ")[1].split()[0]
            if name not in oracle_names:
                oracle_names.append(name)
        else:
            name = name.split()[0]
        runs[(r["skill"], int(r["demos"]))].setdefault(int(r["seed"]), {})[name] = float(r["excess"])
    if not oracle_names:
        sys.exit(f"few_shot_oracle_table: {args.runs_csv}: no oracle rows (run few_shot with --oracle-sizes)")
    columns = ["Bound", "Diffusion"] + oracle_names
    labels = ["bound", "DSE"] + oracle_names
    print("| cell | seeds | better baseline | " + " | ".join(labels) + " |")
    print("|---|---|---|" + "---|" * len(labels))
    paired = []
    for (skill, demos), seeds in runs.items():
        complete = [s for s in seeds.values() if all(k in s for k in ["Trained", "Fine-tuned"] + columns)]
        if not complete:
            continue
        mean = {k: statistics.mean(s[k] for s in complete) for k in ["Trained", "Fine-tuned"] + columns}
        better = min(["Trained", "Fine-tuned"], key=lambda k: mean[k])
        gain = mean[better] - mean["Bound"]
        cells = []
        for k in columns:
            share = (mean[better] - mean[k]) / gain if gain > 0 else float("nan")
            cells.append(f"{mean[k]:.4f}" + (f" ({100 * share:.0f} %)" if k != "Bound" and gain > 0 else ""))
        print(f"| {skill} {demos} | {len(complete)} | {better.lower()} {mean[better]:.4f} | " + " | ".join(cells) + " |")
        for k in columns[1:]:
            d = [s[k] - s[better] for s in complete]
            lo, hi = bootstrap_ci(d) if len(d) > 1 else (float("nan"), float("nan"))
            paired.append((f"{skill} {demos}", k, statistics.mean(d), lo, hi))
    print("\nIn parentheses: the share of the bound's gain over the better baseline recovered.\n")
    print("| cell | method | paired Δ excess vs the better baseline | 95 % CI |")
    print("|---|---|---|---|")
    for cell, k, m, lo, hi in paired:
        print(f"| {cell} | {'DSE' if k == 'Diffusion' else k} | {m:+.4f} | [{lo:+.4f}, {hi:+.4f}] |")


if __name__ == "__main__":
    main()
