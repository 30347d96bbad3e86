"""dse policies to and from PyTorch: the policy .npz of dse.torch_modules (a state_dict of its
MlpDenoiser or DitDenoiser plus the rest of the policy under "dse." keys; the layout is in that
module's docstring), read and written with NumPy alone, so neither direction needs torch installed.
dse.Policy is the "mlp" model of the file, dse.DitPolicy the "dit" one."""

import os
import tempfile

import numpy as np

from ._dse import BetaSchedule, DitPolicy, InvalidArgument, IoError, Normalizer, ParseError, Policy, TemporalBasis

_FORMAT = 1  # dse.torch_modules.FORMAT (that module imports torch, this one must not)

# dse.model -> the policy class and its architecture's fields in dse's order (the C++
# Architecture::kFieldNames, which is also the order of Policy.architecture's keys).
_MODELS = {
    "mlp": (Policy, ("action_dim", "observation_dim", "width", "depth", "time_embedding")),
    "dit": (DitPolicy, ("horizon", "dof", "observation_dim", "hidden", "depth", "heads", "mlp_ratio",
                        "time_embedding")),
}
_DEFAULT_MODEL = "mlp"  # files written before dse.model existed hold MLPs


def _linear(prefix, outputs, inputs, bias=True):
    """The state_dict entries of one torch.nn.Linear, in dse's order: weight (out x in), then bias."""
    return [(f"{prefix}.weight", (outputs, inputs))] + ([(f"{prefix}.bias", (outputs,))] if bias else [])


def _layout(model, a):
    """[(state_dict key, shape)] of torch_modules' network for the architecture dict `a`, in the order
    of dse's flat parameter vector (dse/models/mlp_denoiser.hpp, dse/models/dit_denoiser.hpp)."""
    entries = []
    if model == "mlp":
        inputs = a["action_dim"] + a["time_embedding"] + a["observation_dim"]
        for layer in range(a["depth"] + 1):
            outputs = a["action_dim"] if layer == a["depth"] else a["width"]
            entries += _linear(f"net.{2 * layer}", outputs, inputs)
            inputs = outputs
        return entries
    c, dof, r = a["hidden"], a["dof"], a["mlp_ratio"] * a["hidden"]
    entries += _linear("x_embedder", c, dof)
    entries += _linear("t_embedder.0", c, a["time_embedding"]) + _linear("t_embedder.2", c, c)
    entries += _linear("o_embedder", c, a["observation_dim"], bias=False)
    for block in range(a["depth"]):
        for name, outputs, inputs in (("attn.qkv", 3 * c, c), ("attn.proj", c, c), ("mlp.fc1", r, c),
                                      ("mlp.fc2", c, r), ("adaLN_modulation.1", 6 * c, c)):
            entries += _linear(f"blocks.{block}.{name}", outputs, inputs)
    return entries + _linear("final_layer.linear", dof, c) + _linear("final_layer.adaLN_modulation.1", 2 * c, c)


def _model_of(policy):
    for model, (cls, _) in _MODELS.items():
        if isinstance(policy, cls):
            return model
    raise TypeError(f"export_torch: a {type(policy).__name__} is neither a dse.Policy nor a dse.DitPolicy")


def _state_dict(policy, model):
    """dse's flat parameter vector as the state_dict of torch_modules' network (see _layout)."""
    flat = policy.parameters
    arrays, offset = {}, 0
    for key, shape in _layout(model, policy.architecture):
        size = int(np.prod(shape))
        arrays[key] = flat[offset:offset + size].reshape(shape).copy()
        offset += size
    assert offset == flat.size
    return arrays


def export_torch(policy, path: str) -> None:
    """Writes a dse.Policy or dse.DitPolicy as a policy .npz that dse.torch_modules.load_npz (or
    numpy.load and the network's load_state_dict) reads; atomically."""
    model = _model_of(policy)
    a = policy.architecture
    basis = policy.basis
    standardization = basis.standardization
    arrays = _state_dict(policy, model)
    arrays.update({
        "dse.format": np.array(_FORMAT, np.int64),
        "dse.model": np.array(model),
        "dse.architecture": np.array([a[name] for name in _MODELS[model][1]], np.int64),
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


def import_torch(path: str):
    """The dse.Policy ("mlp") or dse.DitPolicy ("dit"), as the file's dse.model says, of a policy .npz
    written by dse.torch_modules.save_npz or export_torch. dse.ParseError naming the file and the key
    for a missing or malformed entry (and naming the file for a policy dse rejects); dse.IoError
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
        model = str(get("dse.model")) if "dse.model" in arrays.files else _DEFAULT_MODEL
        if model not in _MODELS:
            raise ParseError(f"{path}: dse.model = '{model}' is not one of " +
                             ", ".join(f"'{m}'" for m in _MODELS))
        cls, fields = _MODELS[model]
        values = [int(v) for v in np.atleast_1d(get("dse.architecture"))]
        if len(values) != len(fields):
            raise ParseError(f"{path}: dse.architecture has {len(values)} entries, the {model} model has "
                             f"{len(fields)} ({', '.join(fields)})")
        architecture = dict(zip(fields, values))
        horizon, dof = int(get("dse.horizon")), int(get("dse.dof"))
        parts = []
        for key, shape in _layout(model, architecture):
            value = get(key)
            if value.shape != shape:
                raise ParseError(f"{path}: {key} has shape {value.shape}, the architecture needs {shape}")
            parts.append(np.asarray(value, np.float32).ravel())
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
    try:
        return cls.from_parameters(architecture, parameters, schedule, normalizer, horizon, dof, basis)
    except InvalidArgument as e:  # an invalid architecture, or one that does not fit the policy's shapes
        raise ParseError(f"{path}: {e}") from None
