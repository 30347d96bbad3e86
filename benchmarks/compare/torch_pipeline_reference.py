#!/usr/bin/python3
"""PyTorch's side of the few-shot pipeline's own shapes (the defaults of dse/pipeline/policy_training.hpp
and few_shot_experiment.hpp; dse's side is benchmarks/pipeline.cpp), float32 unless said, written the
way a good PyTorch user would write them:

  composed  one DDIM-10 run (trailing steps, eta 0, x0 clipped to +-4; dse::makeDdimPlan) of the
            composed objective, eps = sum_i w_i eps_i over 11 members with equal weights, batch 50,
            from a pre-drawn x_T; the members are the pipeline's MLP (x = [a_t (84 = 12 DCT
            coefficients x 7 joints), emb(t) (64), obs (7)] = 155 -> 512 -> 512 -> 84, SiLU);
  replan    the same at batch 1 with 10 and with 11 members;
  train     one DdpmTrainer step of one member at batch 256: t ~ U[0, T), eps ~ N(0, I),
            MSE(eps_hat, eps), backward, global grad-norm clip 1.0, Adam at the warm-up (5 % of
            6000 steps) + cosine (3e-3 -> 3e-4) rate, EMA 0.999 of the parameters;
  mmd       MMD^2_u-FK and its gradient in the joint trajectories, 50 samples against 15 fixed
            demos of (32 waypoints, 7 joints), FR3 control points (origins of fr3_link3, 4, 5, 7
            and the flange), rational quadratic kernel (gamma 500), float64 and float32.

    benchmarks/compare/with_openblas.sh /usr/bin/python3 benchmarks/compare/torch_pipeline_reference.py \\
        [--figures composed,replan,train,mmd] [--threads 1,2] [--quick] [--repeats N] [--warmup N]
        [--setup-steps N] [--no-flush-denormal] [--dse-python DIR] [--allow-atlas] [path/to/reference.json]

Sampling runs under torch.inference_mode() in these formulations:
  loop_modules             a Python loop over the members' nn.Modules (the naive reference);
  stacked_baddbmm          the members' weights stacked (M, in, out), each layer one torch.baddbmm
                           over all members, the weighted sum one matrix product (1 x M)(M x B*84);
  stacked_split            as stacked, layer 1 split by input block: its obs part computed once per
                           run (obs is fixed), its time part once per step (one row per member);
  stacked_split_wide       as stacked_split, layer 1's a_t part one (B x 84)(84 x M*512) product,
                           since every member sees the same a_t;
  *_jit                    the per-step network of stacked_baddbmm / stacked_split, torch.jit.script
                           + torch.jit.freeze.
All must agree with loop_modules within 1e-3 (the maximum difference is printed; exit 1 otherwise).
The members are one member trained for --setup-steps steps of the `train` step itself (untimed, so
that activations are realistic: reference.json's first note) and 10 copies of it perturbed by 2 %
of each tensor's spread, on 4096 synthetic rows: smooth joint motions (torch_reference.synthetic_data)
as 12 orthonormal DCT-II coefficients per joint, standardised per coefficient (scale floor 0.05, as
dse's pipeline), the observation their first waypoint.

The MMD figure evaluates FK of all 50 x 32 configurations at once (7 joint rotations as batched
3 x 3 products), then d2 per control point in three ways (explicit pairwise differences over the
i < j pairs, |a|^2 + |b|^2 - 2 a.b by torch.bmm on centred features as dse does, torch.cdist),
the kernel, the U-statistic (the demo-demo term precomputed) and .backward() for the gradient.
When the dse module imports (--dse-python, default build/release/python) it checks torch against
dse: the plan (dse.sampling_plan), one member's noise (Policy.predict_noise), the composed samples
(ComposedPolicy.sample on dse's NoiseTape), the FK features and MMD-FK value and gradient
(dse.MmdFk, float64: relative differences of 1e-10 or less expected).

Timing: median, min and max over single calls (time.perf_counter) after warm-up, at each thread
count of --threads (torch.set_num_threads; the OpenMP OpenBLAS follows it). FLOPs are the matrix
products each formulation executes (2 x rows x in x out per product as run; the weighted sum's
small product is left out); training counts the forward, every layer's weight gradient and the
input gradients of layers 2..3 (autograd skips layer 1's, whose input needs no gradient).

Human-readable lines go to stderr; stdout has one JSON object per line: first {"figure":
"environment"} (torch, the BLAS loaded and OpenBLAS's core, the CPU, the thread counts), then one
per (figure, formulation, threads, dtype) with "fastest" marking the figure's best formulation at
that thread count (train: Adam's default for-loop or foreach=True), and the checks as
{"figure": "composed_dse_check"} and {"figure": "mmd_check"}. Every record carries the 1-minute
load average: on a 2-core machine other work stalls OpenMP's barriers, and 2-thread figures taken
beside a build are meaningless. Like the other comparisons it refuses ATLAS unless --allow-atlas is
given; run it through with_openblas.sh.
"""

import argparse
import contextlib
import copy
import ctypes
import json
import math
import os
import pathlib
import re
import sys
import time
import xml.etree.ElementTree as ElementTree

import numpy as np
import torch

from single_call_timing import median_range
from torch_reference import (
    DEFAULT_WORKLOAD,
    MlpDenoiser,
    cosine_alpha_bars,
    openblas_info,
    require_blas,
    synthetic_data,
)

REPO = pathlib.Path(__file__).resolve().parents[2]
DEFAULT_DSE_PYTHON = REPO / "build" / "release" / "python"
FR3_URDF = REPO / "data" / "robots" / "fr3.urdf"

# The pipeline's shapes (reference.json "pipeline"; dse/pipeline/policy_training.hpp).
HORIZON, DOF, COEFFICIENTS = 32, 7, 12
ACTION_DIM, OBS_DIM = COEFFICIENTS * DOF, DOF
WIDTH, DEPTH, TIME_EMBEDDING = 512, 2, 64
TRAIN_STEPS_T, INFERENCE_STEPS, CLIP = 100, 10, 4.0
COMPOSED_MEMBERS, COMPOSED_BATCH = 11, 50
REPLAN_MEMBERS, REPLAN_BATCH = (10, 11), 1
TRAIN_BATCH, TOTAL_STEPS, PEAK_LR, MIN_LR, WARMUP_FRACTION = 256, 6000, 3e-3, 3e-4, 0.05
CLIP_NORM, EMA_DECAY = 1.0, 0.999
MMD_SAMPLES, MMD_DEMOS, GAMMA = 50, 15, 500.0
# reference.json mmd_fk: the moving link origins and the flange (weights 1, normalised to 1/5).
CONTROL_LINKS = ("fr3_link3", "fr3_link4", "fr3_link5", "fr3_link7", "fr3_link8")
FIGURES = ("composed", "replan", "train", "mmd")
AGREEMENT = 1e-3


def log(*parts):
    print(*parts, file=sys.stderr, flush=True)


# ---- schedule, plan, data ------------------------------------------------------------------------

