"""PyTorch twins of dse's policies, and the policy .npz both sides read: train in PyTorch, compose
and sample in dse, or the other way round.

This file needs only numpy and torch, never dse itself: copy it into a PyTorch project as it is.

The policy file is a NumPy .npz whose arrays are the state_dict of the network (float32, the
names of MlpDenoiser or DitDenoiser below) and the rest of the policy under "dse." keys:
  dse.format                           1
  dse.model                            "mlp" (MlpDenoiser) or "dit" (DitDenoiser); absent: "mlp"
  dse.architecture                     int64, the model's hyper-parameters in dse's order:
                                         mlp: action_dim, observation_dim, width, depth, time_embedding
                                         dit: horizon, dof, observation_dim, hidden, depth, heads,
                                              mlp_ratio, time_embedding
  dse.horizon, dse.dof                 the trajectory's waypoints and joints
  dse.schedule.betas                   float64 (T,)
  dse.normalizer.{kind,shift,scale}    per joint
  dse.basis.{kind,coefficients,synthesis}          synthesis (horizon, K) float64
  dse.basis.standardization.{kind,shift,scale}     K * dof entries, or empty
The state_dicts (W: out x in, as torch's Linear.weight; every Linear has a .weight and a .bias
unless said otherwise), in the order of dse's flat parameter vector, which is also the order of
model.parameters():
  mlp  net.{2l}.weight, net.{2l}.bias for l = 0 .. depth       layer l of the MLP
  dit  x_embedder                      C x dof        token embedding
       t_embedder.0, t_embedder.2      C x E, C x C   the step-embedding MLP (SiLU between)
       o_embedder.weight               C x obs        observation embedding, no bias
       blocks.{l}.attn.qkv             3C x C         for l = 0 .. depth-1
       blocks.{l}.attn.proj            C x C
       blocks.{l}.mlp.fc1, .mlp.fc2    RC x C, C x RC
       blocks.{l}.adaLN_modulation.1   6C x C         shift, scale, gate of attention, then of MLP
       final_layer.linear              dof x C        the output
       final_layer.adaLN_modulation.1  2C x C         shift, scale
  (C = hidden, E = time_embedding, R = mlp_ratio, obs = observation_dim). So PyTorch reads it
without dse:
    model, meta = load_npz("policy.npz")         # or, by hand:
    arrays = numpy.load("policy.npz")
    model.load_state_dict({k: torch.from_numpy(arrays[k]) for k in arrays.files if not k.startswith("dse.")})

MlpDenoiser is dse's reference network (dse/models/mlp_denoiser.hpp) layer for layer:
    x = [a_t, emb(t), obs];  h = SiLU(Linear(h)) `depth` times;  eps = Linear(h)
DitDenoiser is dse's DiT (dse/models/dit_denoiser.hpp): the action row as `horizon` tokens of `dof`
entries, x = x_embedder(tokens) + P with P the fixed sinusoidal position of each token; the
condition c = t_embedder(emb(t)) + o_embedder(obs); `depth` adaLN-Zero blocks (attention and a
tanh-GELU MLP over layer norms without affine parameters, eps 1e-6, modulated by SiLU(c)); the
adaLN-modulated final layer back to `dof` entries per token. emb is the sinusoidal embedding, sine
half first, evaluated in float64 and rounded to float32 (as P).
A policy's actions are the K * dof basis coefficients (coefficient-major) of the normalised
trajectory, standardised per coefficient (for the DiT: K tokens of dof entries, so its horizon is
K); observations are the normalised initial configuration. sample() runs dse's samplers (DDIM with
trailing steps, or DDPM) in the same order of operations, for either network.
"""

import math
import os
import tempfile
import warnings
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

FORMAT = 1


