#!/usr/bin/python3
"""The paper's weight search in PyTorch + SciPy, against dse's, on the identical objective.

dse_bench_weight_search exports its workload (DSE_BENCH_EXPORT=DIR: 10 trained reference MLPs,
15 demonstrations, 50 observations, the normaliser, the noise tape, the sampling plan, gamma, the
FR3 chain with its 6 control points and the 4 starts of its search). This script rebuilds

    f(w) = MMD^2_u( FK(denormalise(DDPM(sum_i w_i eps_i, tape, obs))), FK(demos) )

with the same networks (torch_reference.MlpDenoiser, float32), the same DDPM sampler (cosine
schedule T = 100, fixed_small, 100 steps, no clipping; dse/diffusion/sampling_plan.hpp), the same
noise, FR3 forward kinematics of the control points in float64 and MMD^2_u with the FK kernel
(horizon-averaged squared distance, rational quadratic kernel, dse/mmd/fk_kernel.hpp). It checks
f at uniform weights against dse's value, then runs scipy.optimize.minimize(method='SLSQP') with
its default finite-difference jacobian, bounds [0, 1] and sum(w) = 1, from each of the 4 starts,
and prints wall time, evaluations, final cost and weights beside dse's search (DIR/cpp_search.npz,
written when BM_WeightSearchExact ran with the export on).

    DSE_BENCH_EXPORT=/tmp/ws build/release/benchmarks/dse_bench_weight_search \\
        --benchmark_filter=BM_WeightSearchExact
    /usr/bin/python3 benchmarks/compare/slsqp_reference.py /tmp/ws [--threads 2] [--maxiter 10]
"""

import argparse
import math
import pathlib
import sys
import time

import numpy as np
import scipy
import scipy.optimize
import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from torch_reference import MlpDenoiser, cosine_alpha_bars, require_blas  # noqa: E402


def ddpm_plan(alpha_bars):
    """Rows (t, alpha_bar, coef_x0, coef_x, sigma) of dse's makeDdpmPlan at every training step
    (leading spacing with n = T: t = T-1 .. 0), fixed_small variance, in dse's order of operations."""
    T = len(alpha_bars)
    rows = []
    for t in range(T - 1, -1, -1):
        ab = alpha_bars[t]
        ab_prev = alpha_bars[t - 1] if t > 0 else 1.0
        alpha_tilde = ab / ab_prev
        beta_tilde = 1.0 - alpha_tilde
        one_minus = 1.0 - ab
        coef_x0 = math.sqrt(ab_prev) * beta_tilde / one_minus
        coef_x = math.sqrt(alpha_tilde) * (1.0 - ab_prev) / one_minus
        sigma = math.sqrt(max((1.0 - ab_prev) / one_minus * beta_tilde, 1e-20)) if t > 0 else 0.0
        rows.append((t, ab, coef_x0, coef_x, sigma))
    return rows


def load_models(npz):
    action_dim, obs_dim, width, depth, time_embedding = (int(v) for v in npz["architecture"])
    models = []
    for flat in npz["parameters"]:
        model = MlpDenoiser(action_dim, obs_dim, width, depth, time_embedding)
        offset = 0
        with torch.no_grad():
            for layer in (m for m in model.net if isinstance(m, torch.nn.Linear)):
                for p in (layer.weight, layer.bias):  # W_l (out x in, row-major) then b_l: dse's order
                    p.copy_(torch.from_numpy(flat[offset:offset + p.numel()].reshape(p.shape)))
                    offset += p.numel()
        if offset != flat.size:
            raise ValueError(f"parameters: {flat.size} values, the architecture takes {offset}")
        models.append(model.eval())
    return models


def axis_rotation(axis, angle):
    """Rotations about a unit axis by angles (batch): Rodrigues' formula, (n, 3, 3)."""
    x, y, z = axis
    k = torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=torch.float64)
    s, c = angle.sin()[:, None, None], angle.cos()[:, None, None]
    return torch.eye(3, dtype=torch.float64) + s * k + (1.0 - c) * (k @ k)


class Fr3ControlPoints:
    """Forward kinematics of the exported chain (dse/kinematics/serial_chain.hpp):
    base_from_frame(i) = base_from_frame(i-1) * joint_origins[i] * Motion_i(q_i), the tip after
    tip_origin, control point m at its offset in frame control_point_frames[m]."""

    def __init__(self, npz):
        self.origins = torch.from_numpy(npz["joint_origins"])
        self.axes = npz["joint_axes"]
        self.types = npz["joint_types"].astype(int)
        self.tip = torch.from_numpy(npz["tip_origin"])
        self.frames = npz["control_point_frames"].astype(int)
        self.offsets = torch.from_numpy(npz["control_point_offsets"])
        if (self.types == 2).any():
            raise ValueError("prismatic joints are outside this script (the FR3 has none)")

    def __call__(self, q):  # q: (n, dof) float64 -> (n, M, 3)
        count = q.shape[0]
        rotation = torch.eye(3, dtype=torch.float64).expand(count, 3, 3)
        position = torch.zeros(count, 3, dtype=torch.float64)
        frames = []
        for i in range(q.shape[1]):
            position = position + rotation @ self.origins[i, :3, 3]
            rotation = rotation @ self.origins[i, :3, :3] @ axis_rotation(self.axes[i], q[:, i])
            frames.append((rotation, position))
        frames.append((rotation @ self.tip[:3, :3], position + rotation @ self.tip[:3, 3]))
        points = [frames[f][1] + frames[f][0] @ self.offsets[m] for m, f in enumerate(self.frames)]
        return torch.stack(points, dim=1)