def ddim_plan(alpha_bars, n, clip):
    """dse::makeDdimPlan, eta 0, trailing spacing t_k = round_half_even(T - k T / n) - 1: rows
    (t, alpha_bar, coef_x0 = sqrt(abar'), coef_eps = sqrt(1 - abar')), abar' = 1 after the last.
    The update (dse::applyDenoisingStep): x0 = clamp((x - sqrt(1 - abar) eps) / sqrt(abar), +-clip),
    x_prev = coef_x0 x0 + coef_eps eps (coef_x = 0, sigma = 0)."""
    T = len(alpha_bars)
    ts = [round(T - k * (T / n)) - 1 for k in range(n)]  # Python's round is half to even, as dse's
    rows = []
    for k, t in enumerate(ts):
        ab = float(alpha_bars[t])
        ab_prev = float(alpha_bars[ts[k + 1]]) if k + 1 < n else 1.0
        rows.append({"t": t, "alpha_bar": ab, "coef_x0": math.sqrt(ab_prev),
                     "coef_eps": math.sqrt(max(0.0, 1.0 - ab_prev)),
                     "sqrt_one_minus_ab": math.sqrt(1.0 - ab), "inv_sqrt_ab": 1.0 / math.sqrt(ab)})
    return rows


def dct_synthesis(horizon, k):
    """The orthonormal DCT-II's first k functions, (horizon, k): dse/data/temporal_basis.hpp."""
    h = torch.arange(horizon, dtype=torch.float64)[:, None] + 0.5
    j = torch.arange(k, dtype=torch.float64)[None, :]
    phi = torch.cos(math.pi * h * j / horizon) * math.sqrt(2.0 / horizon)
    phi[:, 0] = math.sqrt(1.0 / horizon)
    return phi


def pipeline_data(n, generator):
    """n rows of model-space actions (12 DCT coefficients per joint, coefficient-major, standardised
    per coefficient with a 0.05 floor) and observations (the first waypoint), float32."""
    q, obs = synthetic_data(n, HORIZON, DOF, generator)
    q = q.double().reshape(n, HORIZON, DOF)
    coefficients = torch.einsum("hk,nhd->nkd", dct_synthesis(HORIZON, COEFFICIENTS), q).reshape(n, ACTION_DIM)
    coefficients = (coefficients - coefficients.mean(0)) / coefficients.std(0).clamp_min(0.05)
    return coefficients.float().contiguous(), obs.contiguous()


def warmup_cosine_lr(step):
    """dse::WarmupCosineSchedule(peak 3e-3, warm-up 5 % of 6000, 6000 steps, floor 3e-4) at `step`."""
    warmup = int(WARMUP_FRACTION * TOTAL_STEPS)
    if step < warmup:
        return PEAK_LR * (step + 1) / warmup
    if step >= TOTAL_STEPS:
        return MIN_LR
    progress = (step - warmup) / (TOTAL_STEPS - warmup)
    return MIN_LR + (PEAK_LR - MIN_LR) * 0.5 * (1.0 + math.cos(math.pi * progress))


def linear_macs(model):
    return [m.in_features * m.out_features for m in model.net if isinstance(m, torch.nn.Linear)]


# ---- training ------------------------------------------------------------------------------------

class PipelineTrainer:
    """One member's DdpmTrainer step as the pipeline configures it (dse/training/ddpm_trainer.hpp)."""

    def __init__(self, model, actions, observations, alpha_bars, foreach, generator, first_step=0, autocast=False):
        self.model, self.actions, self.observations, self.generator = model, actions, observations, generator
        self.autocast = autocast  # CPU autocast: the products in bfloat16, the master weights and Adam in float32
        self.params = list(model.parameters())
        self.optimiser = torch.optim.Adam(self.params, lr=PEAK_LR, betas=(0.9, 0.999), eps=1e-8, foreach=foreach)
        self.ema = [p.detach().clone() for p in self.params]
        self.sqrt_ab = alpha_bars.sqrt().float()
        self.sqrt_one_minus_ab = (1.0 - alpha_bars).sqrt().float()
        self.steps = first_step  # the learning rate's step
        self.ema_updates = 0

    def step(self):
        rows, T = self.actions.shape[0], self.sqrt_ab.shape[0]
        idx = torch.randint(0, rows, (TRAIN_BATCH,), generator=self.generator)
        t = torch.randint(0, T, (TRAIN_BATCH,), generator=self.generator)
        eps = torch.randn(TRAIN_BATCH, ACTION_DIM, generator=self.generator)
        a0, obs = self.actions[idx], self.observations[idx]
        a_t = torch.addcmul(self.sqrt_ab[t, None] * a0, self.sqrt_one_minus_ab[t, None], eps)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.autocast):
            predicted = self.model(a_t, t, obs)
        loss = torch.nn.functional.mse_loss(predicted.float(), eps)
        self.optimiser.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, CLIP_NORM)
        lr = warmup_cosine_lr(self.steps)
        for group in self.optimiser.param_groups:
            group["lr"] = lr
        self.optimiser.step()
        with torch.no_grad():  # dse::ParameterEma with warm-up: d_n = min(decay, (1 + n) / (10 + n))
            d = min(EMA_DECAY, (1.0 + self.ema_updates) / (10.0 + self.ema_updates))
            torch._foreach_mul_(self.ema, d)
            torch._foreach_add_(self.ema, self.params, alpha=1.0 - d)
        self.steps += 1
        self.ema_updates += 1
        return loss.detach()


def train_flops(model, batch):
    """Forward + weight gradients of every layer + input gradients of layers 2..L."""
    macs = linear_macs(model)
    return 2.0 * batch * (2 * sum(macs) + sum(macs[1:]))


# ---- composed sampling ---------------------------------------------------------------------------

class Stacked:
    """The members' Linear layers stacked over the members: W_l (M, in, out), b_l (M, 1, out); layer 1
    also split by input block [a_t | emb | obs] and its a_t block concatenated over members (84, M*512)."""

    def __init__(self, models, member_weights):
        layers = [[m for m in model.net if isinstance(m, torch.nn.Linear)] for model in models]
        self.members = len(models)
        count = range(len(layers[0]))
        self.w = [torch.stack([ls[k].weight.detach().t() for ls in layers]).contiguous() for k in count]
        self.b = [torch.stack([ls[k].bias.detach()[None, :] for ls in layers]).contiguous() for k in count]
        a, e = ACTION_DIM, ACTION_DIM + TIME_EMBEDDING
        self.w0_action = self.w[0][:, :a].contiguous()
        self.w0_time = self.w[0][:, a:e].contiguous()
        self.w0_obs = self.w[0][:, e:].contiguous()
        self.w0_action_wide = self.w0_action.permute(1, 0, 2).reshape(a, -1).contiguous()  # (84, M*512)
        self.mix = torch.tensor(member_weights, dtype=torch.float32)[None, :]  # (1, M)


def hidden_and_output(h, w, b):
    """Layers 2..L on (M, B, width) pre-activations of layer 1."""
    torch.nn.functional.silu(h, inplace=True)
    last = len(w) - 1
    for k in range(1, len(w)):
        h = torch.baddbmm(b[k], h, w[k])
        if k < last:
            torch.nn.functional.silu(h, inplace=True)
    return h


