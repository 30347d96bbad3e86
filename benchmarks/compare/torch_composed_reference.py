#!/usr/bin/python3
"""PyTorch's side of composed sampling on the pinned workload (shared/bench/reference.json), the
figure benchmarks/mlp.cpp's BM_ComposedSampling measures in dse: `composition.models` reference
MLPs, eps = sum_i w_i eps_i with equal weights, one full DDPM run (every training step,
fixed_small posterior variance, no clipping) at the composition batch, float32.

    benchmarks/compare/with_openblas.sh /usr/bin/python3 benchmarks/compare/torch_composed_reference.py \\
        [--threads N] [--train-steps N] [--blocks N] [--allow-atlas] [path/to/reference.json]

Each member is trained for --train-steps Adam steps (default 200, lr 1e-3, training batch, on one
thread) from its own seed on the synthetic smooth trajectories of torch_reference.py, so that
sampling sees realistic activations. The observations are the first rows of the data and all
noise (x_T and every step's z) is drawn before the timing. The run is timed two ways:

  loop     a Python loop over the members at every step, each called as its nn.Module;
  stacked  the members' weights stacked as (models, in, out) tensors, every layer one
           torch.baddbmm over all members, and the weighted sum one reduction (tensordot).

Both must give the same samples up to float32 rounding (the maximum difference is printed). It
also measures sgemm 2048^3 (torch.mm) and prints the floor it implies for the run's matrix-product
FLOPs, 2 x batch x sum_l in_l out_l x models x steps. Times are medians over --blocks blocks
(torch_reference.time_it). Like the other comparisons it prints the BLAS torch loaded and refuses
ATLAS unless --allow-atlas is given.
"""

import math
import re
import sys
import time

import torch

from torch_reference import (
    MlpDenoiser,
    cosine_alpha_bars,
    loaded_blas_paths,
    openblas_info,
    read_workload,
    require_blas,
    synthetic_data,
    time_it,
    training_step,
    workload_parser,
)


def ddpm_coefficients(alpha_bars):
    """Per step k (t = T-1 .. 0) the DDPM fixed_small update x <- c_x x + c_eps eps + sigma z, the
    x0 prediction folded in: the plan of dse::makeDdpmPlan over every training step."""
    steps = []
    for t in reversed(range(alpha_bars.shape[0])):
        ab = alpha_bars[t].item()
        ab_prev = alpha_bars[t - 1].item() if t > 0 else 1.0
        alpha_tilde = ab / ab_prev
        beta_tilde = 1.0 - alpha_tilde
        coef_x0 = math.sqrt(ab_prev) * beta_tilde / (1.0 - ab)
        coef_x = math.sqrt(alpha_tilde) * (1.0 - ab_prev) / (1.0 - ab)
        sigma = math.sqrt(max((1.0 - ab_prev) / (1.0 - ab) * beta_tilde, 1e-20)) if t > 0 else 0.0
        # x0_hat = (x - sqrt(1 - ab) eps) / sqrt(ab)
        steps.append((t, coef_x0 / math.sqrt(ab) + coef_x, -coef_x0 * math.sqrt(1.0 - ab) / math.sqrt(ab), sigma))
    return steps


class StackedMembers:
    """The members' Linear layers stacked over the members: weights (M, in, out), biases (M, 1, out)."""

    def __init__(self, models):
        linears = [[m for m in model.net if isinstance(m, torch.nn.Linear)] for model in models]
        self.weights = [torch.stack([layers[k].weight.detach().t() for layers in linears]).contiguous()
                        for k in range(len(linears[0]))]
        self.biases = [torch.stack([layers[k].bias.detach()[None, :] for layers in linears]).contiguous()
                       for k in range(len(linears[0]))]
        self.embed = models[0].embed  # the same frequencies in every member

    def __call__(self, x, t, obs):  # (B, D) -> (M, B, D)
        h = torch.cat([x, self.embed(t), obs], dim=1).expand(self.weights[0].shape[0], -1, -1)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if k < last:
                h = torch.nn.functional.silu(h)
        return h


def sample(steps, x_T, z, obs, composed_eps):
    """One DDPM run from x_T with the pre-drawn z[k]; composed_eps(x, t_tensor) -> (B, D)."""
    x = x_T.clone()
    rows = x.shape[0]
    for k, (t, coef_x, coef_eps, sigma) in enumerate(steps):
        eps = composed_eps(x, torch.full((rows,), t, dtype=torch.long))
        x.mul_(coef_x).add_(eps, alpha=coef_eps)
        if sigma > 0.0:
            x.add_(z[k], alpha=sigma)
    return x


