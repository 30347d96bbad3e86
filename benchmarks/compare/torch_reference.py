#!/usr/bin/python3
"""The reference denoiser of shared/bench/reference.json in PyTorch: the same three figures as
benchmarks/mlp.cpp (forward and noise VJP at the composition batch, one DDPM training step at the
training batch), float32, torch.set_num_threads(2) unless --threads says otherwise.

    benchmarks/compare/with_openblas.sh /usr/bin/python3 benchmarks/compare/torch_reference.py \
        [--threads N] [--allow-atlas] [path/to/reference.json]

Like the C++ benchmark it first trains the model for 300 Adam steps (lr 1e-3) on synthetic smooth
trajectories, so that the timings see realistic activations. It prints the BLAS torch was built
with (torch.__config__.show()) and the library it loaded, since that decides the matrix-product
speed, and refuses to measure on ATLAS (what Debian's libblas.so.3 resolves to when Ceres is
installed, 2-4x slower than the BLAS of torch's users) unless --allow-atlas is given: run it
through with_openblas.sh, which puts Debian's OpenMP OpenBLAS in front for this command only.
"""

import argparse
import ctypes
import importlib.util
import json
import math
import os
import pathlib
import sys
import time

import torch

HERE = pathlib.Path(__file__).resolve().parent
DEFAULT_WORKLOAD = HERE.parents[2] / "shared" / "bench" / "reference.json"


def cosine_alpha_bars(steps, max_beta=0.999):
    f = lambda s: math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2
    betas = [min(1 - f((t + 1) / steps) / f(t / steps), max_beta) for t in range(steps)]
    alpha_bars, product = [], 1.0
    for b in betas:
        product *= 1 - b
        alpha_bars.append(product)
    return torch.tensor(alpha_bars, dtype=torch.float64)