class StackedNet(torch.nn.Module):
    """stacked_baddbmm's per-step network as a module, for torch.jit.script: x_in (B, 155) -> eps."""

    def __init__(self, s: Stacked):
        super().__init__()
        self.members = s.members
        for k in range(3):
            self.register_buffer(f"w{k}", s.w[k])
            self.register_buffer(f"b{k}", s.b[k])
        self.register_buffer("mix", s.mix)

    def forward(self, x_in):
        rows = x_in.shape[0]
        h = torch.nn.functional.silu(torch.baddbmm(self.b0, x_in.expand(self.members, -1, -1), self.w0))
        h = torch.nn.functional.silu(torch.baddbmm(self.b1, h, self.w1))
        out = torch.baddbmm(self.b2, h, self.w2)
        return torch.mm(self.mix, out.reshape(self.members, -1)).reshape(rows, -1)


class SplitNet(torch.nn.Module):
    """stacked_split's per-step network: (a_t (B, 84), emb (1, 64), obs part (M, B, 512)) -> eps."""

    def __init__(self, s: Stacked):
        super().__init__()
        self.members = s.members
        self.register_buffer("w0a", s.w0_action)
        self.register_buffer("w0t", s.w0_time)
        for k in (1, 2):
            self.register_buffer(f"w{k}", s.w[k])
            self.register_buffer(f"b{k}", s.b[k])
        self.register_buffer("mix", s.mix)

    def forward(self, x, emb, obs_part):
        rows = x.shape[0]
        pre = obs_part + torch.bmm(emb.expand(self.members, -1, -1), self.w0t)
        h = torch.nn.functional.silu(torch.baddbmm(pre, x.expand(self.members, -1, -1), self.w0a))
        h = torch.nn.functional.silu(torch.baddbmm(self.b1, h, self.w1))
        out = torch.baddbmm(self.b2, h, self.w2)
        return torch.mm(self.mix, out.reshape(self.members, -1)).reshape(rows, -1)


def ddim_run(plan, x_T, composed_eps):
    """One DDIM run from x_T; composed_eps(x, k) is the composed noise at step k. x_T is not changed."""
    x = x_T
    for k, step in enumerate(plan):
        eps = composed_eps(x, k)
        x0 = torch.add(x, eps, alpha=-step["sqrt_one_minus_ab"]).mul_(step["inv_sqrt_ab"]).clamp_(-CLIP, CLIP)
        x = x0.mul_(step["coef_x0"]).add_(eps, alpha=step["coef_eps"])
    return x


def sampling_formulations(models, plan, obs, embeddings):
    """name -> (run(x_T) -> samples, executed FLOPs of one run) for len(models) members, obs (B, 7)."""
    members, rows, steps = len(models), obs.shape[0], len(plan)
    weights = [1.0 / members] * members
    s = Stacked(models, weights)
    t_rows = [torch.full((rows,), step["t"], dtype=torch.long) for step in plan]
    emb_rows = [e.expand(rows, -1) for e in embeddings]  # (B, 64) views of the step's (1, 64)
    macs = linear_macs(models[0])
    hidden_macs = sum(macs[1:])
    a, e, o = ACTION_DIM, TIME_EMBEDDING, OBS_DIM
    full = 2.0 * rows * sum(macs) * members * steps
    split = (2.0 * rows * o * WIDTH * members  # obs part, once per run
             + steps * members * (2.0 * e * WIDTH + 2.0 * rows * (a * WIDTH + hidden_macs)))

    def loop_eps(x, k):
        eps = models[0](x, t_rows[k], obs).mul_(weights[0])
        for w, model in zip(weights[1:], models[1:]):
            eps.add_(model(x, t_rows[k], obs), alpha=w)
        return eps

    def stacked_eps(x, k):
        x_in = torch.cat([x, emb_rows[k], obs], dim=1).expand(members, -1, -1)
        out = hidden_and_output(torch.baddbmm(s.b[0], x_in, s.w[0]), s.w, s.b)
        return torch.mm(s.mix, out.reshape(members, -1)).reshape(rows, -1)

    def obs_part():
        return torch.baddbmm(s.b[0], obs.expand(members, -1, -1), s.w0_obs)  # (M, B, 512)

    def run_split(x_T):
        base = obs_part()

        def eps(x, k):
            pre = base + torch.bmm(embeddings[k].expand(members, -1, -1), s.w0_time)
            out = hidden_and_output(torch.baddbmm(pre, x.expand(members, -1, -1), s.w0_action), s.w, s.b)
            return torch.mm(s.mix, out.reshape(members, -1)).reshape(rows, -1)
        return ddim_run(plan, x_T, eps)

    def run_split_wide(x_T):
        base = obs_part()

        def eps(x, k):
            pre = base + torch.bmm(embeddings[k].expand(members, -1, -1), s.w0_time)
            wide = torch.mm(x, s.w0_action_wide).reshape(rows, members, WIDTH).transpose(0, 1)
            out = hidden_and_output(pre.add_(wide), s.w, s.b)
            return torch.mm(s.mix, out.reshape(members, -1)).reshape(rows, -1)
        return ddim_run(plan, x_T, eps)

    stacked_jit = torch.jit.freeze(torch.jit.script(StackedNet(s).eval()))
    split_jit = torch.jit.freeze(torch.jit.script(SplitNet(s).eval()))

    def run_stacked_jit(x_T):
        return ddim_run(plan, x_T, lambda x, k: stacked_jit(torch.cat([x, emb_rows[k], obs], dim=1)))

    def run_split_jit(x_T):
        base = obs_part()
        return ddim_run(plan, x_T, lambda x, k: split_jit(x, embeddings[k], base))

    return {
        "loop_modules": (lambda x_T: ddim_run(plan, x_T, loop_eps), full),
        "stacked_baddbmm": (lambda x_T: ddim_run(plan, x_T, stacked_eps), full),
        "stacked_split": (run_split, split),
        "stacked_split_wide": (run_split_wide, split),
        "stacked_baddbmm_jit": (run_stacked_jit, full),
        "stacked_split_jit": (run_split_jit, split),
    }


def bfloat16_formulations(models, plan, obs, embeddings):
    """stacked_split and stacked_split_wide with the weights stored in bfloat16 (converted once, as a
    bf16 deployment would) and the products taken in bf16, the DDIM update in float32: torch's
    counterpart of dse's half-precision weights. name -> (run(x_T) -> samples, executed FLOPs)."""
    bf16 = torch.bfloat16
    members, rows = len(models), obs.shape[0]
    s = Stacked(models, [1.0 / members] * members)
    w = [t.to(bf16) for t in s.w]
    b = [t.to(bf16) for t in s.b]
    w0_action, w0_time, w0_obs = s.w0_action.to(bf16), s.w0_time.to(bf16), s.w0_obs.to(bf16)
    w0_action_wide, mix = s.w0_action_wide.to(bf16), s.mix.to(bf16)
    emb = [e.to(bf16) for e in embeddings]
    obs16 = obs.to(bf16)
    macs = linear_macs(models[0])
    a, e, o = ACTION_DIM, TIME_EMBEDDING, OBS_DIM
    split = (2.0 * rows * o * WIDTH * members
             + len(plan) * members * (2.0 * e * WIDTH + 2.0 * rows * (a * WIDTH + sum(macs[1:]))))

    def obs_part():
        return torch.baddbmm(b[0], obs16.expand(members, -1, -1), w0_obs)

    def run_split(x_T):
        base = obs_part()

        def eps(x, k):
            pre = base + torch.bmm(emb[k].expand(members, -1, -1), w0_time)
            out = hidden_and_output(torch.baddbmm(pre, x.to(bf16).expand(members, -1, -1), w0_action), w, b)
            return torch.mm(mix, out.reshape(members, -1)).reshape(rows, -1).float()
        return ddim_run(plan, x_T, eps)

    def run_split_wide(x_T):
        base = obs_part()

        def eps(x, k):
            pre = base + torch.bmm(emb[k].expand(members, -1, -1), w0_time)
            wide = torch.mm(x.to(bf16), w0_action_wide).reshape(rows, members, WIDTH).transpose(0, 1)
            out = hidden_and_output(pre.add_(wide), w, b)
            return torch.mm(mix, out.reshape(members, -1)).reshape(rows, -1).float()
        return ddim_run(plan, x_T, eps)

    return {"stacked_split_bf16": (run_split, split), "stacked_split_wide_bf16": (run_split_wide, split)}


