#!/usr/bin/env python3
"""Where the bound's weights stand in DSE's own held-out objective, per few-shot cell of a
few_shot runs.csv: DSE's search cost (its objective at the weights it found, on its search tape)
against the bound's weights evaluated in that objective on the same tape (held_out_cost), and the
Spearman correlation of DSE's and the bound's mean member weight over the cells. If the bound's
weights score worse in DSE's objective, the search found what its objective prefers: the demos do
not show the bound's gain."""
import argparse
import collections
import statistics
import sys

from few_shot_runs import load_runs


def ranks(x):
    order = sorted(range(len(x)), key=lambda i: x[i])
    r = [0.0] * len(x)
    i = 0
    while i < len(order):  # ties share their mean rank
        j = i
        while j + 1 < len(order) and x[order[j + 1]] == x[order[i]]:
            j += 1
        for k in range(i, j + 1):
            r[order[k]] = (i + j) / 2
        i = j + 1
    return r


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("runs_csv", help="runs.csv written by tools/few_shot")
    args = parser.parse_args()
    rows = load_runs(args.runs_csv, {"skill", "demos", "seed", "method", "search_cost", "held_out_cost", "member_weight"}, "few_shot_bound_check")
    runs = collections.defaultdict(dict)
    for r in rows:
        runs[(r["skill"], int(r["demos"]), int(r["seed"]))][r["method"].split()[0]] = r
    cells = collections.defaultdict(list)
    for (skill, demos, _), m in runs.items():
        if "Bound" in m and "Diffusion" in m:
            d, b = m["Diffusion"], m["Bound"]
            cells[(skill, demos)].append((float(d["search_cost"]), float(b["held_out_cost"]),
                                          float(d["member_weight"]), float(b["member_weight"])))
    if not cells:
        sys.exit(f"few_shot_bound_check: {args.runs_csv}: no run has both DSE and the bound")
    print("| cell | seeds | DSE's search cost | the bound's weights in DSE's objective | seeds where the bound's are worse |")
    print("|---|---|---|---|---|")
    dse_w, bound_w = [], []
    for (skill, demos), v in cells.items():
        worse = sum(1 for a, b, _, _ in v if b > a)
        print(f"| {skill} {demos} | {len(v)} | {statistics.mean(a for a, _, _, _ in v):.4f} | "
              f"{statistics.mean(b for _, b, _, _ in v):.4f} | {worse} |")
        dse_w.append(statistics.mean(x[2] for x in v))
        bound_w.append(statistics.mean(x[3] for x in v))
    if len(cells) > 2:
        rd, rb = ranks(dse_w), ranks(bound_w)
        md, mb = statistics.mean(rd), statistics.mean(rb)
        num = sum((a - md) * (b - mb) for a, b in zip(rd, rb))
        den = (sum((a - md) ** 2 for a in rd) * sum((b - mb) ** 2 for b in rb)) ** 0.5
        print(f"\nSpearman correlation of DSE's and the bound's mean member weight over {len(cells)} cells: "
              f"{num / den:.2f}" if den > 0 else "\nSpearman correlation: undefined (constant weights)")


if __name__ == "__main__":
    main()
