"""PyTorch twins of dse's policies, and the policy .npz both sides read: train in PyTorch, compose
and sample in dse, or the other way round.

This file needs only numpy and torch, never dse itself: copy it into a PyTorch project as it is.

The policy file is a NumPy .npz whose arrays are
  the state_dict of MlpDenoiser below   "net.0.weight", "net.0.bias", "net.2.weight", ... (float32)
  the rest of the policy, under "dse."   format, architecture, horizon, dof, schedule.betas,
                                        normalizer.{kind,shift,scale}, basis.{kind,coefficients,
                                        synthesis}, basis.standardization.{kind,shift,scale}
so that PyTorch reads it without dse:
    model, meta = load_npz("policy.npz")         # or, by hand:
    arrays = numpy.load("policy.npz")
    model.load_state_dict({k: torch.from_numpy(arrays[k]) for k in arrays.files if not k.startswith("dse.")})

MlpDenoiser is dse's reference network (dse/models/mlp_denoiser.hpp) layer for layer:
    x = [a_t, emb(t), obs];  h = SiLU(Linear(h)) `depth` times;  eps = Linear(h)
with emb(t) the sinusoidal embedding, sine half first, evaluated in float64 and rounded to float32.
A policy's actions are the K * dof basis coefficients (coefficient-major) of the normalised
trajectory, standardised per coefficient; observations are the normalised initial configuration.
sample() runs dse's samplers (DDIM with trailing steps, or DDPM) in the same order of operations.
"""

import math
import os
import tempfile
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

FORMAT = 1


class MlpDenoiser(torch.nn.Module):
    """The reference MLP: x = [a_t, emb(t), obs]; depth x (Linear, SiLU); Linear to the action."""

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


def state_dict_arrays(model: MlpDenoiser) -> Dict[str, np.ndarray]:
    """The model's state_dict as float32 NumPy arrays."""
    return {k: v.detach().cpu().to(torch.float32).numpy() for k, v in model.state_dict().items()}


def save_npz(path: str, model: MlpDenoiser, metadata: PolicyMetadata) -> None:
    """Writes the policy .npz atomically (a temporary file beside it, then renamed)."""
    arrays = state_dict_arrays(model)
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


def load_npz(path: str) -> Tuple[MlpDenoiser, PolicyMetadata]:
    """The network (state_dict loaded, eval mode) and the rest of the policy from a policy .npz."""
    with np.load(path, allow_pickle=False) as arrays:
        action_dim, observation_dim, width, depth, time_embedding = (int(v) for v in arrays["dse.architecture"])
        model = MlpDenoiser(action_dim, observation_dim, width, depth, time_embedding)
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
def sample(model: MlpDenoiser, steps, observations: torch.Tensor, initial: torch.Tensor,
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