# ---- FR3 forward kinematics and MMD-FK ------------------------------------------------------------

def rpy_matrix(rpy):
    """URDF origin rpy: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def urdf_chain(path, base="fr3_link0", tip="fr3_link8"):
    """The serial chain base -> tip of a URDF in dse's form (dse/kinematics/serial_chain.hpp, as
    weight_search.cpp exports it): joint_origins (n, 4, 4), joint_axes (n, 3), tip_origin (4, 4),
    fixed joints folded into the next origin or the tip; and link name -> frame index (i: the child
    of movable joint i, n: the tip)."""
    joints = {}
    for j in ElementTree.parse(path).getroot().iter("joint"):
        origin = j.find("origin")
        pose = np.eye(4)
        if origin is not None:
            pose[:3, :3] = rpy_matrix([float(v) for v in origin.get("rpy", "0 0 0").split()])
            pose[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
        axis = j.find("axis")
        joints[j.find("child").get("link")] = (j.find("parent").get("link"), j.get("type"), pose,
                                               np.array([float(v) for v in (axis.get("xyz") if axis is not None
                                                                            else "1 0 0").split()]))
    path_links, link = [], tip
    while link != base:
        path_links.append(link)
        link = joints[link][0]
    origins, axes, frames, pending = [], [], {}, np.eye(4)
    for link in reversed(path_links):
        _, kind, pose, axis = joints[link]
        if kind == "fixed":
            pending = pending @ pose
            continue
        if kind not in ("revolute", "continuous"):
            raise ValueError(f"{path}: joint type {kind} is outside this script (the FR3 has none)")
        origins.append(pending @ pose)
        axes.append(axis / np.linalg.norm(axis))
        pending = np.eye(4)
        frames[link] = len(origins) - 1
    frames[tip] = len(origins)
    return {"joint_origins": np.stack(origins), "joint_axes": np.stack(axes), "joint_types": np.zeros(len(axes)),
            "tip_origin": pending}, frames


class ControlPointFk:
    """Control-point positions of a chain for a batch of configurations in any dtype. Joint i's
    rotation is R0_i Rot(axis_i, q) = R0_i + sin q (R0_i K_i) + (1 - cos q) (R0_i K_i^2) (Rodrigues,
    K_i the axis' cross-product matrix) with the three constant matrices precomputed, so each joint
    costs one batched 3 x 3 product."""

    def __init__(self, chain, frames, offsets, dtype):
        origins, axes = chain["joint_origins"], chain["joint_axes"]
        r0, a, b = [], [], []
        for origin, (x, y, z) in zip(origins, axes):
            k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
            r0.append(origin[:3, :3])
            a.append(origin[:3, :3] @ k)
            b.append(origin[:3, :3] @ k @ k)
        as_tensor = lambda v: torch.tensor(np.asarray(v), dtype=dtype)  # noqa: E731
        self.r0, self.a, self.b = as_tensor(r0), as_tensor(a), as_tensor(b)  # (n, 3, 3)
        self.p = as_tensor(origins[:, :3, 3])  # (n, 3)
        self.tip_p = as_tensor(chain["tip_origin"][:3, 3])
        self.frames = list(frames)
        self.offsets = as_tensor(offsets)  # (M, 3)
        self.has_offsets = bool(np.any(np.asarray(offsets) != 0))
        self.tip_r = as_tensor(chain["tip_origin"][:3, :3])

    def __call__(self, q):  # (N, n) -> (N, M, 3)
        # unbind, not local[:, i]: each slice's backward would allocate and scatter into a whole
        # (N, n, 3, 3) gradient, 3x the time of the rest of FK.
        local = (self.r0 + q.sin()[..., None, None] * self.a + (1.0 - q.cos())[..., None, None] * self.b).unbind(1)
        rotation, position = local[0], self.p[0].expand(q.shape[0], 3)
        rotations, positions = [rotation], [position]
        for i in range(1, q.shape[1]):
            position = position + rotation @ self.p[i]
            rotation = rotation @ local[i]
            rotations.append(rotation)
            positions.append(position)
        positions.append(position + rotation @ self.tip_p)
        points = [positions[f] for f in self.frames]
        if self.has_offsets:  # the tip's rotation only matters for a point at an offset
            rotations.append(rotation @ self.tip_r)
            points = [p + rotations[f] @ o for p, f, o in zip(points, self.frames, self.offsets)]
        return torch.stack(points, dim=1)


class MmdFkTorch:
    """MMD^2_u(X, Y) under K_FK = sum_m w_m k(d2_m) / sum_m w_m, d2_m the squared distance of control
    point m averaged over the horizon, k = (1 + gamma/2 d2)^-2 (dse/mmd/mmd.hpp, fk_kernel.hpp), for
    fixed demos Y whose features and demo-demo term are computed once."""

    def __init__(self, fk, demos, gamma, point_weights, formulation):
        self.fk, self.gamma, self.formulation = fk, gamma, formulation
        self.w = point_weights / point_weights.sum()
        self.horizon = demos.shape[1]
        with torch.no_grad():
            self.y = self.features(demos)
            self.demo_term = self.self_term(self.y)

    # Products d * d, not .square(): its float64 backward (through pow) is 3x slower on torch 1.13.
    def features(self, q):  # (count, H, dof) -> (M, count, H * 3)
        count = q.shape[0]
        points = self.fk(q.reshape(-1, q.shape[2]))  # (count * H, M, 3)
        return points.reshape(count, self.horizon, -1, 3).permute(2, 0, 1, 3).reshape(-1, count, self.horizon * 3)

    def kernel(self, d2):
        u = 1.0 / (1.0 + (0.5 * self.gamma) * d2)
        return u * u

    def weighted(self, k):  # (M, ...) -> sum_m w_m k_m, summed over the rest
        return (k.sum(dim=tuple(range(1, k.dim()))) * self.w).sum()

    def squared_distances(self, a, b, mean):
        """d2 (M, na, nb) of two feature sets (for gram / cdist, centred by `mean` as dse does)."""
        if self.formulation == "gram_bmm":
            a, b = a - mean, b - mean
            cross = torch.bmm(a, b.transpose(1, 2))
            d2 = (a * a).sum(-1)[:, :, None] + (b * b).sum(-1)[:, None, :] - 2.0 * cross
            return d2.clamp_min(0.0) / self.horizon
        distance = torch.cdist(a - mean, b - mean)  # cdist
        return distance * distance / self.horizon

    def self_term(self, x):
        """1/(n(n-1)) sum_{i != j} K(x_i, x_j)."""
        n = x.shape[1]
        if self.formulation == "explicit_pairs":
            # (M, 1225, 96) temporaries: in float64 (4.7 MB each) glibc's malloc hands them back to the
            # OS and page-faults them in again on every call, a cost MALLOC_MMAP_THRESHOLD_ /
            # MALLOC_TRIM_THRESHOLD_ would remove; measured as a PyTorch user runs it, with the defaults.
            i, j = torch.triu_indices(n, n, offset=1)
            d = x.index_select(1, i) - x.index_select(1, j)  # (M, n(n-1)/2, H * 3)
            d2 = (d * d).sum(-1) / self.horizon
            return 2.0 * self.weighted(self.kernel(d2)) / (n * (n - 1))
        k = self.kernel(self.squared_distances(x, x, x.mean(dim=1, keepdim=True)))
        return (self.weighted(k) - self.weighted(k.diagonal(dim1=1, dim2=2))) / (n * (n - 1))

    def cross_term(self, x):
        """1/(mn) sum_{i, j} K(x_i, y_j)."""
        m, n = x.shape[1], self.y.shape[1]
        if self.formulation == "explicit_pairs":
            d = x[:, :, None, :] - self.y[:, None, :, :]
            d2 = (d * d).sum(-1) / self.horizon
        else:
            mean = (x.sum(dim=1, keepdim=True) + self.y.sum(dim=1, keepdim=True)) / (m + n)
            d2 = self.squared_distances(x, self.y, mean)
        return self.weighted(self.kernel(d2)) / (m * n)

    def __call__(self, q):
        x = self.features(q)
        return self.self_term(x) + self.demo_term - 2.0 * self.cross_term(x)


def joint_trajectories(count, home, generator, shift=0.0):
    """Smooth joint motions around `home`: offsets + a sin(2 pi f s + phi), s in [0, 1], float64."""
    def u(lo, hi):
        return lo + (hi - lo) * torch.rand(count, 1, DOF, generator=generator, dtype=torch.float64)
    offset, a, f, phi = u(-0.15, 0.15) + shift, u(0.05, 0.3), u(0.25, 1.0), u(0.0, 2 * math.pi)
    s = torch.linspace(0.0, 1.0, HORIZON, dtype=torch.float64)[None, :, None]
    return torch.as_tensor(home, dtype=torch.float64) + offset + a * torch.sin(2 * math.pi * f * s + phi)


# ---- dse, when it imports -------------------------------------------------------------------------

def import_dse(path):
    sys.path.insert(0, str(path))
    try:
        import dse  # noqa: PLC0415
        return dse
    except ImportError as error:
        log(f"note: the dse module does not import from {path} ({error}): the checks against dse are skipped")
        return None
    finally:
        sys.path.remove(str(path))


def flat_parameters(model):
    """dse's flat parameter vector: per Linear W (out x in, row-major) then b."""
    return torch.cat([p.detach().reshape(-1) for p in model.parameters()]).numpy()


def check_against_dse(dse, alpha_bars, plan, models, obs, x_T_run):
    """Plan, one member's noise and the composed samples against dse; returns a dict of differences."""
    schedule = dse.BetaSchedule.cosine(TRAIN_STEPS_T)
    result = {"alpha_bars": float(np.abs(np.asarray(schedule.alpha_bars) - alpha_bars.numpy()).max())}
    theirs = dse.sampling_plan(schedule, inference_steps=INFERENCE_STEPS, clip=CLIP)
    stochastic = any(s.coef_x != 0 or s.sigma != 0 for s in theirs.steps)
    if [s.t for s in theirs.steps] != [s["t"] for s in plan] or stochastic:
        raise SystemExit(f"dse's plan visits {[s.t for s in theirs.steps]}, this script {[s['t'] for s in plan]}")
    result["plan"] = max(max(abs(s.alpha_bar - p["alpha_bar"]), abs(s.coef_x0 - p["coef_x0"]),
                             abs(s.coef_eps - p["coef_eps"])) for s, p in zip(theirs.steps, plan))
    architecture = {"action_dim": ACTION_DIM, "observation_dim": OBS_DIM, "width": WIDTH, "depth": DEPTH,
                    "time_embedding": TIME_EMBEDDING}
    basis = dse.TemporalBasis.dct(HORIZON, COEFFICIENTS)
    policies = [dse.Policy.from_parameters(architecture, flat_parameters(m), schedule, dse.Normalizer.identity(DOF),
                                           HORIZON, DOF, basis) for m in models]
    rows = obs.shape[0]
    g = torch.Generator().manual_seed(11)
    a_t = torch.randn(rows, ACTION_DIM, generator=g)
    with torch.inference_mode():
        mine = models[0](a_t, torch.full((rows,), 37, dtype=torch.long), obs)
    theirs_eps = policies[0].predict_noise(a_t.numpy(), 37, obs.numpy())
    result["predict_noise"] = float(np.abs(theirs_eps - mine.numpy()).max())
    seed = 5
    x_T = torch.from_numpy(np.asarray(dse.NoiseTape(theirs, rows, ACTION_DIM, seed).initial, dtype=np.float32))
    with torch.inference_mode():
        samples = x_T_run(x_T)
    composed = dse.ComposedPolicy(policies, np.full(len(models), 1.0 / len(models)))
    joints = composed.sample(obs.double().numpy(), seed=seed, inference_steps=INFERENCE_STEPS, clip=CLIP)
    mine_joints = basis.decode(samples.double().reshape(rows, COEFFICIENTS, DOF).numpy())
    result["composed_samples_rad"] = float(np.abs(joints - mine_joints).max())
    return result


# ---- the figures ---------------------------------------------------------------------------------

class Context:
    def __init__(self, args, blas, dse):
        self.args, self.blas, self.dse = args, blas, dse
        self.flush_denormal = not args.no_flush_denormal

    def emit(self, figure, formulation, threads, seconds, repeats, flops=None, **extra):
        median, low, high = seconds
        record = {"side": "torch", "figure": figure, "formulation": formulation, "threads": threads, **extra,
                  "seconds_median": median, "seconds_min": low, "seconds_max": high, "repeats": repeats,
                  "executed_gflop": None if flops is None else flops * 1e-9,
                  "gflop_per_second": None if flops is None else flops / median * 1e-9,
                  "flush_denormal": self.flush_denormal, "torch": torch.__version__, "blas": self.blas,
                  "load_average_1min": os.getloadavg()[0]}
        print(json.dumps(record), flush=True)
        rate = "" if flops is None else f"  {flops / median * 1e-9:6.1f} GFLOP/s ({flops * 1e-9:.3f} GFLOP)"
        log(f"  {figure:8s} {formulation:22s} {threads}T {extra.get('dtype', 'float32'):7s} "
            f"{median * 1e3:9.3f} ms  [{low * 1e3:.3f} .. {high * 1e3:.3f}]{rate}")

    def repeats(self, default):
        return 3 if self.args.quick else (self.args.repeats or default)

    def warmup(self, default):
        return 1 if self.args.quick else (self.args.warmup if self.args.warmup is not None else default)


def measure_sampling(ctx, figure, models, plan, obs, embeddings, x_T, repeats, warmup, dse_run=None,
                     bfloat16=False):
    """Times every formulation at each thread count; checks the float32 ones agree with loop_modules
    first. bfloat16: also the bf16-weight formulations, whose difference is reported, not bounded."""
    forms = sampling_formulations(models, plan, obs, embeddings)
    low = bfloat16_formulations(models, plan, obs, embeddings) if bfloat16 else {}
    forms.update(low)
    members, rows = len(models), obs.shape[0]
    with torch.inference_mode():
        for run, _ in forms.values():  # the JIT's profiling runs, and everyone's first allocation
            for _ in range(3):
                run(x_T)
        reference = forms["loop_modules"][0](x_T)
        differences = {name: (run(x_T) - reference).abs().max().item() for name, (run, _) in forms.items()}
    log(f"{figure}: {members} members, batch {rows}, DDIM-{len(plan)}; max |x| {reference.abs().max().item():.3f}, "
        "max |formulation - loop_modules| " + ", ".join(f"{n} {d:.2e}" for n, d in differences.items()))
    bad = {n: d for n, d in differences.items() if not d < AGREEMENT and n not in low}
    if bad:
        raise SystemExit(f"{figure}: formulations differ from loop_modules by {bad} (>= {AGREEMENT})")
    if dse_run is not None:
        dse_run(forms["stacked_baddbmm"][0])
    for threads in ctx.args.threads:
        torch.set_num_threads(threads)
        results = {}
        for name, (run, flops) in forms.items():
            def call(run=run):
                with torch.inference_mode():
                    return run(x_T)
            results[name] = (median_range(call, repeats, warmup), flops)
        fastest = min(results, key=lambda n: results[n][0][0])
        for name, (seconds, flops) in results.items():
            ctx.emit(figure, name, threads, seconds, repeats, flops, members=members, batch=rows,
                     inference_steps=len(plan), dtype="bfloat16" if name in low else "float32",
                     fastest=name == fastest,
                     max_abs_difference=differences[name])
        split, plain = results["stacked_split"][0][0], results["stacked_baddbmm"][0][0]
        jit_gain = results["stacked_baddbmm"][0][0] / results["stacked_baddbmm_jit"][0][0]
        log(f"  {figure} {threads}T: fastest {fastest}; stacked_split {'faster' if split < plain else 'slower'} than "
            f"stacked_baddbmm ({plain / split:.2f}x); TorchScript stacked {jit_gain:.2f}x the eager speed, split "
            f"{results['stacked_split'][0][0] / results['stacked_split_jit'][0][0]:.2f}x")


def figure_composed(ctx, setup):
    models, plan = setup["members"][:COMPOSED_MEMBERS], setup["plan"]
    obs = setup["observations"][:COMPOSED_BATCH].contiguous()
    x_T = torch.randn(COMPOSED_BATCH, ACTION_DIM, generator=torch.Generator().manual_seed(7))
    dse_run = None
    if ctx.dse is not None:
        def dse_run(run):
            d = check_against_dse(ctx.dse, setup["alpha_bars"], plan, models, obs, run)
            log(f"  vs dse: alpha_bars |diff| {d['alpha_bars']:.1e}, plan coefficients {d['plan']:.1e}, "
                f"predict_noise {d['predict_noise']:.1e}, composed samples (decoded, rad) "
                f"{d['composed_samples_rad']:.1e}")
            print(json.dumps({"side": "torch", "figure": "composed_dse_check", **d}), flush=True)
            if not d["composed_samples_rad"] < AGREEMENT:
                raise SystemExit(f"composed samples differ from dse's by {d['composed_samples_rad']:.3g} rad")
    measure_sampling(ctx, "composed", models, plan, obs, setup["embeddings"], x_T, ctx.repeats(5), ctx.warmup(2),
                     dse_run, bfloat16=True)


def figure_replan(ctx, setup):
    obs = setup["observations"][:REPLAN_BATCH].contiguous()
    x_T = torch.randn(REPLAN_BATCH, ACTION_DIM, generator=torch.Generator().manual_seed(8))
    for members in REPLAN_MEMBERS:
        measure_sampling(ctx, "replan", setup["members"][:members], setup["plan"], obs, setup["embeddings"], x_T,
                         ctx.repeats(15), ctx.warmup(5), bfloat16=True)


def figure_train(ctx, setup):
    repeats, warmup = ctx.repeats(7), ctx.warmup(3)
    flops = train_flops(setup["base"], TRAIN_BATCH)
    log(f"train: one member, batch {TRAIN_BATCH}, {flops * 1e-6:.1f} MFLOP a step (forward, weight gradients, "
        "input gradients of layers 2..3)")
    for threads in ctx.args.threads:
        torch.set_num_threads(threads)
        results = {}
        forms = (("adam_default", None, False), ("adam_foreach", True, False),
                 ("adam_default_autocast_bf16", None, True), ("adam_foreach_autocast_bf16", True, True))
        for name, foreach, autocast in forms:
            # The same start for all: a copy of the trained member, fresh Adam, the rate at the setup's step.
            trainer = PipelineTrainer(copy.deepcopy(setup["base"]), setup["actions"], setup["observations"],
                                      setup["alpha_bars"], foreach, torch.Generator().manual_seed(99),
                                      first_step=setup["setup_steps"], autocast=autocast)
            results[name] = median_range(trainer.step, repeats, warmup)
        fastest = min(results, key=lambda n: results[n][0])
        for name, foreach, autocast in forms:
            ctx.emit("train", name, threads, results[name], repeats, flops, members=1, batch=TRAIN_BATCH,
                     dtype="bfloat16" if autocast else "float32", fastest=name == fastest)
        log(f"  train {threads}T: the figure is {fastest} ({results[fastest][0] * 1e3:.2f} ms)")


def figure_mmd(ctx, setup):
    chain, frames = urdf_chain(FR3_URDF)
    frame_list = [frames[link] for link in CONTROL_LINKS]
    offsets, point_weights = np.zeros((len(frame_list), 3)), np.ones(len(frame_list))
    home = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])  # FR3's ready pose
    g = torch.Generator().manual_seed(21)
    samples64 = joint_trajectories(MMD_SAMPLES, home, g)
    demos64 = joint_trajectories(MMD_DEMOS, home, g, shift=0.05)
    fk64 = ControlPointFk(chain, frame_list, offsets, torch.float64)
    formulations = ("explicit_pairs", "gram_bmm", "cdist")

    def value_and_gradient(objective, samples):
        q = samples.detach().requires_grad_(True)
        value = objective(q)
        value.backward()
        return value.detach(), q.grad

    # float64 reference values of every formulation; they must agree with each other (and with dse).
    reference = {}
    for name in formulations:
        objective = MmdFkTorch(fk64, demos64, GAMMA, torch.tensor(point_weights), name)
        reference[name] = value_and_gradient(objective, samples64)
        if name == "explicit_pairs":
            demo_term = objective.demo_term.item()
    v0, g0 = reference["explicit_pairs"]
    log(f"mmd: {MMD_SAMPLES} samples vs {MMD_DEMOS} demos of ({HORIZON}, {DOF}), {len(frame_list)} control points "
        f"(frames {frame_list}), gamma {GAMMA:g}: MMD^2_u {v0.item():.6g}, |grad| max {g0.abs().max().item():.3g}")
    for name, (v, grad) in reference.items():
        log(f"  float64 {name:15s} value rel diff {abs((v - v0).item()) / abs(v0.item()):.1e}, "
            f"grad {(grad - g0).abs().max().item() / g0.abs().max().item():.1e} (vs explicit_pairs)")
    check = {"side": "torch", "figure": "mmd_check", "value_float64": v0.item()}
    try:
        from slsqp_reference import Fr3ControlPoints  # noqa: PLC0415  (imports scipy)
        theirs = Fr3ControlPoints({**chain, "control_point_frames": np.array(frame_list),
                                   "control_point_offsets": offsets})
        q = samples64.reshape(-1, DOF)
        check["fk_vs_slsqp_reference_m"] = (theirs(q) - fk64(q)).abs().max().item()
        log(f"  FK vs slsqp_reference.Fr3ControlPoints: max |diff| {check['fk_vs_slsqp_reference_m']:.1e} m")
    except ImportError as error:
        log(f"  note: slsqp_reference.Fr3ControlPoints not imported ({error}); FK checked against dse only")
    if ctx.dse is not None:
        dse = ctx.dse
        dchain = dse.Chain.fr3()
        if list(dchain.control_point_frames) != frame_list or np.any(dchain.control_point_offsets != offsets):
            log(f"  warning: dse's FR3 control points are frames {dchain.control_point_frames}, offsets "
                f"{dchain.control_point_offsets.tolist()}; this script uses {frame_list} at offset 0")
        features = dchain.fk_features(samples64.numpy())  # (count, M, H, 3)
        mine = fk64(samples64.reshape(-1, DOF)).reshape(MMD_SAMPLES, HORIZON, -1, 3).permute(0, 2, 1, 3)
        mmd = dse.MmdFk(dchain, demos64.numpy(), GAMMA, kernel="rational_quadratic")
        value, gradient = mmd.value_and_gradient(samples64.numpy())
        check.update({
            "fk_vs_dse_m": float(np.abs(features - mine.numpy()).max()),
            "value_dse": value,
            "value_rel_diff_vs_dse": abs(v0.item() - value) / abs(value),
            "gradient_rel_diff_vs_dse": float(np.abs(g0.numpy() - gradient).max() / np.abs(gradient).max()),
            "demo_term_rel_diff_vs_dse": abs(demo_term - mmd.demo_term) / abs(mmd.demo_term),
        })
        log(f"  vs dse.MmdFk (float64): FK max |diff| {check['fk_vs_dse_m']:.1e} m, value {value:.10g} rel diff "
            f"{check['value_rel_diff_vs_dse']:.1e}, gradient rel diff (max |diff| / max |g|) "
            f"{check['gradient_rel_diff_vs_dse']:.1e}, demo term rel diff {check['demo_term_rel_diff_vs_dse']:.1e}")
        if not (check["value_rel_diff_vs_dse"] < 1e-8 and check["gradient_rel_diff_vs_dse"] < 1e-8):
            print(json.dumps(check), flush=True)
            raise SystemExit("torch's and dse's MMD-FK differ by more than 1e-8 (relative): not the same objective")
    else:
        log("  note: dse not importable: the torch-vs-dse MMD-FK check did not run")

    repeats, warmup = ctx.repeats(9), ctx.warmup(3)
    for dtype in (torch.float64, torch.float32):
        dname = str(dtype).replace("torch.", "")
        fk = fk64 if dtype == torch.float64 else ControlPointFk(chain, frame_list, offsets, dtype)
        samples, demos = samples64.to(dtype), demos64.to(dtype)
        weights = torch.tensor(point_weights, dtype=dtype)
        objectives = {n: MmdFkTorch(fk, demos, GAMMA, weights, n) for n in formulations}
        if dtype != torch.float64:
            v, grad = value_and_gradient(objectives["explicit_pairs"], samples)
            check["value_rel_diff_float32"] = abs(v.item() - v0.item()) / abs(v0.item())
            check["gradient_rel_diff_float32"] = (grad.double() - g0).abs().max().item() / g0.abs().max().item()
            log(f"  float32 vs float64: value rel diff {check['value_rel_diff_float32']:.1e}, "
                f"gradient {check['gradient_rel_diff_float32']:.1e}")
        for threads in ctx.args.threads:
            torch.set_num_threads(threads)
            results = {n: median_range(lambda o=o: value_and_gradient(o, samples), repeats, warmup)
                       for n, o in objectives.items()}
            fastest = min(results, key=lambda n: results[n][0])
            for name, seconds in results.items():
                ctx.emit("mmd", name, threads, seconds, repeats, None, dtype=dname, samples=MMD_SAMPLES,
                         demos=MMD_DEMOS, horizon=HORIZON, control_points=len(frame_list), fastest=name == fastest)
    print(json.dumps(check), flush=True)


