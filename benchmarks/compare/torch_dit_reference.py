#!/usr/bin/python3
"""The DiT denoiser of include/dse/models/dit_denoiser.hpp in PyTorch: the same three figures as
benchmarks/dit.cpp (forward and noise VJP at the composition batch, one DDPM training step at the
training batch), default size (hidden 128, depth 4, 4 heads, MLP ratio 4, time embedding 64) on the
shapes of shared/bench/reference.json, float32, torch.set_num_threads(2).

    benchmarks/compare/with_openblas.sh /usr/bin/python3 benchmarks/compare/torch_dit_reference.py \
        [path/to/reference.json] [--threads N] [--allow-atlas]

--threads overrides the 2 threads (1 gives a figure that other work on a shared machine disturbs
less: OpenMP's barriers stall whenever one of its threads is descheduled).

The module is python/dse/torch_modules.py's DitDenoiser, the torch twin of the C++ definition and
parameter layout (DiT's adaLN-Zero blocks over the horizon's waypoints as tokens, a fixed
sinusoidal position embedding, c = MLP(emb(t)) + W_o obs, modules registered in the order of the
C++ flat parameter vector), whose parity with dse tests/python/test_torch_dit.py checks. Like the
C++ benchmark it first trains for 20 Adam steps (lr 1e-3, batch 256) on synthetic minimum-jerk
motions. The timing, schedule and BLAS helpers are those of torch_reference.py (the MLP
comparison).
"""

import time

import torch

from torch_reference import (cosine_alpha_bars, read_workload, require_blas, time_denoiser, torch_modules, training_step,
                             workload_parser)


DitDenoiser = torch_modules.DitDenoiser


def minimum_jerk_data(n, horizon, dof, generator):
    """q(s) = q0 + (q1 - q0)(10 s^3 - 15 s^4 + 6 s^5), s = k / (H - 1), ends uniform in [-0.8, 0.8]."""
    q0 = -0.8 + 1.6 * torch.rand(n, 1, dof, generator=generator, dtype=torch.float64)
    q1 = -0.8 + 1.6 * torch.rand(n, 1, dof, generator=generator, dtype=torch.float64)
    s = (torch.arange(horizon, dtype=torch.float64) / (horizon - 1))[None, :, None]
    q = q0 + (q1 - q0) * s ** 3 * (10 - 15 * s + 6 * s ** 2)
    return q.reshape(n, horizon * dof).float(), q0[:, 0, :].float()


def forward_flops(model, rows):
    """2 x the multiply-adds of the matrix products of one forward call (as benchmarks/dit.cpp)."""
    c, h, d = model.hidden, model.horizon, model.dof
    depth, r = len(model.blocks), model.blocks[0].mlp.fc1.out_features
    per_token = 2 * d * c + depth * (4 * c * c + 2 * r * c)
    per_sample = depth * (2 * h * h * c + 6 * c * c) + 2 * c * c
    return 2.0 * rows * (h * per_token + per_sample)


def main():
    args = workload_parser(__doc__).parse_args()
    workload = read_workload(args)
    horizon, dof, obs_dim = workload["horizon"], workload["dof"], workload["obs_dim"]
    sample_batch, train_batch = workload["composition"]["batch"], workload["training"]["batch"]
    torch.set_num_threads(args.threads)
    require_blas(args.allow_atlas)
    torch.manual_seed(1)
    generator = torch.Generator().manual_seed(2024)

    model = DitDenoiser(horizon, dof, obs_dim)
    alpha_bars = cosine_alpha_bars(workload["schedule"]["train_steps"])
    trajectories, observations = minimum_jerk_data(2048, horizon, dof, generator)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    start = time.perf_counter()
    for _ in range(20):
        loss = training_step(model, optimiser, trajectories, observations, alpha_bars, train_batch, generator)
    parameters = sum(p.numel() for p in model.parameters())
    print(f"setup: 20 training steps in {time.perf_counter() - start:.1f} s, last loss {loss:.4f} "
          f"({parameters} parameters)")

    flops = forward_flops(model, sample_batch)
    seconds_forward, seconds_vjp, seconds_step = time_denoiser(
        model, optimiser, trajectories, observations, alpha_bars, sample_batch, train_batch, generator)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, float32")
    print(f"forward   batch {sample_batch:4d}: {seconds_forward * 1e3:9.2f} ms  "
          f"{flops / seconds_forward * 1e-9:6.1f} GFLOP/s ({flops * 1e-6:.1f} MFLOP)")
    print(f"noiseVjp  batch {sample_batch:4d}: {seconds_vjp * 1e3:9.2f} ms")
    print(f"train     batch {train_batch:4d}: {seconds_step * 1e3:9.2f} ms  "
          f"{3 * forward_flops(model, train_batch) / seconds_step * 1e-9:6.1f} GFLOP/s (3 x forward products)")


if __name__ == "__main__":
    main()
