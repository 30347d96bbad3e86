#!/usr/bin/python3
"""Few-shot learning of SpiralX on the FR3 from 5 demonstrations by composing diffusion policies
(the C++ tools/few_shot quick run, in Python): train two priors and a few-shot policy, find the
vanilla and the DSE weights by minimising MMD-FK to the demos, score both against held-out data.

    /usr/bin/python3 python/examples/few_shot.py [--quick] [--steps N] [--out DIR]
"""
import argparse
import pathlib

import dse

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--steps", type=int, default=3000, help="training steps per prior (default 3000)")
parser.add_argument("--quick", action="store_true", help="a smoke run: tiny networks, 100 steps")
parser.add_argument("--out", default="out/python_few_shot", help="where the composed policy goes")
args = parser.parse_args()
steps, width = (100, 64) if args.quick else (args.steps, 512)

chain = dse.Chain.fr3()
priors = {name: dse.generate_demonstrations(chain, name, 100, seed=i) for i, name in enumerate(["Line+X/+Y", "CircleX"])}
demos = dse.generate_demonstrations(chain, "SpiralX", 5, seed=100)
reference = dse.generate_demonstrations(chain, "SpiralX", 50, seed=1_000_000)
pooled = dse.TrajectoryDataset.concatenate([dse.TrajectoryDataset(d.trajectories) for d in priors.values()])
normalizer = dse.Normalizer.fit("minmax", pooled.trajectories)
basis = dse.fit_training_basis(dse.TrainingOptions(), normalizer, pooled)


def train(data, steps):
    options = dse.TrainingOptions(steps=steps, width=width)
    return dse.train_policy(data, normalizer, basis, dse.BetaSchedule.cosine(100), options, progress=dse.progress_bar())


policies = [train(data, steps) for data in priors.values()]
few_shot = train(demos, max(steps // 3, 1))

gamma = dse.median_heuristic_gamma(chain, reference.trajectories)
fresh = dse.generate_demonstrations(chain, "SpiralX", 50, seed=2_000_000).observations
methods = {"vanilla": (policies, list(priors)), "DSE": (policies + [few_shot], list(priors) + ["few-shot"])}
for method, (members, names) in methods.items():
    composed, found = dse.search_composition(members, chain, demos, names=names, max_iterations=20)
    score = dse.mmd_fk(chain, composed.sample(fresh, seed=31), reference.trajectories, gamma)
    print(f"{method:8s} weights {found.weights.round(3)}  MMD-FK to held-out SpiralX {score:.4f}  "
          f"({found.evaluations} evaluations, {found.seconds:.1f} s)")
    pathlib.Path(args.out).mkdir(parents=True, exist_ok=True)
    composed.save(pathlib.Path(args.out) / f"{method.lower()}.composed")