def load_torch_modules():
    """python/dse/torch_modules.py (the torch twins of dse's networks), loaded from its file: it
    needs only torch and numpy, so the benchmarks run without the dse package built or installed."""
    path = HERE.parents[1] / "python" / "dse" / "torch_modules.py"
    spec = importlib.util.spec_from_file_location("dse_torch_modules", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # before running it, as its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


torch_modules = load_torch_modules()
MlpDenoiser = torch_modules.MlpDenoiser


def synthetic_data(n, horizon, dof, generator):
    """Smooth joint motions c + a sin(2 pi f k / (H - 1) + phi); the observation is waypoint 0."""
    u = lambda lo, hi: lo + (hi - lo) * torch.rand(n, 1, dof, generator=generator, dtype=torch.float64)
    c, a, f, phi = u(-0.8, 0.8), u(0.05, 0.4), u(0.25, 1.0), u(0.0, 2 * math.pi)
    k = torch.arange(horizon, dtype=torch.float64)[None, :, None]
    q = c + a * torch.sin(2 * math.pi * f * k / (horizon - 1) + phi)  # (n, horizon, dof)
    return q.reshape(n, horizon * dof).float(), q[:, 0, :].float()


def training_step(model, optimiser, trajectories, observations, alpha_bars, batch, generator):
    idx = torch.randint(0, trajectories.shape[0], (batch,), generator=generator)
    t = torch.randint(0, alpha_bars.shape[0], (batch,), generator=generator)
    a0, obs = trajectories[idx], observations[idx]
    eps = torch.randn(a0.shape, generator=generator)
    ab = alpha_bars[t].float()[:, None]
    a_t = ab.sqrt() * a0 + (1 - ab).sqrt() * eps
    loss = torch.nn.functional.mse_loss(model(a_t, t, obs), eps)
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    optimiser.step()
    return loss.item()


def time_it(fn, blocks=5, block_seconds=0.5, warmup=10):
    """Seconds per call: the median over several timed blocks, robust to other work on a shared
    machine (like the C++ benchmark's median over --benchmark_repetitions=5)."""
    for _ in range(warmup):
        fn()
    per_call = []
    for _ in range(blocks):
        runs, start = 0, time.perf_counter()
        while True:
            fn()
            runs += 1
            elapsed = time.perf_counter() - start
            if elapsed >= block_seconds and runs >= 3:
                break
        per_call.append(elapsed / runs)
    return sorted(per_call)[len(per_call) // 2]


def loaded_blas_paths():
    """Full paths of the BLAS-like libraries mapped into this process (/proc/self/maps)."""
    try:
        with open("/proc/self/maps") as maps:
            libs = {line.split()[-1] for line in maps if ".so" in line}
        return sorted(p for p in libs if any(s in os.path.basename(p) for s in ("blas", "atlas", "mkl")))
    except OSError:
        return []


def loaded_blas():
    return [os.path.basename(p) for p in loaded_blas_paths()]


def openblas_info(paths):
    """OpenBLAS's configuration line (with the kernels it chose) and threading, when one is loaded.
    An OpenMP build takes omp_get_max_threads() at each call, i.e. torch.set_num_threads (torch and
    Debian's libopenblas0-openmp share libgomp); its own thread setting is reported otherwise."""
    for path in paths:
        if "openblas" in os.path.basename(path):
            try:
                lib = ctypes.CDLL(path)  # the library already mapped: the same handle
                lib.openblas_get_config.restype = ctypes.c_char_p
                config = lib.openblas_get_config().decode().strip()
                if "USE_OPENMP" in config:
                    return f"{config}; OpenMP build: threads follow torch.set_num_threads"
                return f"{config}; {lib.openblas_get_num_threads()} threads"
            except (OSError, AttributeError):
                return None
    return None


def time_denoiser(model, optimiser, trajectories, observations, alpha_bars, sample_batch, train_batch, generator):
    """Seconds of one forward, one VJP in a_t (batch sample_batch, t = 50) and one training step
    (batch train_batch) of `model`: the three figures both comparisons quote."""
    t_step = torch.full((sample_batch,), 50, dtype=torch.long)
    ab = alpha_bars[50].item()
    a_t = (math.sqrt(ab) * trajectories[:sample_batch] +
           math.sqrt(1 - ab) * torch.randn(sample_batch, trajectories.shape[1], generator=generator)).contiguous()
    obs = observations[:sample_batch].contiguous()
    cotangent = a_t.flip(0).contiguous()

    def forward():
        with torch.no_grad():
            return model(a_t, t_step, obs)

    def vjp():
        x = a_t.detach().requires_grad_(True)
        (grad,) = torch.autograd.grad(model(x, t_step, obs), x, cotangent)
        return grad

    def step():
        return training_step(model, optimiser, trajectories, observations, alpha_bars, train_batch, generator)

    return time_it(forward), time_it(vjp), time_it(step, warmup=3)


def print_blas():
    paths = loaded_blas_paths()
    print("BLAS loaded:", ", ".join(paths) or "(none found in /proc/self/maps)")
    if info := openblas_info(paths):
        print("OpenBLAS:", info)
    blas = [line.strip() for line in torch.__config__.show().splitlines() if "BLAS" in line or "LAPACK" in line]
    print("torch build:", " | ".join(blas))


def require_blas(allow_atlas):
    """Prints the BLAS torch loaded and exits with status 2 if it is ATLAS and allow_atlas is not
    set. A first matrix product runs before /proc/self/maps is read, so that a lazily loaded BLAS
    is mapped. Returns the loaded libraries' paths."""
    a = torch.ones(64, 64)
    torch.mm(a, a)
    print_blas()
    paths = loaded_blas_paths()
    atlas = [p for p in paths if "atlas" in os.path.basename(p) or "/atlas/" in p]
    if atlas and not allow_atlas:
        print(f"{sys.argv[0]}: torch loaded ATLAS ({', '.join(atlas)}), 2-4x slower than the OpenBLAS or MKL of "
              "torch's users; run this through benchmarks/compare/with_openblas.sh, or pass --allow-atlas to "
              "measure on ATLAS anyway", file=sys.stderr)
        sys.exit(2)
    return paths


def workload_parser(doc):
    """The command line the comparison scripts share: the workload file, --threads, --allow-atlas."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("workload", nargs="?", default=str(DEFAULT_WORKLOAD), help="reference.json")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    parser.add_argument("--allow-atlas", action="store_true", help="measure even if torch loaded ATLAS")
    return parser


def read_workload(args):
    return json.loads(pathlib.Path(args.workload).read_text())


def main():
    args = workload_parser(__doc__).parse_args()
    workload = read_workload(args)
    den = workload["denoiser"]
    horizon, dof, obs_dim = workload["horizon"], workload["dof"], workload["obs_dim"]
    sample_batch, train_batch = workload["composition"]["batch"], workload["training"]["batch"]
    torch.set_num_threads(args.threads)
    require_blas(args.allow_atlas)
    torch.manual_seed(1)
    generator = torch.Generator().manual_seed(2024)

    action_dim = horizon * dof
    model = MlpDenoiser(action_dim, obs_dim, den["width"], den["depth"], den["time_embedding"])
    alpha_bars = cosine_alpha_bars(workload["schedule"]["train_steps"])
    trajectories, observations = synthetic_data(4096, horizon, dof, generator)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    start = time.perf_counter()
    for _ in range(300):
        loss = training_step(model, optimiser, trajectories, observations, alpha_bars, train_batch, generator)
    print(f"setup: 300 training steps in {time.perf_counter() - start:.1f} s, last loss {loss:.4f}")

    layer_macs = [m.in_features * m.out_features for m in model.net if isinstance(m, torch.nn.Linear)]
    flops = 2.0 * sample_batch * sum(layer_macs)
    # forward, weight gradients of every layer, input gradients of all but the first
    train_flops = 2.0 * train_batch * (2 * sum(layer_macs) + sum(layer_macs[1:]))
    seconds_forward, seconds_vjp, seconds_step = time_denoiser(
        model, optimiser, trajectories, observations, alpha_bars, sample_batch, train_batch, generator)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, float32")
    print(f"forward   batch {sample_batch:4d}: {seconds_forward * 1e6:9.1f} us  "
          f"{flops / seconds_forward * 1e-9:6.1f} GFLOP/s ({flops * 1e-6:.2f} MFLOP)")
    print(f"noiseVjp  batch {sample_batch:4d}: {seconds_vjp * 1e6:9.1f} us")
    print(f"train     batch {train_batch:4d}: {seconds_step * 1e6:9.1f} us  "
          f"{train_flops / seconds_step * 1e-9:6.1f} GFLOP/s ({train_flops * 1e-6:.1f} MFLOP)")


if __name__ == "__main__":
    main()