# ---- setup and main ------------------------------------------------------------------------------

def make_setup(args):
    """The data, the plan, the trained member and its perturbed copies (untimed)."""
    torch.manual_seed(1)
    generator = torch.Generator().manual_seed(2024)
    actions, observations = pipeline_data(4096, generator)
    alpha_bars = cosine_alpha_bars(TRAIN_STEPS_T)
    plan = ddim_plan(alpha_bars.tolist(), INFERENCE_STEPS, CLIP)
    base = MlpDenoiser(ACTION_DIM, OBS_DIM, WIDTH, DEPTH, TIME_EMBEDDING)
    steps = 20 if args.quick else args.setup_steps
    trainer = PipelineTrainer(base, actions, observations, alpha_bars, True, torch.Generator().manual_seed(3))
    start = time.perf_counter()
    losses = [trainer.step().item() for _ in range(steps)]
    log(f"setup: {steps} pipeline training steps of the base member in {time.perf_counter() - start:.1f} s, "
        f"loss {losses[0]:.3f} -> {losses[-1]:.3f}; plan t = {[s['t'] for s in plan]}")
    base.eval()
    members = [base]
    for i in range(1, max(COMPOSED_MEMBERS, *REPLAN_MEMBERS)):
        member = copy.deepcopy(base)
        g = torch.Generator().manual_seed(100 + i)
        with torch.no_grad():
            for p in member.parameters():
                p.add_(torch.randn(p.shape, generator=g), alpha=0.02 * p.std().item())
        members.append(member.eval())
    with torch.no_grad():
        embeddings = [base.embed(torch.tensor([s["t"]])) for s in plan]  # (1, 64) each, float32
    return {"actions": actions, "observations": observations, "alpha_bars": alpha_bars, "plan": plan,
            "base": base, "members": members, "embeddings": embeddings, "setup_steps": steps}