class ComposedMmdObjective:
    """f(w) of the module docstring; counts its evaluations."""

    def __init__(self, npz):
        self.models = load_models(npz)
        self.obs = torch.from_numpy(npz["observations"])
        self.x_T = torch.from_numpy(npz["initial_noise"])
        self.z = torch.from_numpy(npz["step_noise"])
        self.shift = torch.from_numpy(npz["normalizer_shift"])
        self.scale = torch.from_numpy(npz["normalizer_scale"])
        self.fk = Fr3ControlPoints(npz)
        self.gamma = float(npz["gamma"])
        self.point_weights = torch.from_numpy(npz["control_point_weights"])
        self.point_weights = self.point_weights / self.point_weights.sum()
        self.samples, self.horizon, self.dof = npz["samples_uniform"].shape

        alpha_bars = cosine_alpha_bars(int(npz["num_train_steps"])).tolist()
        self.plan = ddpm_plan(alpha_bars)
        exported = npz["plan"]  # t, alpha_bar, alpha_bar_prev, coef_x0, coef_x, coef_eps, sigma, t_prev
        mine = np.array([[t, ab, c0, cx, s] for t, ab, c0, cx, s in self.plan])
        self.plan_difference = np.abs(mine - exported[:, [0, 1, 3, 4, 6]]).max()
        if exported.shape[0] != len(self.plan) or self.plan_difference > 1e-12 or np.any(exported[:, 5] != 0):
            raise ValueError(f"the exported plan is not DDPM fixed_small at every step (|diff| {self.plan_difference})")
        self.demo_features = self.features(torch.from_numpy(npz["demos"]).reshape(-1, self.horizon * self.dof))
        self.fk_difference = (self.demo_features - torch.from_numpy(npz["demo_features"])).abs().max().item()
        self.demo_term = self.pair_term(self.demo_features, self.demo_features, same=True)
        self.evaluations = 0
        self.last_samples = None

    def features(self, joints):  # (count, H * dof) -> (count, M * H * 3), dse's layout
        points = self.fk(joints.reshape(-1, self.dof)).reshape(joints.shape[0], self.horizon, -1, 3)
        return points.permute(0, 2, 1, 3).reshape(joints.shape[0], -1)

    def pair_term(self, a, b, same):
        """sum_m w_m mean over pairs (i != j when same) of k(d2_m(a_i, b_j)), d2 averaged over H."""
        block = self.horizon * 3
        total = torch.zeros((), dtype=torch.float64)
        for m in range(self.point_weights.numel()):
            x, y = a[:, m * block:(m + 1) * block], b[:, m * block:(m + 1) * block]
            d2 = ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1) / self.horizon
            k = (1.0 + self.gamma / 2.0 * d2) ** -2
            if same:
                total = total + self.point_weights[m] * (k.sum() - k.diagonal().sum()) / (x.shape[0] * (x.shape[0] - 1))
            else:
                total = total + self.point_weights[m] * k.mean()
        return total

    @torch.no_grad()
    def sample(self, w):
        """The composed DDPM chain in float32, as dse's applyDenoisingStep computes it."""
        f32 = lambda v: torch.tensor(v, dtype=torch.float32)  # noqa: E731
        weights = [f32(float(v)) for v in w]
        x = self.x_T.clone()
        for k, (t, ab, c0, cx, sigma) in enumerate(self.plan):
            steps = torch.full((self.samples,), t, dtype=torch.long)
            eps = torch.zeros_like(x)
            for wi, model in zip(weights, self.models):
                if wi != 0:
                    eps += wi * model(x, steps, self.obs)
            x0 = (x - f32(math.sqrt(1.0 - ab)) * eps) * f32(1.0 / math.sqrt(ab))
            x = f32(c0) * x0 + f32(cx) * x + (f32(sigma) * self.z[k] if sigma > 0 else 0.0)
        return x

    def __call__(self, w):
        self.evaluations += 1
        x = self.sample(w)
        joints = x.double().reshape(self.samples, self.horizon, self.dof) * self.scale + self.shift
        self.last_samples = joints
        features = self.features(joints.reshape(self.samples, -1))
        value = (self.pair_term(features, features, same=True) + self.demo_term -
                 2.0 * self.pair_term(features, self.demo_features, same=False))
        return value.item()


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("export", help="the DSE_BENCH_EXPORT directory")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    parser.add_argument("--maxiter", type=int, default=10,
                        help="SLSQP's maxiter (default 10: dse's max_iterations in BM_WeightSearchExact; SciPy's 100)")
    parser.add_argument("--starts", type=int, default=0, help="run only the first N starts (default: all)")
    parser.add_argument("--tolerance", type=float, default=1e-4,
                        help="largest relative difference from dse's f(uniform) accepted (default 1e-4)")
    parser.add_argument("--allow-atlas", action="store_true", help="measure even if torch loaded ATLAS")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    require_blas(args.allow_atlas)  # prints the BLAS; ATLAS (2-4x slower than users' BLAS) is refused
    export = pathlib.Path(args.export)
    npz = dict(np.load(export / "workload.npz"))

    f = ComposedMmdObjective(npz)
    num_weights = len(f.models)
    print(f"torch {torch.__version__}, scipy {scipy.__version__}, {torch.get_num_threads()} threads, float32 models")
    print(f"workload: {num_weights} models, {f.samples} samples, {f.demo_features.shape[0]} demos, "
          f"{len(f.plan)} steps, gamma {f.gamma:g}; plan |diff| {f.plan_difference:.1e}, "
          f"demo FK |diff| {f.fk_difference:.1e} m")

    uniform = np.full(num_weights, 1.0 / num_weights)
    start = time.perf_counter()
    value = f(uniform)
    seconds_per_evaluation = time.perf_counter() - start
    cpp_value = float(npz["value_uniform"])
    relative = abs(value - cpp_value) / abs(cpp_value)
    sample_difference = (f.last_samples - torch.from_numpy(npz["samples_uniform"])).abs().max().item()
    print(f"f(uniform): torch {value:.9g}, dse {cpp_value:.9g}, relative difference {relative:.2e} "
          f"(samples |diff| {sample_difference:.1e} rad); one evaluation {seconds_per_evaluation:.2f} s")
    if not relative <= args.tolerance:
        sys.exit(f"the objectives differ by {relative:.2e} > {args.tolerance:g}: not the same workload")

    starts = npz["starts"][: args.starts or None]
    constraints = [{"type": "eq", "fun": lambda w: np.sum(w) - 1.0}]
    results, total_evaluations, total_start = [], 0, time.perf_counter()
    for s, w0 in enumerate(starts):
        f.evaluations = 0
        start = time.perf_counter()
        result = scipy.optimize.minimize(f, w0, method="SLSQP", bounds=[(0.0, 1.0)] * num_weights,
                                         constraints=constraints, options={"maxiter": args.maxiter})
        seconds = time.perf_counter() - start
        total_evaluations += f.evaluations
        results.append(result)
        print(f"SLSQP start {s}: f {result.fun:.6g} after {result.nit} iterations, "
              f"{f.evaluations} evaluations, {seconds:.1f} s ({result.message})")
    seconds = time.perf_counter() - total_start
    best = min(results, key=lambda r: r.fun)
    np.set_printoptions(precision=4, suppress=True, linewidth=200)
    print(f"SLSQP search: {seconds:.1f} s, {total_evaluations} evaluations, cost {best.fun:.6g}, "
          f"weights {best.x} (sum {best.x.sum():.6f})")

    cpp_path = export / "cpp_search.npz"
    if not cpp_path.exists():
        print(f"({cpp_path} missing: run BM_WeightSearchExact with DSE_BENCH_EXPORT for dse's figures)")
        return
    cpp = np.load(cpp_path)
    if not np.array_equal(cpp["start_initial"][: len(starts)], starts):
        print("warning: dse's search started elsewhere than the exported starts")
    for s, (figures, termination) in enumerate(zip(cpp["start_figures"], cpp["start_termination"])):
        print(f"dse   start {s}: f {figures[1]:.6g} after {int(figures[3])} iterations, "
              f"{int(figures[2])} evaluations ({termination})")
    cpp_seconds, cpp_evaluations, cpp_cost = float(cpp["seconds"]), int(cpp["evaluations"]), float(cpp["cost"])
    print(f"dse search:   {cpp_seconds:.1f} s, {cpp_evaluations} evaluations, cost {cpp_cost:.6g}, "
          f"weights {cpp['weights']}")
    check = f(cpp["weights"])
    print(f"dse's weights in this objective: {check:.6g}")
    if len(starts) == len(cpp["start_initial"]):
        print(f"ratios SLSQP / dse: wall time {seconds / cpp_seconds:.2f}, evaluations "
              f"{total_evaluations / cpp_evaluations:.2f}; cost difference SLSQP - dse {best.fun - cpp_cost:+.3g}")


if __name__ == "__main__":
    main()
