"""dse policies to and from PyTorch: the policy .npz of dse.torch_modules (a state_dict of its
MlpDenoiser plus the rest of the policy under "dse." keys), read and written with NumPy alone, so
neither direction needs torch installed."""

import os
import tempfile

import numpy as np

from ._dse import BetaSchedule, IoError, Normalizer, ParseError, Policy, TemporalBasis

_FORMAT = 1  # dse.torch_modules.FORMAT (that module imports torch, this one must not)


def _state_dict(policy: Policy):
    """dse's flat parameter vector as torch_modules.MlpDenoiser's state_dict: per linear layer
    net.{2l}.weight (out x in) then net.{2l}.bias, in dse's order."""
    a = policy.architecture
    flat = policy.parameters
    arrays, offset = {}, 0
    inputs = a["action_dim"] + a["time_embedding"] + a["observation_dim"]
    for layer in range(a["depth"] + 1):
        outputs = a["action_dim"] if layer == a["depth"] else a["width"]
        for name, shape in (("weight", (outputs, inputs)), ("bias", (outputs,))):
            size = int(np.prod(shape))
            arrays[f"net.{2 * layer}.{name}"] = flat[offset:offset + size].reshape(shape).copy()
            offset += size
        inputs = outputs
    assert offset == flat.size
    return arrays


def export_torch(policy: Policy, path: str) -> None:
    """Writes `policy` as a policy .npz that dse.torch_modules.load_npz (or numpy.load and
    MlpDenoiser.load_state_dict) reads; atomically."""
    a = policy.architecture
    basis = policy.basis
    standardization = basis.standardization
    arrays = _state_dict(policy)
    arrays.update({
        "dse.format": np.array(_FORMAT, np.int64),
        "dse.architecture": np.array([a["action_dim"], a["observation_dim"], a["width"], a["depth"],
                                      a["time_embedding"]], np.int64),
        "dse.horizon": np.array(policy.horizon, np.int64),
        "dse.dof": np.array(policy.dof, np.int64),
        "dse.schedule.betas": policy.schedule.betas,
        "dse.normalizer.kind": np.array(policy.normalizer.kind),
        "dse.normalizer.shift": policy.normalizer.shift,
        "dse.normalizer.scale": policy.normalizer.scale,
        "dse.basis.kind": np.array(basis.kind),
        "dse.basis.coefficients": np.array(basis.num_coefficients, np.int64),
        "dse.basis.synthesis": np.asarray(basis.synthesis),
        "dse.basis.standardization.kind": np.array(standardization.kind if standardization else "identity"),
        "dse.basis.standardization.shift": standardization.shift if standardization else np.zeros(0),
        "dse.basis.standardization.scale": standardization.scale if standardization else np.zeros(0),
    })
    # The same atomic write as torch_modules.save_npz: that module imports torch and must stand
    # alone in a PyTorch project, this one must not need torch, so neither can call the other.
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


def import_torch(path: str) -> Policy:
    """The dse.Policy of a policy .npz written by dse.torch_modules.save_npz or export_torch.
    dse.ParseError naming the file and the key for a missing or malformed entry; dse.IoError
    (also an OSError) if the file cannot be read."""
    try:
        arrays = np.load(path, allow_pickle=False)
    except OSError as e:
        raise IoError(f"{path}: cannot be read ({e.strerror or e})") from None
    except Exception as e:  # not a zip / npz
        raise ParseError(f"{path}: not a NumPy .npz file ({e})") from None

    def get(key):
        if key not in arrays.files:
            raise ParseError(f"{path}: no array '{key}' (not a dse policy .npz)")
        return arrays[key]

    with arrays:
        fmt = int(get("dse.format"))
        if fmt != _FORMAT:
            raise ParseError(f"{path}: dse.format = {fmt}, this reader knows {_FORMAT}")
        architecture = [int(v) for v in get("dse.architecture")]
        if len(architecture) != 5:
            raise ParseError(f"{path}: dse.architecture has {len(architecture)} entries, expected 5")
        action_dim, observation_dim, width, depth, time_embedding = architecture
        horizon, dof = int(get("dse.horizon")), int(get("dse.dof"))
        parts, inputs = [], action_dim + time_embedding + observation_dim
        for layer in range(depth + 1):
            outputs = action_dim if layer == depth else width
            for name, shape in (("weight", (outputs, inputs)), ("bias", (outputs,))):
                key = f"net.{2 * layer}.{name}"
                value = get(key)
                if value.shape != shape:
                    raise ParseError(f"{path}: {key} has shape {value.shape}, the architecture needs {shape}")
                parts.append(np.asarray(value, np.float32).ravel())
            inputs = outputs
        parameters = np.concatenate(parts)
        schedule = BetaSchedule([float(b) for b in get("dse.schedule.betas")])
        normalizer = Normalizer(str(get("dse.normalizer.kind")), get("dse.normalizer.shift"),
                                get("dse.normalizer.scale"))
        kind, coefficients = str(get("dse.basis.kind")), int(get("dse.basis.coefficients"))
        basis = TemporalBasis.make(kind, horizon, coefficients)
        shift, scale = get("dse.basis.standardization.shift"), get("dse.basis.standardization.scale")
        if scale.size:
            basis = basis.with_standardization(Normalizer(str(get("dse.basis.standardization.kind")), shift, scale))
        synthesis = get("dse.basis.synthesis")
        if synthesis.shape != basis.synthesis.shape or not np.allclose(synthesis, basis.synthesis, rtol=0, atol=1e-12):
            raise ParseError(f"{path}: dse.basis.synthesis is not the {kind} basis of {coefficients} coefficients "
                             f"over {horizon} waypoints")
    return Policy.from_parameters(
        {"action_dim": action_dim, "observation_dim": observation_dim, "width": width, "depth": depth,
         "time_embedding": time_embedding}, parameters, schedule, normalizer, horizon, dof, basis)