def check_workload(path):
    """The shapes above against reference.json's "pipeline" section; exits 1 on a difference."""
    if not path.exists():
        log(f"note: {path} not found; the shapes are this script's own")
        return
    w = json.loads(path.read_text())
    p = w["pipeline"]
    expected = {
        "horizon": (w["horizon"], HORIZON), "dof": (w["dof"], DOF),
        "width": (p["denoiser"]["width"], WIDTH), "depth": (p["denoiser"]["depth"], DEPTH),
        "time_embedding": (p["denoiser"]["time_embedding"], TIME_EMBEDDING),
        "input": (p["denoiser"]["input"], ACTION_DIM + TIME_EMBEDDING + OBS_DIM),
        "output": (p["denoiser"]["output"], ACTION_DIM),
        "composition": ((p["composition"]["models"], p["composition"]["batch"]), (COMPOSED_MEMBERS, COMPOSED_BATCH)),
        "replanning batch": (p["replanning"]["batch"], REPLAN_BATCH),
        "training": ((p["training"]["batch"], p["training"]["steps"], p["training"]["clip_norm"], p["training"]["ema"]),
                     (TRAIN_BATCH, TOTAL_STEPS, CLIP_NORM, EMA_DECAY)),
        "mmd_fk": ((w["mmd_fk"]["gamma"], w["mmd_fk"]["demos"]), (GAMMA, MMD_DEMOS)),
    }
    different = {k: v for k, v in expected.items() if v[0] != v[1]}
    if different:
        raise SystemExit(f"{path} differs from this script's shapes (file, script): {different}")
    if p["replanning"]["models"] not in REPLAN_MEMBERS:
        raise SystemExit(f"{path}: replanning with {p['replanning']['models']} members, this script {REPLAN_MEMBERS}")


