#!/usr/bin/python3
"""The markdown table of a benchmarks/compare/side_by_side.sh run:

    /usr/bin/python3 benchmarks/compare/side_by_side_table.py DIR > DIR/table.md

DIR holds machine.txt and, per round k, roundk-pipeline.json and roundk-kinematics.json (Google
Benchmark), roundk-python1.jsonl and roundk-python2.jsonl (dse_python_pipeline.py) and
roundk-torch.jsonl (torch_pipeline_reference.py); noflush-pipeline.json and noflush-torch.jsonl
come from the runs without FTZ/DAZ. For each figure and side the round's value is that side's best
configuration (threads, formulation) in that round; the table gives the median over the rounds and
their range, each ratio computed within a round (torch's time over dse's, > 1: dse is faster), and
the FLOPs each side executes. Fractions of the peak divide executed GFLOP/s by the FMA rate that
BM_FmaPeak measured in the same round at the same thread count.
"""

import argparse
import glob
import json
import os
import re
import statistics
import sys


def read_gbench(path):
    with open(path) as f:
        data = json.load(f)
    out = {}
    for b in data["benchmarks"]:
        if b.get("run_type", "iteration") != "iteration":
            continue
        seconds = b["real_time"] * {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}[b["time_unit"]]
        out[b["name"]] = dict(b, seconds=seconds)
    return out, data.get("context", {})


def read_jsonl(path):
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def cpp_threads(name):
    m = re.search(r"threads:(\d+)", name)
    return int(m.group(1)) if m else 1


class Round:
    def __init__(self, directory, k):
        stem = os.path.join(directory, f"round{k}")
        self.pipeline, self.context = read_gbench(stem + "-pipeline.json")
        self.kinematics, _ = read_gbench(stem + "-kinematics.json")
        self.python = read_jsonl(stem + "-python1.jsonl") + read_jsonl(stem + "-python2.jsonl")
        self.torch = read_jsonl(stem + "-torch.jsonl")

    def peak(self, threads):
        return self.pipeline[f"BM_FmaPeak/threads:{threads}/real_time"]["GFLOP/s"] * 1e9

    def best_cpp(self, pattern):
        rows = [b for n, b in self.pipeline.items() if re.fullmatch(pattern, n)]
        if not rows:
            raise KeyError(f"no dse benchmark matches {pattern}")
        b = min(rows, key=lambda b: b["seconds"])
        return b["seconds"], b["name"].replace("/real_time", ""), b.get("GFLOP", 0.0) * 1e9, cpp_threads(b["name"])

    def best_python(self, figure, **match):
        rows = [r for r in self.python if r["figure"] == figure and all(r.get(k) == v for k, v in match.items())]
        r = min(rows, key=lambda r: r["seconds_median"])
        return r["seconds_median"], f"{r['formulation']}, {r['threads']} thread(s)", r["threads"]

    def best_torch(self, figure, **match):
        rows = [r for r in self.torch if r.get("figure") == figure and "seconds_median" in r
                and all(r.get(k) == v for k, v in match.items())]
        r = min(rows, key=lambda r: r["seconds_median"])
        return (r["seconds_median"], f"{r['formulation']}, {r['threads']} thread(s)",
                (r.get("executed_gflop") or 0.0) * 1e9, r["threads"])


def fmt_time(seconds):
    if seconds >= 1e-1:
        return f"{seconds * 1e3:.0f} ms"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.2f} ms"
    if seconds >= 1e-6:
        return f"{seconds * 1e6:.1f} µs"
    return f"{seconds * 1e9:.1f} ns"


def summary(values, fmt):
    """median [min–max] of one value per round."""
    if len(values) == 1:
        return fmt(values[0])
    return f"{fmt(statistics.median(values))} [{fmt(min(values))}–{fmt(max(values))}]"


