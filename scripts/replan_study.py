#!/usr/bin/env python3
"""Smooth replanning, measured (docs/replanning.md): how dse-replan's executed paths join their
plans when each plan is conditioned on q alone, starts on the previous plan's waypoints, or starts
on the executed path, for DSE policies of the paper's five novel skills, against the trajectories
of those skills from the same starts.

For every skill it exports 5 demos and a 50-trajectory fresh set (few_shot --export), learns the
DSE policy with dse-fewshot from the nine base priors (each a 200-trajectory export of its skill,
trained through the model cache), then runs dse-replan for 50 episodes from the fresh set's starts
(one horizon's worth of ticks, 4 waypoints executed per tick) on noise seeds 1-3, the fresh set
being the demos its ratios are taken against. It also sweeps the softness on SpiralX, checks the
latency with every member evaluated, and draws one episode's joints. Writes OUT/replan.md, the
dse-replan logs, and OUT/replan-joints.png (gnuplot). Python's standard library only.

  scripts/replan_study.py [--build build/release] [--out docs/reproduction/2026-12-24d]
"""
import argparse
import os
import pathlib
import re
import shutil
import statistics
import struct
import subprocess
import sys

SKILLS = ["SpiralX", "Step", "OscX+LineXZ", "SMotion", "Spring"]
PRIORS = ["LineX", "LineY", "LineZ", "CircleX", "CircleY", "CircleZ", "OscX", "OscY", "OscZ"]
# (label, dse-replan arguments): today's, the previous plan's waypoints, the executed path.
CONFIGS = [
    ("q alone (--commit 0)", ["--commit", "0"]),
    ("the previous plan's next 6 waypoints (--commit-source plan --commit 6)", ["--commit-source", "plan", "--commit", "6"]),
    ("the executed path (the default)", []),
]
SEEDS = [1, 2, 3]


def run(command, log=None):
    result = subprocess.run([str(c) for c in command], capture_output=True, text=True)
    if log is not None:
        pathlib.Path(log).write_text(result.stdout + result.stderr)
    if result.returncode != 0:
        sys.exit(f"replan_study: {' '.join(map(str, command))} failed:\n{result.stdout}{result.stderr}")
    return result.stdout


def number(pattern, text):
    match = re.search(pattern, text)
    if not match:
        sys.exit(f"replan_study: no '{pattern}' in dse-replan's output:\n{text}")
    return float(match.group(1))


def figures(text):
    return {
        "handover": number(r"largest step across a replan ([0-9.]+)x", text),
        "roughness": number(r"roughness ([0-9.]+)x, at the hand-overs", text),
        "at_handovers": number(r"at the hand-overs ([0-9.]+)x", text),
        "speed": number(r"mean waypoint step ([0-9.]+)x", text),
        "path_mm": number(r"executed ([0-9.]+) mm", text),
        "first_plan_mm": number(r"the first plan alone ([0-9.]+) mm", text),
        "plans_per_s": number(r"; ([0-9]+) plans/s", text),
        "gap": number(r"the plan's waypoint at q vs q, largest joint difference: median [0-9.]+ rad, max ([0-9.]+)", text),
    }


def span(values, digits=2):
    lo, hi, mid = min(values), max(values), statistics.mean(values)
    return f"{mid:.{digits}f} ({lo:.{digits}f}–{hi:.{digits}f})"


