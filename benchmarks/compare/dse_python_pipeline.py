#!/usr/bin/python3
"""dse's side of the side-by-side table through its Python API, at the few-shot pipeline's shapes
(the workload of benchmarks/pipeline.cpp; benchmarks/compare/side_by_side.sh runs this script):

    DSE_NUM_THREADS=N PYTHONPATH=build/release/python /usr/bin/python3 \\
        benchmarks/compare/dse_python_pipeline.py [--quick] [--figures composed,replan,train,mmd]

  composed  dse.ComposedPolicy.sample: 11 members, batch 50, DDIM-10, x0 clipped to +-4, the members
            one by one and fused into one network (fused=True)
  replan    the same at batch 1, 10 and 11 members, also fused with half-precision weights
            (both: also fused with bfloat16 products)
  train     dse.train_policy per step at batch 256 (width 512, depth 2, 12 DCT coefficients, the
            pipeline's clipping, EMA and schedule): the difference of a 2S- and an S-step run over
            S steps, so that the set-up both runs pay cancels
  mmd       dse.MmdFk.value_and_gradient: 50 rollouts (50, 32, 7) against 15 demos, float64

The members are pipeline-shaped policies trained briefly on generated CircleX demonstrations (the
timing does not depend on the weights: the clip bounds the samples). The thread count is the
default pool's, DSE_NUM_THREADS (printed). One JSON object per figure on stdout; notes on stderr.
"""

import argparse
import json
import os
import sys

import numpy as np

import dse
from single_call_timing import median_range


def emit(figure, seconds, threads, repeats, **extra):
    median, low, high = seconds
    print(json.dumps({"side": "dse-python", "figure": figure, "threads": threads, "seconds_median": median,
                      "seconds_min": low, "seconds_max": high, "repeats": repeats, **extra}), flush=True)


def pipeline_options(steps, bf16_products=False):
    # The pipeline's defaults (dse.TrainingOptions() mirrors dse::PolicyTrainingOptions), fewer steps.
    o = dse.TrainingOptions()
    o.steps = steps
    o.bf16_products = bf16_products
    return o


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--figures", default="composed,replan,train,mmd",
                        help="comma-separated subset of composed,replan,train,mmd")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke test, not a figure)")
    args = parser.parse_args(argv)
    figures = set(args.figures.split(","))
    unknown = figures - {"composed", "replan", "train", "mmd"}
    if unknown:
        parser.error(f"unknown figure(s): {', '.join(sorted(unknown))}")
    threads = int(os.environ.get("DSE_NUM_THREADS", os.cpu_count() or 1))
    repeats = 3 if args.quick else 15
    print(f"dse {dse.__version__} from {os.path.dirname(dse.__file__)}, DSE_NUM_THREADS={threads}", file=sys.stderr)

    chain = dse.Chain.fr3()
    demos = dse.generate_demonstrations(chain, "CircleX", 64, seed=11)
    normalizer = dse.Normalizer.fit("minmax", demos.trajectories)
    options = pipeline_options(20)
    basis = dse.fit_training_basis(options, normalizer, demos)
    schedule = dse.BetaSchedule.cosine(100)

    if figures & {"composed", "replan"}:
        member = dse.train_policy(demos, normalizer, basis, schedule, options)
        assert member.action_dim == 84 and member.architecture["width"] == 512
        starts = demos.observations
        for figure, count, rows in (("composed", 11, 50), ("replan", 10, 1), ("replan", 11, 1)):
            if figure not in figures:
                continue
            composed = dse.compose([member] * count, np.full(count, 1.0 / count))
            obs = starts[np.arange(rows) % len(starts)] if rows > 1 else starts[0]
            n = repeats if rows > 1 else 10 * repeats
            # Half-precision weights only where they pay, at batch 1 (the weight stream); bfloat16
            # products at both batches.
            forms = [(False, False, False), (True, False, False), (True, False, True)]
            forms += [(True, True, False)] if rows == 1 else []
            for fused, half, bf16 in forms:
                seconds = median_range(lambda: composed.sample(obs, seed=7, fused=fused, half_weights=half,
                                                               bf16_products=bf16), n, 3)
                emit(figure, seconds, threads, n, members=count, batch=rows, fused=fused, half_weights=half,
                     bf16_products=bf16,
                     formulation="ComposedPolicy.sample" + (", fused" if fused else "") +
                     (", half-precision weights" if half else "") + (", bfloat16 products" if bf16 else ""))

    if "train" in figures:
        steps = 40 if args.quick else 300
        for bf16 in (False, True):
            runs = {}
            for s in (steps, 2 * steps):
                runs[s] = median_range(lambda: dse.train_policy(demos, normalizer, basis, schedule,
                                                                pipeline_options(s, bf16)), 3, 1)
            per_step = tuple((runs[2 * steps][i] - runs[steps][i]) / steps for i in range(3))
            # The difference of two medians; min and max are those of the difference of the extremes.
            per_step = (per_step[0], (runs[2 * steps][1] - runs[steps][2]) / steps,
                        (runs[2 * steps][2] - runs[steps][1]) / steps)
            emit("train", per_step, threads, 3, batch=256, bf16_products=bf16, steps=[steps, 2 * steps],
                 formulation="train_policy, per step" + (", bfloat16 products" if bf16 else ""))

    if "mmd" in figures:
        rng = np.random.default_rng(3)
        ready = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
        ramp = np.linspace(0.0, 1.0, 32)[None, :, None]

        def trajectories(count):
            return ready + 0.2 * rng.standard_normal((count, 1, 7)) + 0.3 * rng.standard_normal((count, 1, 7)) * ramp

        objective = dse.MmdFk(chain, trajectories(15), 500.0)
        samples = trajectories(50)
        seconds = median_range(lambda: objective.value_and_gradient(samples), 10 * repeats, 5)
        emit("mmd", seconds, threads, 10 * repeats, samples=50, demos=15, dtype="float64",
             formulation="MmdFk.value_and_gradient")


if __name__ == "__main__":
    main()