def main():
    parser = workload_parser(__doc__)
    parser.add_argument("--train-steps", type=int, default=200, help="Adam steps per member (default 200)")
    parser.add_argument("--blocks", type=int, default=5, help="timed blocks of >= 3 runs, median (default 5)")
    args = parser.parse_args()
    workload = read_workload(args)
    den = workload["denoiser"]
    horizon, dof, obs_dim = workload["horizon"], workload["dof"], workload["obs_dim"]
    num_models, batch = workload["composition"]["models"], workload["composition"]["batch"]
    train_batch = workload["training"]["batch"]
    # The members are trained on one thread, whatever --threads: the same weights for any thread
    # count, and no OpenMP barriers around small training kernels on a busy machine (untimed).
    torch.set_num_threads(1)
    require_blas(args.allow_atlas)

    action_dim = horizon * dof
    alpha_bars = cosine_alpha_bars(workload["schedule"]["train_steps"])
    generator = torch.Generator().manual_seed(2024)
    trajectories, observations = synthetic_data(4096, horizon, dof, generator)
    models, losses = [], []
    start = time.perf_counter()
    for i in range(num_models):
        torch.manual_seed(1 + i)
        model = MlpDenoiser(action_dim, obs_dim, den["width"], den["depth"], den["time_embedding"])
        optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
        member_generator = torch.Generator().manual_seed(3000 + i)
        for _ in range(args.train_steps):
            loss = training_step(model, optimiser, trajectories, observations, alpha_bars, train_batch,
                                 member_generator)
        model.eval()
        models.append(model)
        losses.append(loss)
    print(f"setup: {num_models} members, {args.train_steps} Adam steps each (lr 1e-3, batch {train_batch}) "
          f"on one thread in {time.perf_counter() - start:.1f} s, last losses {min(losses):.4f} .. "
          f"{max(losses):.4f}", flush=True)
    torch.set_num_threads(args.threads)

    steps = ddpm_coefficients(alpha_bars)
    noise = torch.Generator().manual_seed(7)
    x_T = torch.randn(batch, action_dim, generator=noise)
    z = torch.randn(len(steps), batch, action_dim, generator=noise)
    obs = observations[:batch].contiguous()
    weights = torch.full((num_models,), 1.0 / num_models)
    member_weights = weights.tolist()
    stacked = StackedMembers(models)

    def loop_eps(x, t):
        eps = models[0](x, t, obs).mul_(member_weights[0])
        for w, model in zip(member_weights[1:], models[1:]):
            eps.add_(model(x, t, obs), alpha=w)
        return eps

    def stacked_eps(x, t):
        return torch.tensordot(weights, stacked(x, t, obs), dims=1)

    def run_loop():
        with torch.inference_mode():
            return sample(steps, x_T, z, obs, loop_eps)

    def run_stacked():
        with torch.inference_mode():
            return sample(steps, x_T, z, obs, stacked_eps)

    samples_loop, samples_stacked = run_loop(), run_stacked()
    difference = (samples_loop - samples_stacked).abs().max().item()
    scale = samples_loop.abs().max().item()
    print(f"samples: max |x| {scale:.3f} (the data's range is about 1.2), "
          f"max |loop - stacked| {difference:.3g}", flush=True)
    if not math.isfinite(scale) or difference > 1e-4 * max(1.0, scale):
        print(f"loop and stacked samples differ by {difference:.3g} (max |x| {scale:.3g}): more than float32 "
              "rounding", file=sys.stderr)
        sys.exit(1)

    layer_macs = [m.in_features * m.out_features for m in models[0].net if isinstance(m, torch.nn.Linear)]
    call_flops = 2.0 * batch * sum(layer_macs)
    run_flops = call_flops * num_models * len(steps)
    quoted = re.search(r"([\d.]+) MFLOP a model call at batch (\d+)", " ".join(workload.get("notes", [])))
    check = ""
    if quoted and int(quoted.group(2)) == batch:
        if f"{call_flops * 1e-6:.2f}" != quoted.group(1):
            print(f"the architecture gives {call_flops * 1e-6:.2f} MFLOP a model call at batch {batch}, "
                  f"reference.json says {quoted.group(1)}", file=sys.stderr)
            sys.exit(1)
        check = " (as reference.json)"
    print(f"FLOPs: {call_flops * 1e-6:.2f} MFLOP a model call at batch {batch}{check}; one run "
          f"{num_models} models x {len(steps)} steps = {run_flops * 1e-9:.2f} GFLOP")

    n = 2048
    a, b = torch.randn(n, n, generator=noise), torch.randn(n, n, generator=noise)
    c = torch.empty(n, n)
    seconds_sgemm = time_it(lambda: torch.mm(a, b, out=c), blocks=3, block_seconds=0.0, warmup=1)
    sgemm_rate = 2.0 * n ** 3 / seconds_sgemm
    seconds_loop = time_it(run_loop, blocks=args.blocks, block_seconds=0.0, warmup=1)
    seconds_stacked = time_it(run_stacked, blocks=args.blocks, block_seconds=0.0, warmup=1)

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, float32")
    print(f"sgemm {n}^3:          {seconds_sgemm * 1e3:8.1f} ms  {sgemm_rate * 1e-9:6.1f} GFLOP/s")
    print(f"floor of the run:     {run_flops / sgemm_rate * 1e3:8.1f} ms  "
          f"({run_flops * 1e-9:.2f} GFLOP at the sgemm rate)")
    for name, seconds in (("loop", seconds_loop), ("stacked bmm", seconds_stacked)):
        print(f"composed {name:12s} {seconds * 1e3:8.1f} ms  {run_flops / seconds * 1e-9:6.1f} GFLOP/s  "
              f"({seconds * sgemm_rate / run_flops:.2f}x the floor)")
    paths = loaded_blas_paths()
    print("BLAS loaded:", ", ".join(paths) or "(none found in /proc/self/maps)",
          f"({info})" if (info := openblas_info(paths)) else "")


if __name__ == "__main__":
    main()
