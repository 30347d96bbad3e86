#!/usr/bin/python3
"""The scaling plot of a side_by_side.sh run: BM_PipelineScaling (the fused composition's DDIM-10
run over members, batch, horizon and threads) as three panels of executed GFLOP/s, one line per
thread count, with the FMA peak BM_FmaPeak measured in the same binary's run:

    /usr/bin/python3 benchmarks/compare/scaling_plot.py DIR/scaling.json DIR/scaling.png

Writes the PNG with gnuplot (gnuplot-nox, scripts/setup.sh) and the figures as a markdown table on
stdout.
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

PANELS = (("members", "members (batch 50, horizon 32)", {"batch": 50, "horizon": 32}),
          ("batch", "batch (11 members, horizon 32)", {"members": 11, "horizon": 32}),
          ("horizon", "horizon (11 members, batch 50)", {"members": 11, "batch": 50}))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("json")
    parser.add_argument("png")
    args = parser.parse_args(argv)
    with open(args.json) as f:
        data = json.load(f)
    points, peak = [], {}
    repeated = any(b.get("run_type") == "aggregate" for b in data["benchmarks"])
    for b in data["benchmarks"]:
        # With --benchmark_repetitions, the medians; otherwise the one run of each.
        if repeated and b.get("aggregate_name") != "median":
            continue
        if not repeated and b.get("run_type", "iteration") != "iteration":
            continue
        m = re.match(r"BM_PipelineScaling/members:(\d+)/batch:(\d+)/horizon:(\d+)/threads:(\d+)", b["name"])
        if m:
            members, batch, horizon, threads = map(int, m.groups())
            points.append({"members": members, "batch": batch, "horizon": horizon, "threads": threads,
                           "gflops": b["GFLOP/s"], "ms": b["real_time"]})
        m = re.match(r"BM_FmaPeak/threads:(\d+)", b["name"])
        if m:
            peak[int(m.group(1))] = b["GFLOP/s"]
    if not points:
        parser.error(f"{args.json}: no BM_PipelineScaling results")

    print("| varied | members | batch | horizon | 1 thread: ms, GFLOP/s (% peak) | 2 threads: ms, GFLOP/s (% peak) |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        plots = []
        for index, (key, label, fixed) in enumerate(PANELS):
            rows = sorted({p[key] for p in points if all(p[k] == v for k, v in fixed.items() if k != key)})
            for threads in (1, 2):
                path = os.path.join(tmp, f"{key}{threads}.dat")
                with open(path, "w") as out:
                    for x in rows:
                        for p in points:
                            if p[key] == x and p["threads"] == threads and all(
                                    p[k] == v for k, v in fixed.items() if k != key):
                                out.write(f"{x} {p['gflops']:.3f}\n")
            for x in rows:
                cells = []
                for threads in (1, 2):
                    p = next((p for p in points if p[key] == x and p["threads"] == threads
                              and all(p[k] == v for k, v in fixed.items() if k != key)), None)
                    share = f" ({100 * p['gflops'] / peak[threads]:.0f} %)" if p and threads in peak else ""
                    cells.append(f"{p['ms']:.3g} ms, {p['gflops']:.0f}{share}" if p else "—")
                values = {k: (x if k == key else fixed[k]) for k in ("members", "batch", "horizon")}
                print(f"| {key} | {values['members']} | {values['batch']} | {values['horizon']} | "
                      f"{cells[0]} | {cells[1]} |")
            plots.append((index, key, label))
        script = [
            "set terminal pngcairo size 1500,460 font ',11'" if "pngcairo" in terminals() else
            "set terminal png size 1500,460",
            f"set output '{args.png}'",
            "set multiplot layout 1,3 title 'dse fused composition, DDIM-10: executed GFLOP/s (dashed: FMA peak)'",
            "set logscale x 2", "set grid", "set key bottom right", "set ylabel 'GFLOP/s'",
            # Autoscaling stops at the data's last tic and can cut a peak line off: the range holds both.
            f"set yrange [0:{1.08 * max([p['gflops'] for p in points] + list(peak.values())):.0f}]",
        ]
        for _, key, label in plots:
            script.append(f"set xlabel '{label}'")
            lines = [f"'{tmp}/{key}1.dat' with linespoints title '1 thread'",
                     f"'{tmp}/{key}2.dat' with linespoints title '2 threads'"]
            for threads in (1, 2):
                if threads in peak:
                    lines.append(f"{peak[threads]:.1f} with lines dashtype 2 title 'peak, {threads} thread(s)'")
            script.append("plot " + ", ".join(lines))
        script.append("unset multiplot")
        subprocess.run(["gnuplot"], input="\n".join(script) + "\n", text=True, check=True)
    print(f"\n![scaling]({os.path.basename(args.png)})", file=sys.stderr)


def terminals():
    try:
        return subprocess.run(["gnuplot", "-e", "set terminal"], capture_output=True, text=True).stderr
    except OSError:
        return ""


if __name__ == "__main__":
    main()
