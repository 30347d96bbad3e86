#!/usr/bin/env python3
"""DSE over two prior libraries, cell by cell: two few_shot runs.csv of the same cells and seeds
(e.g. the paper's nine priors, and the 52 of --library extended screened to K), DSE's excess
MMD-FK over the floor in each, paired by (skill, demos, seed): the mean of each, the mean
difference (second minus first) with a seeded bootstrap 95 % CI, the better baseline's excess in
the second run, the priors DSE gave weight >= 0.05 most often, DSE's search time per cell, and,
given the runs' few_shot logs, each cell's wall time (its members' training included).

  scripts/few_shot_library_table.py nine/runs.csv extended/runs.csv [--labels "9 priors" "52, screened to 8"]
                                    [--logs nine.log extended.log]
"""
import argparse
import collections
import random
import re
import statistics

from few_shot_runs import load_runs

DSE = "Diffusion Score Equilibrium"
BASELINES = ("Trained on the demos", "Fine-tuned")


def bootstrap_ci(d, draws=4000, seed=1):
    rng = random.Random(seed)
    means = sorted(statistics.mean(rng.choice(d) for _ in d) for _ in range(draws))
    return means[int(0.025 * draws)], means[int(0.975 * draws) - 1]


def by_cell(rows):
    cells = collections.defaultdict(dict)
    for r in rows:
        cells[(r["skill"], int(r["demos"]), int(r["seed"]))][r["method"]] = r
    return cells


def priors_of_member(row):
    """DSE's few-shot member: the last name of its weights."""
    names = list(weights(row))
    return names[-1:]


def cell_seconds(log):
    """{(skill, demos, seed): wall seconds} from a few_shot log: from a cell's "== ..." line to the next."""
    marks = []
    with open(log) as f:
        for line in f:
            m = re.match(r"^== (.+), (\d+) demos, seed (\d+) \(([0-9.e+-]+) s\) ==", line)
            if m:
                marks.append(((m.group(1), int(m.group(2)), int(m.group(3))), float(m.group(4))))
            m = re.search(r"done in ([0-9.e+-]+) s$", line.strip())
            if m and marks:
                marks.append((None, float(m.group(1))))
    return {key: marks[i + 1][1] - t for i, (key, t) in enumerate(marks[:-1]) if key}


def weights(row):
    """{member: weight} from a runs.csv weights cell, "name=w name=w ..." (names may hold spaces)."""
    return {name.strip(): float(w) for name, w in re.findall(r"(.+?)=([-+0-9.eE]+|nan)(?=\s|$)", row["weights"])}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("first")
    parser.add_argument("second")
    parser.add_argument("--labels", nargs=2, default=["first", "second"])
    parser.add_argument("--logs", nargs=2, help="the two runs' few_shot logs, for each cell's wall time")
    args = parser.parse_args()
    wall = [cell_seconds(log) for log in args.logs] if args.logs else None
    need = {"skill", "demos", "seed", "method", "excess", "search_seconds", "weights"}
    a = by_cell(load_runs(args.first, need, "few_shot_library_table"))
    b = by_cell(load_runs(args.second, need, "few_shot_library_table"))
    groups = collections.defaultdict(list)
    for key in sorted(set(a) & set(b)):
        if DSE in a[key] and DSE in b[key]:
            groups[key[:2]].append(key)
    la, lb = args.labels
    print(f"| skill | demos | seeds | DSE, {la} | DSE, {lb} | {lb} − {la} [95 % CI] | better baseline ({lb}) "
          f"| DSE's search [s], {la} / {lb} | a cell's wall time [s], mean (max) | priors with weight ≥ 0.05 ({lb}) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    total = []
    for (skill, demos), keys in sorted(groups.items()):
        xa = [float(a[k][DSE]["excess"]) for k in keys]
        xb = [float(b[k][DSE]["excess"]) for k in keys]
        d = [y - x for x, y in zip(xa, xb)]
        total += d
        lo, hi = bootstrap_ci(d)
        base = [min(float(b[k][m]["excess"]) for m in BASELINES if m in b[k]) for k in keys]
        ta = statistics.mean(float(a[k][DSE]["search_seconds"]) for k in keys)
        tb = statistics.mean(float(b[k][DSE]["search_seconds"]) for k in keys)
        used = collections.Counter()
        for k in keys:
            for name, w in weights(b[k][DSE]).items():
                if w >= 0.05 and name not in priors_of_member(b[k][DSE]):
                    used[name] += 1
        top = ", ".join(f"{n} ({c})" for n, c in used.most_common(4)) or "none"
        times = "–"
        if wall:
            parts = []
            for w in wall:
                t = [w[k] for k in keys if k in w]
                parts.append(f"{statistics.mean(t):.0f} ({max(t):.0f})" if t else "?")
            times = " / ".join(parts)
        print(f"| {skill} | {demos} | {len(keys)} | {statistics.mean(xa):.4f} | {statistics.mean(xb):.4f} | "
              f"{statistics.mean(d):+.4f} [{lo:+.4f}, {hi:+.4f}] | {statistics.mean(base):.4f} | {ta:.1f} / {tb:.1f} "
              f"| {times} | {top} |")
    if total:
        lo, hi = bootstrap_ci(total)
        print(f"\nAll {len(total)} paired cells: {lb} − {la} = {statistics.mean(total):+.4f} [{lo:+.4f}, {hi:+.4f}]")


if __name__ == "__main__":
    main()