def most_common(labels):
    return max(set(labels), key=labels.count)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("directory")
    args = parser.parse_args(argv)
    d = args.directory
    count = len(glob.glob(os.path.join(d, "round*-pipeline.json")))
    if count == 0:
        parser.error(f"{d}: no round*-pipeline.json")
    rounds = [Round(d, k) for k in range(1, count + 1)]
    machine = open(os.path.join(d, "machine.txt")).read()

    def field(name):
        m = re.search(rf"^{name}\s*:\s*(.+)$", machine, re.M)
        return m.group(1).strip() if m else "?"

    env = next(r for r in rounds[0].torch if r.get("figure") == "environment")
    loads = [r["load_average_1min"] for rd in rounds for r in rd.torch if "load_average_1min" in r]
    print(f"# dse against PyTorch at the pipeline's shapes, {field('date')}\n")
    cpus, per_core = field(r"CPU\(s\)"), field(r"Thread\(s\) per core")
    print(f"- CPU: {field('Model name')}, family {field('CPU family')}, model {field('Model')}, "
          f"{cpus} CPUs ({per_core} thread(s) per core); {field('L2 cache')} L2, "
          f"{field('L3 cache')} L3; `cpu MHz` {field('cpu MHz')}; perf's cycle counter: "
          f"{'not exposed (no measured clock)' if 'not supported' in machine else 'exposed'}.")
    print(f"- dse {field('git')}, `-O3 -march=native`, FTZ/DAZ set (`--flush_denormals`); PyTorch {env['torch']} "
          f"on {env['openblas']}, `inference_mode`, `set_flush_denormal(True)`.")
    print(f"- {count} rounds, each dse C++, dse Python, torch in turn; each cell is the median over the rounds "
          f"[range]; a ratio is torch's time over dse's within one round (> 1: dse is faster). torch's 1-minute "
          f"load average during its runs (its own and the previous side's work included): "
          f"{min(loads):.2f}–{max(loads):.2f}.")
    peaks = {t: [rd.peak(t) for rd in rounds] for t in (1, 2)}
    print(f"- FMA peak (BM_FmaPeak, 16 independent 512-bit FMA chains a thread): "
          f"{summary([p * 1e-9 for p in peaks[1]], lambda v: f'{v:.0f}')} GFLOP/s on 1 thread, "
          f"{summary([p * 1e-9 for p in peaks[2]], lambda v: f'{v:.0f}')} on 2: the denominators of '% peak'.\n")

    print("| figure | dse C++ | dse Python | torch, best | C++ vs torch | Python vs torch | "
          "executed GFLOP: dse / torch | % FMA peak: dse / torch |")
    print("|---|---|---|---|---|---|---|---|")

    def row(title, cpp_pattern, py, torch, flops=True):
        """py: (figure, match), or a list of them whose best is taken."""
        c = [rd.best_cpp(cpp_pattern) for rd in rounds]
        alternatives = py if isinstance(py, list) else [py]
        p = [min((rd.best_python(f, **m) for f, m in alternatives), key=lambda x: x[0]) for rd in rounds]
        t = [rd.best_torch(torch[0], **torch[1]) for rd in rounds]
        cells = [title,
                 f"{summary([x[0] for x in c], fmt_time)} ({most_common([x[1] for x in c])})",
                 f"{summary([x[0] for x in p], fmt_time)} ({most_common([x[1] for x in p])})",
                 f"{summary([x[0] for x in t], fmt_time)} ({most_common([x[1] for x in t])})",
                 summary([tt[0] / cc[0] for tt, cc in zip(t, c)], lambda v: f"{v:.2f}×"),
                 summary([tt[0] / pp[0] for tt, pp in zip(t, p)], lambda v: f"{v:.2f}×")]
        if flops:
            cells.append(f"{c[0][2] * 1e-9:.4g} / {t[0][2] * 1e-9:.4g}")
            dse_peak = [cc[2] / cc[0] / rd.peak(cc[3]) * 100 for cc, rd in zip(c, rounds)]
            torch_peak = [tt[2] / tt[0] / rd.peak(tt[3]) * 100 for tt, rd in zip(t, rounds)]
            cells.append(f"{summary(dse_peak, lambda v: f'{v:.0f}')} / {summary(torch_peak, lambda v: f'{v:.0f}')}")
        else:
            cells += ["—", "—"]
        print("| " + " | ".join(cells) + " |")

    float_py = {"half_weights": False, "bf16_products": False}
    row("composed objective's rollouts: 11 members, DDIM-10, clip ±4, batch 50",
        r"BM_PipelineComposed<(Unfused|Fused)>/threads:\d/real_time", ("composed", {"bf16_products": False}),
        ("composed", {"dtype": "float32"}))
    row("the same, 16-bit: dse's bfloat16 products (float sums), torch's best in float32 or bfloat16",
        r"BM_PipelineComposed<FusedBf16>/threads:\d/real_time", ("composed", {"bf16_products": True}),
        ("composed", {}), flops=False)
    for members in (10, 11):
        row(f"replanning, batch 1, {members} members, DDIM-10, 1 thread",
            rf"BM_PipelineReplan<Fused>/members:{members}/threads:1/real_time",
            ("replan", {"members": members, "threads": 1, **float_py}),
            ("replan", {"members": members, "threads": 1, "dtype": "float32"}))
        row("the same, either side's best thread count",
            rf"BM_PipelineReplan<(Fused|Unfused)>/members:{members}/threads:\d/real_time",
            ("replan", {"members": members, **float_py}),
            ("replan", {"members": members, "dtype": "float32"}))
        row("the same, 16-bit: dse's best of half-precision weights and bfloat16 products (float sums), "
            "torch's best in float32 or bfloat16; either side's best thread count",
            rf"BM_PipelineReplan<(FusedHalf|FusedBf16)>/members:{members}/threads:\d/real_time",
            [("replan", {"members": members, "half_weights": True}),
             ("replan", {"members": members, "bf16_products": True})],
            ("replan", {"members": members}), flops=False)
    row("training step, one member, batch 256 (clip, EMA, warm-up + cosine)",
        r"BM_PipelineTrainingStep/threads:\d/real_time", ("train", {"bf16_products": False}),
        ("train", {"dtype": "float32"}))
    row("the same, 16-bit: dse's bfloat16 products (float sums, weight gradients and Adam), "
        "torch's best in float32 or bfloat16 (CPU autocast)",
        r"BM_PipelineTrainingStepBf16/threads:\d/real_time", ("train", {"bf16_products": True}), ("train", {}),
        flops=False)
    row("MMD-FK value + gradient in the joints, 50 × 32 × 7 against 15 demos, float64",
        r"BM_PipelineMmdFk/threads:\d/real_time", ("mmd", {}), ("mmd", {"dtype": "float64"}), flops=False)
    row("the same, torch in float32 (dse float64)",
        r"BM_PipelineMmdFk/threads:\d/real_time", ("mmd", {}), ("mmd", {"dtype": "float32"}), flops=False)

    # The Python API against the C++ path it calls, same form and thread count, paired by round.
    print()
    print("| through Python against C++, same form | dse C++ | dse Python | Python ÷ C++ |")
    print("|---|---|---|---|")
    same = [
        ("composed, 11 members, batch 50, one by one, 2 threads",
         "BM_PipelineComposed<Unfused>/threads:2/real_time", ("composed", {"threads": 2, "fused": False})),
        ("composed, the same fused, 2 threads",
         "BM_PipelineComposed<Fused>/threads:2/real_time", ("composed", {"threads": 2, "fused": True, **float_py})),
        ("composed, the same with bfloat16 products, 2 threads",
         "BM_PipelineComposed<FusedBf16>/threads:2/real_time", ("composed", {"threads": 2, "bf16_products": True})),
        ("replanning, 10 members, batch 1, one by one, 1 thread",
         "BM_PipelineReplan<Unfused>/members:10/threads:1/real_time",
         ("replan", {"threads": 1, "members": 10, "fused": False, **float_py})),
        ("replanning, 10 members, batch 1, fused, 1 thread",
         "BM_PipelineReplan<Fused>/members:10/threads:1/real_time",
         ("replan", {"threads": 1, "members": 10, "fused": True, **float_py})),
        ("replanning, 10 members, batch 1, bfloat16 products, 1 thread",
         "BM_PipelineReplan<FusedBf16>/members:10/threads:1/real_time",
         ("replan", {"threads": 1, "members": 10, "bf16_products": True})),
        ("training step, batch 256, 2 threads", "BM_PipelineTrainingStep/threads:2/real_time",
         ("train", {"threads": 2, "bf16_products": False})),
        ("MMD-FK value + gradient, 2 threads", "BM_PipelineMmdFk/threads:2/real_time", ("mmd", {"threads": 2})),
    ]
    for title, name, (figure, match) in same:
        c = [rd.pipeline[name]["seconds"] for rd in rounds]
        p = [rd.best_python(figure, **match)[0] for rd in rounds]
        print(f"| {title} | {summary(c, fmt_time)} | {summary(p, fmt_time)} | "
              f"{summary([pp / cc for pp, cc in zip(p, c)], lambda v: f'{v:.2f}×')} |")

    # Half-precision weights and the kinematics, which have no torch row of their own.
    half = [rd.best_cpp(r"BM_PipelineReplan<FusedHalf>/members:10/threads:1/real_time") for rd in rounds]
    fused = [rd.best_cpp(r"BM_PipelineReplan<Fused>/members:10/threads:1/real_time") for rd in rounds]
    print()
    print(f"- Replanning with the fused network's weights stored in half precision (float sums; no torch "
          f"counterpart measured): {summary([h[0] for h in half], fmt_time)} for 10 members on 1 thread, "
          f"{summary([f[0] / h[0] for f, h in zip(fused, half)], lambda v: f'{v:.2f}×')} the float weights' speed.")
    # bfloat16 products against the rate of the instruction they run on, in the same round.
    if all("BM_Bf16Peak/threads:2/real_time" in rd.pipeline for rd in rounds):
        bf16_peak = [rd.pipeline["BM_Bf16Peak/threads:2/real_time"]["GFLOP/s"] for rd in rounds]
        composed_bf16 = [rd.pipeline["BM_PipelineComposed<FusedBf16>/threads:2/real_time"] for rd in rounds]
        float_run = [rd.pipeline["BM_PipelineComposed<Fused>/threads:2/real_time"] for rd in rounds]
        print(f"- bfloat16 products (`vdpbf16ps`, 4 FLOP a lane): BM_Bf16Peak {summary(bf16_peak, lambda v: f'{v:.0f}')} "
              f"GFLOP/s on 2 threads, {summary([b / rd.peak(2) * 1e9 for b, rd in zip(bf16_peak, rounds)], lambda v: f'{v:.2f}×')} "
              f"the FMA peak; the composed run with them executes the float run's "
              f"{composed_bf16[0]['GFLOP']:.4g} GFLOP at "
              f"{summary([c['GFLOP/s'] for c in composed_bf16], lambda v: f'{v:.0f}')} GFLOP/s, "
              f"{summary([c['GFLOP/s'] / b * 100 for c, b in zip(composed_bf16, bf16_peak)], lambda v: f'{v:.0f}')} % of "
              f"that peak, {summary([f['seconds'] / c['seconds'] for f, c in zip(float_run, composed_bf16)], lambda v: f'{v:.2f}×')} "
              f"the float run's speed (odd depths padded to a pair: the observation block's 7 columns run as 8).")

    def rate(name):
        return [rd.pipeline[name]["GB/s"] for rd in rounds]

    def percent(values):
        return summary(values, lambda v: f"{v:.0f}")

    for threads in (1, 2):
        stream = [rd.pipeline[f"BM_PipelineReplan<Fused>/members:10/threads:{threads}/real_time"]["weight_GB/s"]
                  for rd in rounds]
        l3 = rate(f"BM_ReadBandwidth/MB:16/threads:{threads}/real_time")
        mem = rate(f"BM_ReadBandwidth/MB:512/threads:{threads}/real_time")
        lead = ("Batch 1 streams its weights (15.7 MB for 11 members, 14.3 MB for 10) each step: on 1 thread "
                if threads == 1 else "On 2 threads (each streams the weights of half the members) ")
        print(f"- {lead}the fused float call reads {percent(stream)} GB/s, against {percent(l3)} GB/s that "
              f"{threads} thread(s) read from a 16 MB buffer (L3) and {percent(mem)} GB/s from 512 MB (memory): "
              f"{percent([s / b * 100 for s, b in zip(stream, l3)])} % of that L3 rate.")

    def kin(name):
        return [rd.kinematics[name]["seconds"] if "per_configuration" not in rd.kinematics[name]
                else rd.kinematics[name]["per_configuration"] for rd in rounds]

    scalar, kdl = kin("ControlPoints/dse_double"), kin("ControlPoints/kdl_one_pass")
    batched = kin("ControlPointsBatched/dse_double/configurations:1600")
    print(f"- FK of the FR3's control points, double, one configuration: dse scalar "
          f"{summary(scalar, fmt_time)} against KDL's `ChainFkSolverPos_recursive` {summary(kdl, fmt_time)} "
          f"(scalar against scalar: {summary([k / s for k, s in zip(kdl, scalar)], lambda v: f'{v:.1f}×')}); "
          f"dse batched over 1600 configurations {summary(batched, fmt_time)} a configuration against KDL looped "
          f"over them ({summary([k / b for k, b in zip(kdl, batched)], lambda v: f'{v:.1f}×')}).")

    # Denormals: the same figures without FTZ/DAZ (dse) and without set_flush_denormal (torch).
    nf_path, nft_path = os.path.join(d, "noflush-pipeline.json"), os.path.join(d, "noflush-torch.jsonl")
    if os.path.exists(nf_path) and os.path.exists(nft_path):
        nf, _ = read_gbench(nf_path)
        nft = read_jsonl(nft_path)
        last = rounds[-1]
        parts = []
        for name in ("BM_PipelineComposed<Unfused>/threads:2/real_time", "BM_PipelineTrainingStep/threads:2/real_time",
                     "BM_PipelineReplan<Fused>/members:10/threads:1/real_time"):
            parts.append(f"{name.split('/')[0]}: {nf[name]['seconds'] / last.pipeline[name]['seconds']:.2f}×")
        for figure, match in (("composed", {"formulation": "stacked_split", "threads": 1}),
                              ("train", {"formulation": "adam_default", "threads": 1})):
            a = [r for r in nft if r.get("figure") == figure and all(r.get(k) == v for k, v in match.items())]
            b = [r for r in last.torch if r.get("figure") == figure and all(r.get(k) == v for k, v in match.items())]
            if a and b:
                parts.append(f"torch {figure} ({match['formulation']}, 1 thread): "
                             f"{a[0]['seconds_median'] / b[0]['seconds_median']:.2f}×")
        print(f"- Without flushing denormals, time relative to the last round's flushed run: {'; '.join(parts)}.")
    checks = [r for r in rounds[0].torch if r.get("figure") in ("composed_dse_check", "mmd_check")]
    for c in checks:
        if c["figure"] == "mmd_check":
            print(f"- Same function: torch's MMD-FK (float64) equals dse's to {c['value_rel_diff_vs_dse']:.1e} "
                  f"(value) and {c['gradient_rel_diff_vs_dse']:.1e} (gradient), relative.")
        else:
            print(f"- Same function: torch's composed DDIM-10 samples equal `dse.ComposedPolicy.sample`'s on dse's "
                  f"noise to {c['composed_samples_rad']:.1e} rad.")
    print("- FLOPs are the matrix products each side executes: dse folds the time-embedding term (and, fused, the "
          "observation term) of the first layer into a bias once a call (or a run); torch's split formulations do "
          "the same, its stacked ones multiply them per row. Neither side's element-wise work is counted.")


if __name__ == "__main__":
    sys.exit(main())