def load_npy(path):
    """A float64 C-order .npy as (shape, flat list)."""
    data = pathlib.Path(path).read_bytes()
    if data[:6] != b"\x93NUMPY":
        sys.exit(f"replan_study: {path} is not a .npy file")
    header_len = struct.unpack("<H", data[8:10])[0] if data[6] == 1 else struct.unpack("<I", data[8:12])[0]
    start = (10 if data[6] == 1 else 12) + header_len
    header = data[start - header_len:start].decode("latin1")
    if "'<f8'" not in header or "'fortran_order': False" not in header:
        sys.exit(f"replan_study: {path}: expected little-endian float64 in C order, header {header}")
    shape = tuple(int(x) for x in re.search(r"'shape': \(([^)]*)\)", header).group(1).split(",") if x.strip())
    count = 1
    for s in shape:
        count *= s
    return shape, list(struct.unpack(f"<{count}d", data[start:start + 8 * count]))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--build", default="build/release", help="the release build directory")
    parser.add_argument("--out", default="docs/reproduction/2026-12-24d", help="output directory")
    parser.add_argument("--work", default="out/replan-study", help="scratch: exports and learned policies")
    parser.add_argument("--cache", default="out/cache", help="model cache")
    args = parser.parse_args()
    build, out, work = pathlib.Path(args.build), pathlib.Path(args.out), pathlib.Path(args.work)
    few_shot = build / "tools/few_shot/few_shot"
    fewshot = build / "tools/dse_fewshot/dse-fewshot"
    replan = build / "tools/dse_replan/dse-replan"
    for tool in (few_shot, fewshot, replan):
        if not tool.exists():
            sys.exit(f"replan_study: {tool} is missing: build the examples first (scripts/build.sh)")
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "replan-logs"
    logs.mkdir(exist_ok=True)

    # The priors' data and the skills' sets.
    prior_args = []
    for prior in PRIORS:  # named by the file: priors/LineX.npy is the prior LineX
        d, data = work / "priors" / prior, work / "priors" / f"{prior}.npy"
        if not data.exists():
            run([few_shot, "--skill", prior, "--demos", "200", "--export", d])
            shutil.copyfile(d / "demos.npy", data)
        prior_args += ["--prior", data]
    for skill in SKILLS:
        d = work / skill
        if not (d / "fresh.npy").exists():
            run([few_shot, "--skill", skill, "--demos", "5", "--export", d])
        if not (d / "result/dse.composed").exists():
            run([fewshot, "--demos", d / "demos.npy", *prior_args, "--reference", d / "reference.npy", "--fresh",
                 d / "fresh.npy", "--out", d / "result", "--cache", args.cache], logs / f"dse-fewshot-{skill}.txt")

    def replanning(skill, extra, seed, tag):
        d = work / skill
        text = run([replan, "--policy", d / "result/dse.composed", "--start", d / "fresh.npy", "--episodes", "50",
                    "--demos", d / "fresh.npy", "--seed", seed, *extra],
                   logs / f"{skill}-{tag}-seed{seed}.txt")
        return figures(text)

    lines = ["# Smooth replanning: how dse-replan's plans join", "",
             f"`scripts/replan_study.py --out {args.out}`; CPU: {cpu()}.", "",
             "50 episodes per run from the fresh set's starts, 7 ticks executing 4 waypoints each (28 of the "
             "plans' 32), DDIM 10, clip 4, one thread, the fused network; ratios against the fresh set (the "
             "skill's trajectories from those same starts). Mean over noise seeds 1-3 (range).", "",
             "| skill | plans start on | hand-over step / demos' largest | roughness / demos' | at the hand-overs "
             "| speed / demos' | flange path vs the demo from that start [mm] | the first plan alone [mm] "
             "| plans/s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for skill in SKILLS:
        for label, extra in CONFIGS:
            rows = [replanning(skill, extra, seed, re.sub(r"[^a-z0-9]+", "-", label.lower())[:20]) for seed in SEEDS]
            get = lambda key: [r[key] for r in rows]  # noqa: E731
            lines.append(f"| {skill} | {label} | {span(get('handover'))} | {span(get('roughness'))} | "
                         f"{span(get('at_handovers'))} | {span(get('speed'))} | {span(get('path_mm'), 1)} | "
                         f"{span(get('first_plan_mm'), 1)} | {span(get('plans_per_s'), 0)} |")

    # The softness, on SpiralX (where it was chosen), and exact commits.
    lines += ["", "## How soft the committed waypoints are (SpiralX, seed 1)", "",
              "| plans start on | --commit-tolerance | hand-over step / demos' | roughness / demos' | "
              "at the hand-overs | flange path [mm] |", "|---|---|---|---|---|---|"]
    for source, commit in (("plan", "2"), ("plan", "3"), ("plan", "6"), ("path", "28")):
        for tolerance in ("0", "0.01", "0.03", "0.1"):
            if source == "plan" and commit in ("2", "3") and tolerance != "0":
                continue
            if source == "path" and tolerance == "0":  # 91 exact equations on 84 coefficients: rejected
                continue
            r = replanning("SpiralX", ["--commit-source", source, "--commit", commit, "--commit-tolerance", tolerance],
                           1, f"{source}{commit}-tol{tolerance}")
            lines.append(f"| {source}, {commit} waypoints | {tolerance} | {r['handover']:.2f} | {r['roughness']:.2f} | "
                         f"{r['at_handovers']:.2f} | {r['path_mm']:.1f} |")

    # Episodes three times the skills' length: the plans' start slides along the path.
    lines += ["", "## Episodes of 25 ticks (100 waypoints, three times the skills' length; seed 1)", "",
              "| skill | plans start on | hand-over step / demos' | roughness / demos' | speed / demos' | "
              "outside the joint limits by [rad] |", "|---|---|---|---|---|---|"]
    for skill in ("SpiralX", "OscX+LineXZ", "SMotion"):
        for label, extra in (CONFIGS[0], CONFIGS[2]):
            text = run([replan, "--policy", work / skill / "result/dse.composed", "--start", work / skill / "fresh.npy",
                        "--episodes", "50", "--demos", work / skill / "fresh.npy", "--ticks", "25", *extra],
                       logs / f"{skill}-long-{'alone' if extra else 'path'}.txt")
            outside = re.search(r"outside the joint limits by up to ([0-9.]+) rad", text)
            lines.append(f"| {skill} | {label} | {number(r'largest step across a replan ([0-9.]+)x', text):.2f} | "
                         f"{number(r'roughness ([0-9.]+)x, at the hand-overs', text):.2f} | "
                         f"{number(r'mean waypoint step ([0-9.]+)x', text):.2f} | "
                         f"{outside.group(1) if outside else 'within'} |")

    # Latency with every member evaluated: the OscX+LineXZ composition with weights 0.1 each.
    manifest = (work / "OscX+LineXZ/result/dse.composed").read_text().splitlines()
    every = work / "OscX+LineXZ/result/every-member.composed"
    every.write_text("\n".join([manifest[0]] + [re.sub(r"^member \S+", "member 0.1", m) for m in manifest[1:] if m])
                     + "\n")
    lines += ["", "## Latency with all 10 members evaluated (OscX+LineXZ's members, weights 0.1 each)", "",
              "Three alternating rounds of 350 plans each; median p50 and p99 over the rounds, plans/s (1 / mean "
              "latency) as the rounds' range.", "",
              "| network | q alone: p50 / p99 [ms], plans/s | the executed path: p50 / p99 [ms], plans/s |",
              "|---|---|---|"]
    for network in ("fused", "members", "half"):
        rounds = {"alone": [], "path": []}
        for r in range(3):
            for tag, extra in (("alone", ["--commit", "0"]), ("path", [])):
                text = run([replan, "--policy", every, "--start", work / "OscX+LineXZ/fresh.npy", "--episodes", "50",
                            "--network", network, *extra], logs / f"latency-{network}-{tag}-round{r + 1}.txt")
                rounds[tag].append((number(r"p50 ([0-9.]+) ms", text), number(r"p99 ([0-9.]+) ms", text),
                                    number(r"; ([0-9]+) plans/s", text)))
        cells = []
        for tag in ("alone", "path"):
            p50 = statistics.median(x[0] for x in rounds[tag])
            p99 = statistics.median(x[1] for x in rounds[tag])
            rate = [x[2] for x in rounds[tag]]
            cells.append(f"{p50:.3f} / {p99:.3f}, {min(rate):.0f}–{max(rate):.0f}")
        lines.append(f"| {network} | {cells[0]} | {cells[1]} |")

    # One episode's joints, drawn: q alone and the executed path, against the demo from that start.
    if shutil.which("gnuplot"):
        d = work / "SMotion"
        paths = {}
        for tag, extra in (("alone", ["--commit", "0"]), ("path", [])):
            file = work / f"joints-{tag}.npy"
            run([replan, "--policy", d / "result/dse.composed", "--start", d / "fresh.npy", "--episodes", "1",
                 "--out", file, *extra])
            paths[tag] = load_npy(file)
        demo_shape, demo = load_npy(d / "fresh.npy")
        (_, waypoints, dof), _ = paths["path"]
        dat = out / "replan-joints.dat"
        with dat.open("w") as f:
            for k in range(waypoints):
                row = [k] + [paths[t][1][k * dof + j] for t in ("alone", "path") for j in range(dof)]
                row += [demo[k * dof + j] for j in range(dof)]
                f.write(" ".join(f"{v:.6f}" for v in row) + "\n")
        plots = []
        for j in range(dof):
            plots.append(f"'{dat.name}' u 1:{2 + j} w l lc rgb '#d62728' t '{'q alone' if j == 0 else ''}'")
            plots.append(f"'{dat.name}' u 1:{2 + dof + j} w l lw 2 lc rgb '#1f77b4' t "
                         f"'{'plans on the executed path' if j == 0 else ''}'")
            plots.append(f"'{dat.name}' u 1:{2 + 2 * dof + j} w l dt 2 lc rgb 'black' t "
                         f"'{'the demo from that start' if j == 0 else ''}'")
        gp = out / "replan-joints.gp"
        gp.write_text("set terminal pngcairo size 1100,700\nset output 'replan-joints.png'\n"
                      "set title 'dse-replan, SMotion, one episode: the 7 joints [rad] over the executed waypoints "
                      "(a replan every 4)'\nset xlabel 'waypoint'\nset ylabel 'rad'\nset key outside bottom center "
                      "horizontal\nset xtics 4\nset grid xtics\nplot " + ", \\\n  ".join(plots) + "\n")
        subprocess.run(["gnuplot", gp.name], cwd=out, check=True)
        lines += ["", "![one SMotion episode's joints](replan-joints.png)"]
    (out / "replan.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'replan.md'}")


def cpu():
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                return f"{line.split(':', 1)[1].strip()}, {os.cpu_count()} CPUs"
    except OSError:
        pass
    return "unknown"


if __name__ == "__main__":
    main()