class MlpDenoiser(torch.nn.Module):
    """The reference MLP: x = [a_t, emb(t), obs]; depth x (Linear, SiLU); Linear to the action."""

    MODEL = "mlp"  # dse.model of the policy .npz

    def __init__(self, action_dim: int, observation_dim: int, width: int = 512, depth: int = 2,
                 time_embedding: int = 64):
        super().__init__()
        if time_embedding % 2:
            raise ValueError(f"time_embedding = {time_embedding} is not even")
        self.action_dim, self.observation_dim = action_dim, observation_dim
        self.width, self.depth, self.time_embedding = width, depth, time_embedding
        half = time_embedding // 2
        k = torch.arange(half, dtype=torch.float64)
        # Not persistent: the state_dict holds only the Linear layers, as dse's parameter vector.
        self.register_buffer("freqs", torch.exp(-(math.log(10000.0) / half) * k), persistent=False)
        layers: List[torch.nn.Module] = []
        inputs = action_dim + time_embedding + observation_dim
        for _ in range(depth):
            layers += [torch.nn.Linear(inputs, width), torch.nn.SiLU()]
            inputs = width
        layers.append(torch.nn.Linear(width, action_dim))
        self.net = torch.nn.Sequential(*layers)

    @property
    def architecture(self) -> List[int]:
        """[action_dim, observation_dim, width, depth, time_embedding], dse's order."""
        return [self.action_dim, self.observation_dim, self.width, self.depth, self.time_embedding]

    def embed(self, t: torch.Tensor) -> torch.Tensor:
        """(B,) integer steps -> (B, time_embedding) float32."""
        angles = t.to(torch.float64)[:, None] * self.freqs[None, :]
        return torch.cat([angles.sin(), angles.cos()], dim=1).to(torch.float32)

    def forward(self, a_t: torch.Tensor, t: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        parts = [a_t, self.embed(t)] + ([obs] if self.observation_dim > 0 else [])
        return self.net(torch.cat(parts, dim=1))


def sinusoid(positions: torch.Tensor, size: int) -> torch.Tensor:
    """(len,) steps or positions -> (len, size) float64: [sin(p f_k), cos(p f_k)] with
    f_k = exp(-(ln(10000) / half) k), half = size / 2, sine half first, in the order of operations of
    dse/models/layers/time_embedding.hpp (round to float32 once, afterwards)."""
    if size <= 0 or size % 2:
        raise ValueError(f"sinusoid: size = {size} is not even and positive")
    half = size // 2
    freqs = torch.exp(-(math.log(10000.0) / half) * torch.arange(half, dtype=torch.float64))
    angles = positions.to(torch.float64)[:, None] * freqs[None, :]
    return torch.cat([angles.sin(), angles.cos()], dim=1)


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """x (B, tokens, C) * (1 + scale) + shift, per sample (B, C) broadcast over its tokens."""
    return x * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


class Attention(torch.nn.Module):
    """Multi-head self-attention over the tokens: qkv columns [Q | K | V], head h owning columns
    [h d, (h + 1) d) of each (timm's layout, dse/models/layers/multi_head_attention.hpp)."""

    def __init__(self, hidden: int, heads: int):
        super().__init__()
        self.heads, self.scale = heads, (hidden // heads) ** -0.5
        self.qkv = torch.nn.Linear(hidden, 3 * hidden)
        self.proj = torch.nn.Linear(hidden, hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        attention = ((q @ k.transpose(-2, -1)) * self.scale).softmax(dim=-1)
        return self.proj((attention @ v).transpose(1, 2).reshape(b, n, c))


class Mlp(torch.nn.Module):
    """fc2(GELU_tanh(fc1(x)))."""

    def __init__(self, hidden: int, width: int):
        super().__init__()
        self.fc1 = torch.nn.Linear(hidden, width)
        self.fc2 = torch.nn.Linear(width, hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(torch.nn.functional.gelu(self.fc1(x), approximate="tanh"))


class DitBlock(torch.nn.Module):
    """adaLN-Zero: [sh1 sc1 g1 sh2 sc2 g2] = Linear(SiLU(c)); x += g1 Attn(LN(x)(1 + sc1) + sh1);
    x += g2 Mlp(LN(x)(1 + sc2) + sh2)."""

    def __init__(self, hidden: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.norm1 = torch.nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.attn = Attention(hidden, heads)
        self.norm2 = torch.nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.mlp = Mlp(hidden, mlp_ratio * hidden)
        self.adaLN_modulation = torch.nn.Sequential(torch.nn.SiLU(), torch.nn.Linear(hidden, 6 * hidden))

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        sh1, sc1, g1, sh2, sc2, g2 = self.adaLN_modulation(c).chunk(6, dim=1)
        x = x + g1.unsqueeze(1) * self.attn(modulate(self.norm1(x), sh1, sc1))
        return x + g2.unsqueeze(1) * self.mlp(modulate(self.norm2(x), sh2, sc2))


class FinalLayer(torch.nn.Module):
    """[sh sc] = Linear(SiLU(c)); eps tokens = linear(LN(x)(1 + sc) + sh)."""

    def __init__(self, hidden: int, dof: int):
        super().__init__()
        self.norm_final = torch.nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.linear = torch.nn.Linear(hidden, dof)
        self.adaLN_modulation = torch.nn.Sequential(torch.nn.SiLU(), torch.nn.Linear(hidden, 2 * hidden))

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift, scale = self.adaLN_modulation(c).chunk(2, dim=1)
        return self.linear(modulate(self.norm_final(x), shift, scale))


class DitDenoiser(torch.nn.Module):
    """dse's DiT: a_t (B, horizon * dof) as `horizon` tokens of `dof` entries, adaLN-Zero blocks
    conditioned on c = t_embedder(emb(t)) + o_embedder(obs). Modules are registered in the order of
    dse's flat parameter vector: torch.cat([p.flatten() for p in model.parameters()]) is that vector."""

    MODEL = "dit"  # dse.model of the policy .npz

    def __init__(self, horizon: int, dof: int, observation_dim: int, hidden: int = 128, depth: int = 4,
                 heads: int = 4, mlp_ratio: int = 4, time_embedding: int = 64):
        super().__init__()
        if hidden % 2 or heads < 1 or hidden % heads:
            raise ValueError(f"hidden = {hidden} must be even and a multiple of heads = {heads}")
        if time_embedding % 2:
            raise ValueError(f"time_embedding = {time_embedding} is not even")
        self.horizon, self.dof, self.observation_dim = horizon, dof, observation_dim
        self.hidden, self.depth, self.heads = hidden, depth, heads
        self.mlp_ratio, self.time_embedding = mlp_ratio, time_embedding
        self.x_embedder = torch.nn.Linear(dof, hidden)
        self.t_embedder = torch.nn.Sequential(torch.nn.Linear(time_embedding, hidden), torch.nn.SiLU(),
                                              torch.nn.Linear(hidden, hidden))
        # Present (C x 0) without observations too, so that the names and the layout do not change
        # (torch warns that initialising its empty weight does nothing).
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Initializing zero-element tensors is a no-op")
            self.o_embedder = torch.nn.Linear(observation_dim, hidden, bias=False)
        self.blocks = torch.nn.ModuleList(DitBlock(hidden, heads, mlp_ratio) for _ in range(depth))
        self.final_layer = FinalLayer(hidden, dof)
        # Not persistent (the state_dict holds only the Linear layers, as dse's parameter vector);
        # kept in float64 and rounded once to the input's type, as dse does.
        self.register_buffer("pos", sinusoid(torch.arange(horizon), hidden), persistent=False)
        self.initialize_weights()

    @property
    def architecture(self) -> List[int]:
        """[horizon, dof, observation_dim, hidden, depth, heads, mlp_ratio, time_embedding], dse's order."""
        return [self.horizon, self.dof, self.observation_dim, self.hidden, self.depth, self.heads,
                self.mlp_ratio, self.time_embedding]

    def initialize_weights(self) -> None:
        """DiT's: Xavier-uniform weights, zero biases; embedders N(0, 0.02^2); adaLN and output zero
        (so a fresh model predicts 0)."""
        for m in self.modules():
            if isinstance(m, torch.nn.Linear) and m.weight.numel():
                torch.nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    torch.nn.init.zeros_(m.bias)
        for m in (self.t_embedder[0], self.t_embedder[2], self.o_embedder):
            torch.nn.init.normal_(m.weight, std=0.02)
        for m in [b.adaLN_modulation[1] for b in self.blocks] + [self.final_layer.adaLN_modulation[1],
                                                                  self.final_layer.linear]:
            torch.nn.init.zeros_(m.weight)
            torch.nn.init.zeros_(m.bias)

    def forward(self, a_t: torch.Tensor, t: torch.Tensor, obs: Optional[torch.Tensor] = None) -> torch.Tensor:
        """a_t (B, horizon * dof), t (B,) integer steps, obs (B, observation_dim) -> eps (B, horizon * dof)."""
        b = a_t.shape[0]
        x = self.x_embedder(a_t.reshape(b, self.horizon, self.dof)) + self.pos.to(a_t.dtype)
        c = self.t_embedder(sinusoid(t, self.time_embedding).to(a_t.dtype))
        if self.observation_dim > 0:
            c = c + self.o_embedder(obs)
        for block in self.blocks:
            x = block(x, c)
        return self.final_layer(x, c).reshape(b, self.horizon * self.dof)


Denoiser = Union[MlpDenoiser, DitDenoiser]
MODELS = {MlpDenoiser.MODEL: MlpDenoiser, DitDenoiser.MODEL: DitDenoiser}  # dse.model -> class


@dataclass
class PolicyMetadata:
    """Everything of a policy but the network: shapes, schedule, normaliser, basis."""
    horizon: int
    dof: int
    betas: np.ndarray
    normalizer_kind: str = "minmax"
    normalizer_shift: np.ndarray = field(default_factory=lambda: np.zeros(0))
    normalizer_scale: np.ndarray = field(default_factory=lambda: np.zeros(0))
    basis_kind: str = "identity"
    basis_synthesis: Optional[np.ndarray] = None          # (horizon, K); None: the identity
    standardization_kind: str = "identity"
    standardization_shift: np.ndarray = field(default_factory=lambda: np.zeros(0))  # K * dof, or empty
    standardization_scale: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def num_coefficients(self) -> int:
        return self.horizon if self.basis_synthesis is None else int(self.basis_synthesis.shape[1])

    @property
    def alpha_bars(self) -> np.ndarray:
        return np.cumprod(1.0 - np.asarray(self.betas, dtype=np.float64))

    def normalize_observations(self, q: np.ndarray) -> torch.Tensor:
        """Joint configurations (B, dof) -> the network's observations, float32 (normalised in float64)."""
        return torch.from_numpy(((np.asarray(q, np.float64) - self.normalizer_shift) / self.normalizer_scale)
                                .astype(np.float32))

    def decode(self, actions: torch.Tensor) -> np.ndarray:
        """Model-space actions (B, K * dof) -> joint trajectories (B, horizon, dof), in float64."""
        c = actions.detach().to(torch.float64).numpy()
        if self.standardization_scale.size:
            c = c * self.standardization_scale + self.standardization_shift
        c = c.reshape(-1, self.num_coefficients, self.dof)
        phi = np.eye(self.horizon) if self.basis_synthesis is None else self.basis_synthesis
        return np.einsum("hk,bkj->bhj", phi, c) * self.normalizer_scale + self.normalizer_shift

    def to_arrays(self) -> Dict[str, np.ndarray]:
        k = self.num_coefficients
        synthesis = np.eye(self.horizon) if self.basis_synthesis is None else self.basis_synthesis
        return {
            "dse.format": np.array(FORMAT, np.int64),
            "dse.horizon": np.array(self.horizon, np.int64),
            "dse.dof": np.array(self.dof, np.int64),
            "dse.schedule.betas": np.asarray(self.betas, np.float64),
            "dse.normalizer.kind": np.array(self.normalizer_kind),
            "dse.normalizer.shift": np.asarray(self.normalizer_shift, np.float64),
            "dse.normalizer.scale": np.asarray(self.normalizer_scale, np.float64),
            "dse.basis.kind": np.array(self.basis_kind),
            "dse.basis.coefficients": np.array(k, np.int64),
            "dse.basis.synthesis": np.asarray(synthesis, np.float64),
            "dse.basis.standardization.kind": np.array(self.standardization_kind),
            "dse.basis.standardization.shift": np.asarray(self.standardization_shift, np.float64),
            "dse.basis.standardization.scale": np.asarray(self.standardization_scale, np.float64),
        }

    @staticmethod
    def from_arrays(arrays) -> "PolicyMetadata":
        fmt = int(arrays["dse.format"])
        if fmt != FORMAT:
            raise ValueError(f"policy npz format {fmt}, this reader knows {FORMAT}")
        kind = str(arrays["dse.basis.kind"])
        return PolicyMetadata(
            horizon=int(arrays["dse.horizon"]), dof=int(arrays["dse.dof"]),
            betas=np.asarray(arrays["dse.schedule.betas"], np.float64),
            normalizer_kind=str(arrays["dse.normalizer.kind"]),
            normalizer_shift=np.asarray(arrays["dse.normalizer.shift"], np.float64),
            normalizer_scale=np.asarray(arrays["dse.normalizer.scale"], np.float64),
            basis_kind=kind,
            basis_synthesis=None if kind == "identity" else np.asarray(arrays["dse.basis.synthesis"], np.float64),
            standardization_kind=str(arrays["dse.basis.standardization.kind"]),
            standardization_shift=np.asarray(arrays["dse.basis.standardization.shift"], np.float64),
            standardization_scale=np.asarray(arrays["dse.basis.standardization.scale"], np.float64))


def state_dict_arrays(model: Denoiser) -> Dict[str, np.ndarray]:
    """The model's state_dict as float32 NumPy arrays."""
    return {k: v.detach().cpu().to(torch.float32).numpy() for k, v in model.state_dict().items()}


def save_npz(path: str, model: Denoiser, metadata: PolicyMetadata) -> None:
    """Writes the policy .npz of an MlpDenoiser or a DitDenoiser atomically (a temporary file beside
    it, then renamed)."""
    arrays = state_dict_arrays(model)
    arrays["dse.model"] = np.array(model.MODEL)
    arrays["dse.architecture"] = np.array(model.architecture, np.int64)
    arrays.update(metadata.to_arrays())
    directory = os.path.dirname(os.path.abspath(path))
    fd, temporary = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=directory)
    try:
        with os.fdopen(fd, "wb") as out:
            np.savez(out, **arrays)
            out.flush()
            os.fsync(out.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def load_npz(path: str) -> Tuple[Denoiser, PolicyMetadata]:
    """The network (an MlpDenoiser or a DitDenoiser as dse.model says, state_dict loaded, eval mode)
    and the rest of the policy from a policy .npz."""
    with np.load(path, allow_pickle=False) as arrays:
        kind = str(arrays["dse.model"]) if "dse.model" in arrays.files else MlpDenoiser.MODEL  # older files
        if kind not in MODELS:
            raise ValueError(f"{path}: dse.model = {kind!r}, this reader knows {sorted(MODELS)}")
        # Each class takes its hyper-parameters positionally in dse's order.
        model = MODELS[kind](*(int(v) for v in arrays["dse.architecture"]))
        model.load_state_dict({k: torch.from_numpy(arrays[k]) for k in arrays.files if not k.startswith("dse.")})
        return model.eval(), PolicyMetadata.from_arrays(arrays)


def plan(betas: Sequence[float], inference_steps: int = 10, clip: float = 4.0) -> List[Tuple[int, float, float, float, float, float]]:
    """dse's sampling plan (dse.sampling_plan): rows (t, alpha_bar, coef_x0, coef_x, coef_eps, sigma).
    inference_steps > 0: DDIM, eta 0, trailing spacing t_k = round(T - k T / n) - 1; 0: DDPM over
    every step, fixed-small variance. clip is applied by sample()."""
    ab = np.cumprod(1.0 - np.asarray(betas, np.float64))
    T = len(ab)
    n = T if inference_steps == 0 else inference_steps
    if inference_steps == 0:
        ts = list(range(T - 1, -1, -1))
    else:
        ts = [int(np.round(T - k * (T / n))) - 1 for k in range(n)]
    rows = []
    for k, t in enumerate(ts):
        t_prev = ts[k + 1] if k + 1 < len(ts) else -1
        a, a_prev = float(ab[t]), (float(ab[t_prev]) if t_prev >= 0 else 1.0)
        if inference_steps == 0:
            alpha_tilde = a / a_prev
            beta_tilde = 1.0 - alpha_tilde
            c0 = math.sqrt(a_prev) * beta_tilde / (1.0 - a)
            cx = math.sqrt(alpha_tilde) * (1.0 - a_prev) / (1.0 - a)
            sigma = math.sqrt(max((1.0 - a_prev) / (1.0 - a) * beta_tilde, 1e-20)) if t_prev >= 0 else 0.0
            rows.append((t, a, c0, cx, 0.0, sigma))
        else:
            rows.append((t, a, math.sqrt(a_prev), 0.0, math.sqrt(max(0.0, 1.0 - a_prev)), 0.0))
    return rows


@torch.no_grad()
def sample(model: Denoiser, steps, observations: torch.Tensor, initial: torch.Tensor,
           step_noise: Optional[Sequence[Optional[torch.Tensor]]] = None, clip: float = 4.0) -> torch.Tensor:
    """Runs a plan (rows of plan()) from x_T = initial (B, action_dim) float32 with the given step
    noise (one (B, action_dim) tensor or None per step), in float32 as dse does; returns the
    model-space sample (B, action_dim)."""
    f32 = lambda v: torch.tensor(v, dtype=torch.float32)  # noqa: E731
    x = initial.clone()
    for k, (t, ab, c0, cx, ce, sigma) in enumerate(steps):
        eps = model(x, torch.full((x.shape[0],), t, dtype=torch.long), observations)
        x0 = (x - f32(math.sqrt(1.0 - ab)) * eps) * f32(1.0 / math.sqrt(ab))
        if clip > 0:
            x0 = x0.clamp(f32(-clip), f32(clip))
        x_next = f32(c0) * x0 + f32(cx) * x + f32(ce) * eps
        if sigma > 0:
            x_next = x_next + f32(sigma) * step_noise[k]
        x = x_next
    return x
