#!/usr/bin/env python3
"""Two Google Benchmark binaries on the same filter in many short adjacent pairs, the order swapped
every pair, and per benchmark both medians and the median of the paired ratios A / B with its 95 %
interval (the order statistics of a sign test). Pairs that follow each other within a second see
the same host speed, which on a shared machine drifts by a third within minutes; the ratio of one
long run of each does not.

    paired_rounds.py [--pairs N] [--filter REGEX] [--min-time S] BINARY_A BINARY_B
"""
import argparse
import math
import statistics
import subprocess
import sys
from collections import defaultdict

UNITS = {"ns": 1e-3, "us": 1.0, "ms": 1e3, "s": 1e6}


def run(binary, pattern, min_time):
    out = subprocess.run([binary, f"--benchmark_filter={pattern}", f"--benchmark_min_time={min_time}"],
                         capture_output=True, text=True, check=True).stdout
    times = {}
    for line in out.splitlines():
        fields = line.split()
        if line.startswith("BM_") and len(fields) > 2 and fields[2] in UNITS:
            times[fields[0]] = float(fields[1]) * UNITS[fields[2]]
    if not times:
        sys.exit(f"paired_rounds.py: {binary} ran no benchmark matching {pattern!r}")
    return times


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=24, help="adjacent pairs (default 24)")
    parser.add_argument("--filter", default=".", help="--benchmark_filter for both binaries")
    parser.add_argument("--min-time", type=float, default=0.15, help="--benchmark_min_time of each run (s)")
    parser.add_argument("a", help="binary A (the base)")
    parser.add_argument("b", help="binary B (the new code)")
    args = parser.parse_args()
    if args.pairs < 1:
        parser.error(f"--pairs must be >= 1, got {args.pairs}")
    a_times, b_times = defaultdict(list), defaultdict(list)
    for i in range(args.pairs):
        order = [(args.a, a_times), (args.b, b_times)]
        for binary, into in order if i % 2 == 0 else order[::-1]:
            for name, t in run(binary, args.filter, args.min_time).items():
                into[name].append(t)
    print(f"{args.pairs} adjacent pairs, A = {args.a}, B = {args.b}")
    print("| benchmark | A median (µs) | B median (µs) | A / B, median of pairs [95 %] |")
    print("|---|---|---|---|")
    for name in a_times:
        ratios = sorted(x / y for x, y in zip(a_times[name], b_times[name]))
        n = len(ratios)
        half = 1.96 * math.sqrt(n) / 2
        lo, hi = max(0, int(n / 2 - half)), min(n - 1, int(math.ceil(n / 2 + half)))
        print(f"| {name} | {statistics.median(a_times[name]):.0f} | {statistics.median(b_times[name]):.0f} | "
              f"{statistics.median(ratios):.3f} [{ratios[lo]:.3f}–{ratios[hi]:.3f}] |")


if __name__ == "__main__":
    main()