def openblas_core(paths):
    """OpenBLAS's openblas_get_corename() (the kernels it chose for this CPU), when one is loaded."""
    for path in paths:
        if "openblas" in os.path.basename(path) or "openblas" in path:
            try:
                lib = ctypes.CDLL(path)
                lib.openblas_get_corename.restype = ctypes.c_char_p
                return lib.openblas_get_corename().decode()
            except (OSError, AttributeError):
                continue
    return None


def cpu_description():
    try:
        text = pathlib.Path("/proc/cpuinfo").read_text()
    except OSError:
        return None, None
    model = next((line.split(":", 1)[1].strip() for line in text.splitlines() if line.startswith("model name")), None)
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")), [])
    return model, "avx512f" if "avx512f" in flags else ("avx2" if "avx2" in flags else "neither avx2 nor avx512f")


def thread_list(text):
    try:
        threads = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a comma-separated list of thread counts") from None
    if not threads or min(threads) < 1:
        raise argparse.ArgumentTypeError(f"'{text}': thread counts must be >= 1")
    return threads


def figure_list(text):
    figures = [v.strip() for v in text.split(",") if v.strip()]
    unknown = [f for f in figures if f not in FIGURES]
    if unknown or not figures:
        raise argparse.ArgumentTypeError(f"unknown figure(s) {unknown or text!r}; choose from {','.join(FIGURES)}")
    return figures


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("workload", nargs="?", default=str(DEFAULT_WORKLOAD),
                        help="reference.json, whose pipeline shapes this script checks (default: shared/bench)")
    parser.add_argument("--figures", type=figure_list, default=list(FIGURES),
                        help="comma-separated subset of composed,replan,train,mmd (default: all)")
    parser.add_argument("--threads", type=thread_list, default=[1, 2],
                        help="thread counts to measure every figure at, in order (default 1,2)")
    parser.add_argument("--repeats", type=int, default=None,
                        help="timed calls per measurement (default: composed 5, replan 15, train 7, mmd 9)")
    parser.add_argument("--warmup", type=int, default=None,
                        help="untimed calls before them (default: composed 2, replan 5, train 3, mmd 3)")
    parser.add_argument("--setup-steps", type=int, default=200,
                        help="training steps of the base member before measuring (default 200)")
    parser.add_argument("--quick", action="store_true",
                        help="3 timed calls after 1 warm-up, 20 setup steps: a check that the script runs")
    parser.add_argument("--no-flush-denormal", action="store_true",
                        help="leave subnormal floats on (default: torch.set_flush_denormal(True))")
    parser.add_argument("--dse-python", default=str(DEFAULT_DSE_PYTHON),
                        help="folder holding the dse package, for the checks against dse "
                             "(default build/release/python)")
    parser.add_argument("--allow-atlas", action="store_true", help="measure even if torch loaded ATLAS")
    args = parser.parse_args()
    if args.repeats is not None and args.repeats < 1 or args.warmup is not None and args.warmup < 0 \
            or args.setup_steps < 1:
        parser.error("--repeats and --setup-steps must be >= 1, --warmup >= 0")

    check_workload(pathlib.Path(args.workload))
    # Before any parallel region: OpenMP threads take the caller's floating-point mode when created.
    flush = torch.set_flush_denormal(not args.no_flush_denormal)
    torch.set_num_threads(max(args.threads))
    with contextlib.redirect_stdout(sys.stderr):  # stdout carries only the JSON lines
        paths = require_blas(args.allow_atlas)
    info, core = openblas_info(paths), openblas_core(paths)
    blas = ", ".join(paths) + (f" ({info})" if info else "") if paths else "(none found in /proc/self/maps)"
    model, isa = cpu_description()
    environment = {
        "side": "torch", "figure": "environment", "torch": torch.__version__, "numpy": np.__version__,
        "blas_paths": paths, "openblas": info, "openblas_core": core, "cpu": model, "isa": isa,
        "cpu_count": os.cpu_count(), "threads": args.threads, "figures": args.figures,
        "flush_denormal": not args.no_flush_denormal, "flush_denormal_supported": flush,
        "omp_num_threads_env": os.environ.get("OMP_NUM_THREADS"),
        "openblas_coretype_env": os.environ.get("OPENBLAS_CORETYPE"), "quick": args.quick,
        "load_average_1min": os.getloadavg()[0],
        "torch_build": dict(re.findall(r"\b(BLAS_INFO|LAPACK_INFO|USE_MKLDNN|USE_OPENMP)=([^,\s]+)",
                                       torch.__config__.show())),
    }
    print(json.dumps(environment), flush=True)
    log(f"torch {torch.__version__}; OpenBLAS core {core}; CPU {model} ({isa}); threads {args.threads}; "
        f"flush denormal {'on' if not args.no_flush_denormal else 'off'}"
        f"{'' if flush or args.no_flush_denormal else ' (not supported on this CPU: off)'}")

    if os.getloadavg()[0] > 0.5 and max(args.threads) >= (os.cpu_count() or 1):
        # OpenMP's barriers wait for any descheduled thread: other work inflates every multi-threaded figure.
        log(f"warning: load average {os.getloadavg()[0]:.2f} before measuring: figures at {max(args.threads)} "
            f"threads on {os.cpu_count()} cores will suffer from the other work")
    dse = import_dse(pathlib.Path(args.dse_python))
    ctx = Context(args, blas, dse)
    needs_models = any(f in args.figures for f in ("composed", "replan", "train"))
    setup = make_setup(args) if needs_models else None
    run = {"composed": figure_composed, "replan": figure_replan, "train": figure_train, "mmd": figure_mmd}
    for figure in args.figures:
        run[figure](ctx, setup)


if __name__ == "__main__":
    main()
