#!/usr/bin/python3
"""The DiT denoiser of include/dse/models/dit_denoiser.hpp in PyTorch: the same three figures as
benchmarks/dit.cpp (forward and noise VJP at the composition batch, one DDPM training step at the
training batch), default size (hidden 128, depth 4, 4 heads, MLP ratio 4, time embedding 64) on the
shapes of shared/bench/reference.json, float32, torch.set_num_threads(2).

    /usr/bin/python3 benchmarks/compare/torch_dit_reference.py [path/to/reference.json] [--threads N]

--threads overrides the 2 threads (1 gives a figure that other work on a shared machine disturbs
less: OpenMP's barriers stall whenever one of its threads is descheduled).

The module mirrors the C++ definition and parameter layout: DiT's adaLN-Zero blocks over the
horizon's waypoints as tokens, a fixed sinusoidal position embedding, c = MLP(emb(t)) + W_o obs,
and modules registered in the order of the C++ flat parameter vector, so that
torch.cat([p.flatten() for p in model.parameters()]) is that vector. Like the C++ benchmark it
first trains for 20 Adam steps (lr 1e-3, batch 256) on synthetic minimum-jerk motions. The timing,
schedule and BLAS helpers are those of torch_reference.py (the MLP comparison).
"""

import json
import math
import pathlib
import sys
import time

import torch

from torch_reference import DEFAULT_WORKLOAD, cosine_alpha_bars, print_blas, time_denoiser, training_step


def sinusoid(positions, size):
    """emb(p) = [sin(p f_k), cos(p f_k)], f_k = exp(-ln(10000) k / (size / 2)): (len, size), sine half first."""
    half = size // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float64) / half)
    angles = positions.to(torch.float64)[:, None] * freqs[None, :]
    return torch.cat([angles.sin(), angles.cos()], dim=1)


def modulate(x, shift, scale):
    return x * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


class Attention(torch.nn.Module):
    def __init__(self, hidden, heads):
        super().__init__()
        self.heads, self.scale = heads, (hidden // heads) ** -0.5
        self.qkv = torch.nn.Linear(hidden, 3 * hidden)
        self.proj = torch.nn.Linear(hidden, hidden)

    def forward(self, x):
        b, n, c = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        attention = ((q @ k.transpose(-2, -1)) * self.scale).softmax(dim=-1)
        return self.proj((attention @ v).transpose(1, 2).reshape(b, n, c))


class Mlp(torch.nn.Module):
    def __init__(self, hidden, width):
        super().__init__()
        self.fc1 = torch.nn.Linear(hidden, width)
        self.fc2 = torch.nn.Linear(width, hidden)

    def forward(self, x):
        return self.fc2(torch.nn.functional.gelu(self.fc1(x), approximate="tanh"))


class DitBlock(torch.nn.Module):
    def __init__(self, hidden, heads, mlp_ratio):
        super().__init__()
        self.norm1 = torch.nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.attn = Attention(hidden, heads)
        self.norm2 = torch.nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.mlp = Mlp(hidden, mlp_ratio * hidden)
        self.adaLN_modulation = torch.nn.Sequential(torch.nn.SiLU(), torch.nn.Linear(hidden, 6 * hidden))

    def forward(self, x, c):
        sh1, sc1, g1, sh2, sc2, g2 = self.adaLN_modulation(c).chunk(6, dim=1)
        x = x + g1.unsqueeze(1) * self.attn(modulate(self.norm1(x), sh1, sc1))
        return x + g2.unsqueeze(1) * self.mlp(modulate(self.norm2(x), sh2, sc2))


class FinalLayer(torch.nn.Module):
    def __init__(self, hidden, dof):
        super().__init__()
        self.norm_final = torch.nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.linear = torch.nn.Linear(hidden, dof)
        self.adaLN_modulation = torch.nn.Sequential(torch.nn.SiLU(), torch.nn.Linear(hidden, 2 * hidden))

    def forward(self, x, c):
        shift, scale = self.adaLN_modulation(c).chunk(2, dim=1)
        return self.linear(modulate(self.norm_final(x), shift, scale))


class DitDenoiser(torch.nn.Module):
    def __init__(self, horizon, dof, obs_dim, hidden=128, depth=4, heads=4, mlp_ratio=4, time_embedding=64):
        super().__init__()
        self.horizon, self.dof, self.time_embedding = horizon, dof, time_embedding
        self.x_embedder = torch.nn.Linear(dof, hidden)
        self.t_embedder = torch.nn.Sequential(torch.nn.Linear(time_embedding, hidden), torch.nn.SiLU(),
                                              torch.nn.Linear(hidden, hidden))
        self.o_embedder = torch.nn.Linear(obs_dim, hidden, bias=False)
        self.blocks = torch.nn.ModuleList(DitBlock(hidden, heads, mlp_ratio) for _ in range(depth))
        self.final_layer = FinalLayer(hidden, dof)
        self.hidden = hidden
        # Kept in float64 and rounded once to the input's type, as the C++ model does.
        self.register_buffer("pos", sinusoid(torch.arange(horizon), hidden), persistent=False)
        self.initialize_weights()

    def initialize_weights(self):
        """DiT's: Xavier-uniform weights, zero biases; embedders N(0, 0.02^2); adaLN and output zero."""
        for m in self.modules():
            if isinstance(m, torch.nn.Linear):
                torch.nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    torch.nn.init.zeros_(m.bias)
        for m in (self.t_embedder[0], self.t_embedder[2], self.o_embedder):
            torch.nn.init.normal_(m.weight, std=0.02)
        for m in [b.adaLN_modulation[1] for b in self.blocks] + [self.final_layer.adaLN_modulation[1],
                                                                  self.final_layer.linear]:
            torch.nn.init.zeros_(m.weight)
            torch.nn.init.zeros_(m.bias)

    def forward(self, a_t, t, obs):  # a_t: (B, horizon * dof), t: (B,) integer steps, obs: (B, obs_dim)
        b = a_t.shape[0]
        x = self.x_embedder(a_t.reshape(b, self.horizon, self.dof)) + self.pos.to(a_t.dtype)
        c = self.t_embedder(sinusoid(t, self.time_embedding).to(a_t.dtype)) + self.o_embedder(obs)
        for block in self.blocks:
            x = block(x, c)
        return self.final_layer(x, c).reshape(b, self.horizon * self.dof)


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
    args = sys.argv[1:]
    threads = 2
    if "--threads" in args:
        at = args.index("--threads")
        threads = int(args[at + 1])
        del args[at:at + 2]
    workload = json.loads(pathlib.Path(args[0] if args else DEFAULT_WORKLOAD).read_text())
    horizon, dof, obs_dim = workload["horizon"], workload["dof"], workload["obs_dim"]
    sample_batch, train_batch = workload["composition"]["batch"], workload["training"]["batch"]
    torch.set_num_threads(threads)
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
    print_blas()


if __name__ == "__main__":
    main()
