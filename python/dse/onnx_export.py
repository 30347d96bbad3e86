"""dse policies as ONNX graphs (docs/onnx.md): a dse.Policy or a dse.ComposedPolicy of them, either
the network alone (kind="network": eps of the whole composition for model-space (x_t, t, obs)) or
the whole sampler unrolled (kind="sampler": start configurations and the noise tape -> joint
trajectories in radians, with the x0 clipping, the basis decoding and the de-normalisation), for
ONNX Runtime or TensorRT. The graph is built from the policy's weights with onnx.helper (Debian:
python3-onnx), opset 17; torch is not needed. The exporter is export_onnx below; the command line
is python3 -m dse.export_onnx.

What the graphs compute is dse's sampler, step for step (dse/diffusion/sampling_plan.hpp), in
float32 throughout:
  obs     = (start - shift) / scale                              the normaliser, per joint
  eps(x)  = sum_g sum_{i in g} w_i MLP_i(x, t, obs)              members of one architecture stacked
  x0      = clip((x - sqrt(1 - abar_t) eps) * (1 / sqrt(abar_t)), -clip, clip)
  x       = coef_x0 x0 + coef_x x + coef_eps eps + sigma z_k     zero terms left out (exact)
  traj    = (Phi (x * std_scale + std_shift)) * scale + shift    per coefficient, then per joint
The members' first layer is split as dse's fused composition splits it
(dse/models/fused_mlp_composition.hpp): obs W0o^T once per graph, b0 + W0e emb(t) a constant of
each unrolled step (evaluated in float64 and rounded once), the output layer scaled by w_i. So the
graph is dse's function to float32 rounding, not the same bits; members of weight 0 are left out,
as dse leaves them out.

Not exported: DiT policies (dse.DitPolicy) and the sampler's correctors and linear constraints
(dse.InvalidArgument for a DitPolicy). dse raises NumericalError on a non-finite sample; a graph
cannot raise, so check its output."""

import json
import os
import tempfile

import numpy as np

from ._dse import ComposedPolicy, DitPolicy, InvalidArgument, IoError, Policy, __version__, sampling_plan
from .torch_interop import _state_dict

OPSET = 17       # the newest that python3-onnx 1.12 (Debian 12) knows; ONNX Runtime and TensorRT 8.6+ run it
IR_VERSION = 8   # onnx 1.12's
KINDS = ("sampler", "network")

_FLOAT = np.float32


def _onnx():
    try:
        import onnx
        import onnx.checker
        import onnx.helper
        import onnx.numpy_helper
    except ImportError:
        raise ImportError("dse.export_onnx needs the onnx package (Debian: apt-get install python3-onnx)") from None
    return onnx


def _members(policy):
    """[(name, dse.Policy, weight)] of a Policy or a ComposedPolicy, in member order."""
    if isinstance(policy, ComposedPolicy):
        return list(zip(policy.names, policy.members, (float(w) for w in policy.weights)))
    if isinstance(policy, Policy):
        return [("policy", policy, 1.0)]
    if isinstance(policy, DitPolicy):
        raise InvalidArgument("export_onnx: a dse.DitPolicy is not exported to ONNX (only MLP policies, dse.Policy, "
                              "and compositions of them)")
    raise InvalidArgument(f"export_onnx: a {type(policy).__name__} is neither a dse.Policy nor a dse.ComposedPolicy")


def _time_embedding(t, size):
    """emb(t) of dse/models/layers/time_embedding.hpp: sine half first, in float64, rounded once."""
    half = size // 2
    freqs = np.exp(-(np.log(10000.0) / half) * np.arange(half, dtype=np.float64))
    angles = np.asarray(t, np.float64)[..., None] * freqs
    return np.concatenate([np.sin(angles), np.cos(angles)], axis=-1).astype(_FLOAT)


class _Group:
    """Members of one architecture (width, depth, time_embedding), their weights stacked on a
    leading axis of N members: first layer split into the action, time and observation columns,
    the output layer scaled by the member's weight (dse's fused composition)."""

    def __init__(self, members):
        first = members[0][1]
        a = first.architecture
        self.width, self.depth, self.embedding = a["width"], a["depth"], a["time_embedding"]
        self.action_dim, self.observation_dim = a["action_dim"], a["observation_dim"]
        dicts = [_state_dict(p, "mlp") for _, p, _ in members]
        A, E = self.action_dim, self.embedding
        w0 = [d["net.0.weight"] for d in dicts]                              # W x (A + E + O)
        self.w0a = np.stack([w[:, :A].T for w in w0])                        # N x A x W
        self.w0e = np.stack([w[:, A:A + E] for w in w0])                     # N x W x E (float64 use)
        self.w0o = np.stack([w[:, A + E:].T for w in w0])                    # N x O x W
        self.b0 = np.stack([d["net.0.bias"] for d in dicts])                 # N x W
        self.hidden = [(np.stack([d[f"net.{2 * l}.weight"].T for d in dicts]),          # N x W x W
                        np.stack([d[f"net.{2 * l}.bias"] for d in dicts])[:, None, :])  # N x 1 x W
                       for l in range(1, self.depth)]
        out = f"net.{2 * self.depth}"
        self.w_out = np.stack([(_FLOAT(w) * d[f"{out}.weight"]).T for (_, _, w), d in zip(members, dicts)])
        self.b_out = sum(np.float64(w) * d[f"{out}.bias"].astype(np.float64) for (_, _, w), d in zip(members, dicts))

    def time_term(self, t):
        """b0 + W0e emb(t) for one step t: N x 1 x W, evaluated in float64 and rounded once."""
        emb = _time_embedding(t, self.embedding).astype(np.float64)
        return (self.b0.astype(np.float64) + self.w0e.astype(np.float64) @ emb)[:, None, :].astype(_FLOAT)


class _Builder:
    """The nodes and initializers of one graph, with unique names."""

    def __init__(self, onnx):
        self.onnx, self.helper, self.numpy_helper = onnx, onnx.helper, onnx.numpy_helper
        self.nodes, self.initializers, self._used = [], [], set()

    def _name(self, hint):
        name, n = hint, 1
        while name in self._used:
            n += 1
            name = f"{hint}_{n}"
        self._used.add(name)
        return name

    def const(self, hint, value, dtype=_FLOAT):
        name = self._name(hint)
        self.initializers.append(self.numpy_helper.from_array(np.array(value, dtype, order="C"), name))
        return name

    def op(self, op_type, inputs, hint, outputs=None, **attributes):
        out = outputs or [self._name(hint)]
        self.nodes.append(self.helper.make_node(op_type, inputs, out, name=self._name(f"{hint}/{op_type}"),
                                                **attributes))
        return out[0]

    def scaled(self, x, value, hint):
        """x * value, or x itself for value 1 (exact either way)."""
        f = _FLOAT(value)
        return x if f == 1 else self.op("Mul", [x, self.const(f"{hint}_coef", f)], hint)


class _Network:
    """The composition's eps as graph nodes: one group per architecture, its members stacked."""

    def __init__(self, b, members):
        self.b = b
        groups = {}
        for m in members:
            a = m[1].architecture
            groups.setdefault((a["width"], a["depth"], a["time_embedding"]), []).append(m)
        self.groups = [_Group(g) for g in groups.values()]
        self.names = []  # per group: its initializers' names
        for i, g in enumerate(self.groups):
            p = f"group{i}"
            self.names.append({
                "w0a": b.const(f"{p}.w0a", g.w0a),
                "w0o": b.const(f"{p}.w0o", g.w0o) if g.observation_dim else None,
                "hidden": [(b.const(f"{p}.w{l + 1}", w), b.const(f"{p}.b{l + 1}", bias))
                           for l, (w, bias) in enumerate(g.hidden)],
                "w_out": b.const(f"{p}.w_out", g.w_out),
            })
        bias = sum(g.b_out for g in self.groups)
        self.bias = b.const("eps_bias", bias.astype(_FLOAT))
        self.axis0 = b.const("axis0", [0], np.int64)

    def observation_terms(self, obs):
        """obs W0o^T per group (N x B x W), or None without observations: once per graph."""
        return [self.b.op("MatMul", [obs, n["w0o"]], f"group{i}/obs_term") if n["w0o"] else None
                for i, n in enumerate(self.names)]

    def eps(self, x, obs_terms, time_terms, hint, output=None):
        """eps (B x A) for the state x; time_terms[g]: b0 + W0e emb(t), N x 1 x W or N x B x W."""
        b, total = self.b, None
        for i, (n, obs_term, time_term) in enumerate(zip(self.names, obs_terms, time_terms)):
            p = f"{hint}/group{i}"
            pre = b.op("MatMul", [x, n["w0a"]], f"{p}/layer0")
            if obs_term:
                pre = b.op("Add", [obs_term, pre], f"{p}/layer0")
            pre = b.op("Add", [pre, time_term], f"{p}/layer0")
            h = self.silu(pre, f"{p}/layer0")
            for l, (w, bias) in enumerate(n["hidden"]):
                pre = b.op("Add", [b.op("MatMul", [h, w], f"{p}/layer{l + 1}"), bias], f"{p}/layer{l + 1}")
                h = self.silu(pre, f"{p}/layer{l + 1}")
            terms = b.op("MatMul", [h, n["w_out"]], f"{p}/out")                    # N x B x A
            term = b.op("ReduceSum", [terms, self.axis0], f"{p}/out", keepdims=0)  # the members' sum
            total = term if total is None else b.op("Add", [total, term], f"{hint}/sum")
        return b.op("Add", [total, self.bias], f"{hint}/eps", outputs=[output] if output else None)

    def silu(self, x, hint):
        return self.b.op("Mul", [x, self.b.op("Sigmoid", [x], hint)], f"{hint}/silu")


def _check_members(members):
    first = members[0][1]
    dof, O = first.dof, first.observation_dim
    if O not in (0, dof):
        raise InvalidArgument(f"export_onnx: observation_dim = {O}, expected the policy's dof = {dof} or 0")
    live = [m for m in members if m[2] != 0.0]
    if not live:
        raise InvalidArgument("export_onnx: every member's weight is 0")
    return first, live


def _value_info(onnx, name, elem, shape, doc):
    info = onnx.helper.make_tensor_value_info(name, getattr(onnx.TensorProto, elem), shape)
    info.doc_string = doc
    return info


def _network_graph(b, onnx, net, first, B, metadata):
    """kind="network": (x_t, t, observation) -> eps; returns (inputs, outputs, doc)."""
    A, O, T = first.action_dim, first.observation_dim, first.num_train_steps
    inputs = [_value_info(onnx, "x_t", "FLOAT", [B, A],
                          "model-space state: normalised, standardised basis coefficients, coefficient-major"),
              _value_info(onnx, "t", "INT64", [B], f"diffusion step of each row, 0 <= t < {T}")]
    if O:
        inputs.append(_value_info(onnx, "observation", "FLOAT", [B, O],
                                  "normalised start configuration, (q - normalizer shift) / scale"))
    obs_terms = net.observation_terms("observation") if O else [None] * len(net.groups)
    time_terms = []
    for i, g in enumerate(net.groups):
        table = b.const(f"group{i}.time_embedding", _time_embedding(np.arange(T), g.embedding))   # T x E
        emb = b.op("Gather", [table, "t"], f"group{i}/time", axis=0)                              # B x E
        w0e = b.const(f"group{i}.w0e", np.transpose(g.w0e, (0, 2, 1)))                            # N x E x W
        term = b.op("MatMul", [emb, w0e], f"group{i}/time")                                       # N x B x W
        time_terms.append(b.op("Add", [term, b.const(f"group{i}.b0", g.b0[:, None, :])], f"group{i}/time"))
    net.eps("x_t", obs_terms, time_terms, "net", output="eps")
    outputs = [_value_info(onnx, "eps", "FLOAT", [B, A], "the composition's predicted noise")]
    basis = first.basis
    st = basis.standardization
    metadata.update({
        "dse.alpha_bars": first.schedule.alpha_bars.tolist(),
        "dse.basis.kind": basis.kind, "dse.basis.synthesis": np.asarray(basis.synthesis).tolist(),
        "dse.basis.standardization.shift": st.shift.tolist() if st else [],
        "dse.basis.standardization.scale": st.scale.tolist() if st else [],
    })
    return inputs, outputs, "dse: the composition's noise prediction eps(x_t, t, observation) in model space"


def _sampler_graph(b, onnx, net, first, B, metadata, inference_steps, clip):
    """kind="sampler": (start, initial_noise[, step_noise]) -> (trajectory, actions), the plan
    unrolled; returns (inputs, outputs, doc)."""
    H, dof, A, O = first.horizon, first.dof, first.action_dim, first.observation_dim
    plan = sampling_plan(first.schedule, inference_steps=inference_steps, clip=clip)  # InvalidArgument on bad values
    stochastic = [k for k, s in enumerate(plan.steps) if s.is_stochastic]
    inputs = []
    if O:
        inputs.append(_value_info(onnx, "start", "FLOAT", [B, dof], "start configurations [rad]"))
    inputs.append(_value_info(onnx, "initial_noise", "FLOAT", [B, A], "x_T: standard normal, dse.NoiseTape.initial"))
    if stochastic:
        inputs.append(_value_info(onnx, "step_noise", "FLOAT", [len(stochastic), B, A],
                                  "z of each stochastic step in order: dse.NoiseTape.step_noise(k)"))
    obs_terms = [None] * len(net.groups)
    if O:
        shift = b.const("normalizer.shift", first.normalizer.shift)
        scale = b.const("normalizer.scale", first.normalizer.scale)
        obs = b.op("Div", [b.op("Sub", ["start", shift], "normalize"), scale], "normalize")
        obs_terms = net.observation_terms(obs)
    lo_hi = (b.const("clip.lower", plan.clip[0]), b.const("clip.upper", plan.clip[1])) if plan.clip else None

    x = "initial_noise"
    for k, step in enumerate(plan.steps):
        p = f"step{k}"
        time_terms = [b.const(f"{p}.group{i}.time_term", g.time_term(step.t)) for i, g in enumerate(net.groups)]
        eps = net.eps(x, obs_terms, time_terms, p)
        # x0 = (x - sqrt(1 - abar) eps) * (1 / sqrt(abar)), clipped; x = c0 x0 + cx x + ce eps + sigma z.
        ab = step.alpha_bar
        x0 = b.op("Sub", [x, b.op("Mul", [eps, b.const(f"{p}.sqrt_one_minus_alpha_bar", np.sqrt(1.0 - ab))],
                                  f"{p}/x0")], f"{p}/x0")
        x0 = b.op("Mul", [x0, b.const(f"{p}.inv_sqrt_alpha_bar", 1.0 / np.sqrt(ab))], f"{p}/x0")
        if lo_hi:
            x0 = b.op("Clip", [x0, *lo_hi], f"{p}/x0")
        terms = [b.scaled(v, c, f"{p}/{what}") for v, c, what in
                 ((x0, step.coef_x0, "x0"), (x, step.coef_x, "x"), (eps, step.coef_eps, "eps")) if c != 0.0]
        if step.is_stochastic:
            z = b.op("Gather", ["step_noise", b.const(f"{p}.noise_index", stochastic.index(k), np.int64)],
                     f"{p}/z", axis=0)
            terms.append(b.scaled(z, step.sigma, f"{p}/z"))
        x = terms[0]
        for term in terms[1:]:
            x = b.op("Add", [x, term], f"{p}/update")

    # Decoding: destandardise per coefficient, synthesise the waypoints, denormalise per joint.
    c = b.op("Identity", [x], "actions", outputs=["actions"])
    basis = first.basis
    if basis.standardization:
        st = basis.standardization
        c = b.op("Add", [b.op("Mul", [c, b.const("standardization.scale", st.scale)], "destandardize"),
                         b.const("standardization.shift", st.shift)], "destandardize")
    c = b.op("Reshape", [c, b.const("coefficients_shape", [0, basis.num_coefficients, dof], np.int64)], "decode")
    if basis.kind != "identity":
        c = b.op("MatMul", [b.const("basis.synthesis", basis.synthesis), c], "decode")  # (H x K)(B x K x dof)
    shift = b.const("denormalize.shift", first.normalizer.shift)
    scale = b.const("denormalize.scale", first.normalizer.scale)
    b.op("Add", [b.op("Mul", [c, scale], "denormalize"), shift], "denormalize", outputs=["trajectory"])
    outputs = [_value_info(onnx, "trajectory", "FLOAT", [B, H, dof], "joint trajectories [rad]"),
               _value_info(onnx, "actions", "FLOAT", [B, A],
                           "the model-space sample before decoding (dse Policy.sample_actions)")]
    metadata.update({
        "dse.inference_steps": inference_steps, "dse.clip": clip,
        "dse.timesteps": [s.t for s in plan.steps], "dse.stochastic_steps": stochastic,
    })
    sampler = "DDPM" if inference_steps == 0 else f"DDIM-{inference_steps}"
    return inputs, outputs, f"dse: the {sampler} sampler unrolled, " + (f"x0 clipped to +-{clip:g}" if clip
                                                                          else "x0 not clipped")


def build_model(policy, kind="sampler", *, inference_steps=10, clip=4.0, batch=None):
    """The onnx.ModelProto that export_onnx writes (same arguments), checked by onnx.checker."""
    if kind not in KINDS:
        raise InvalidArgument(f"export_onnx: kind = {kind!r} is not one of {', '.join(map(repr, KINDS))}")
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1):
        raise InvalidArgument(f"export_onnx: batch = {batch!r} is not a positive integer (or None: dynamic)")
    members = _members(policy)
    first, live = _check_members(members)
    onnx = _onnx()
    helper = onnx.helper
    b = _Builder(onnx)
    B = "batch" if batch is None else int(batch)
    net = _Network(b, live)
    metadata = {
        "dse.kind": kind, "dse.version": __version__, "dse.horizon": first.horizon, "dse.dof": first.dof,
        "dse.action_dim": first.action_dim, "dse.observation_dim": first.observation_dim,
        "dse.num_train_steps": first.num_train_steps,
        "dse.members": [name for name, _, _ in members], "dse.weights": [w for _, _, w in members],
        "dse.normalizer.shift": first.normalizer.shift.tolist(), "dse.normalizer.scale": first.normalizer.scale.tolist(),
    }
    if kind == "network":
        inputs, outputs, doc = _network_graph(b, onnx, net, first, B, metadata)
    else:
        inputs, outputs, doc = _sampler_graph(b, onnx, net, first, B, metadata, inference_steps, clip)
    graph = helper.make_graph(b.nodes, f"dse_{kind}", inputs, outputs, initializer=b.initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="dse",
                              producer_version=__version__, doc_string=doc)
    model.ir_version = IR_VERSION
    helper.set_model_props(model, {k: v if isinstance(v, str) else json.dumps(v) for k, v in metadata.items()})
    onnx.checker.check_model(model, full_check=True)
    return model


def export_onnx(policy, path, kind="sampler", *, inference_steps=10, clip=4.0, batch=None):
    """Writes a dse.Policy or dse.ComposedPolicy as an ONNX graph (opset 17), atomically (a temporary
    file beside `path`, then renamed); returns the onnx.ModelProto. kind "sampler": the sampler of
    dse's Policy.sample(start, inference_steps=, clip=) unrolled, inputs start (batch, dof) [rad],
    initial_noise (batch, action_dim) and, for DDPM (inference_steps=0), step_noise (steps, batch,
    action_dim); outputs trajectory (batch, horizon, dof) [rad] and actions. kind "network": eps of
    the composition for x_t (batch, action_dim), t (batch,) int64 and observation (batch, dof)
    normalised. batch: None for a dynamic batch, or a fixed size. All float32; docs/onnx.md.
    dse.InvalidArgument for a DitPolicy, another object, a bad kind, batch, inference_steps or
    clip; dse.IoError if the file cannot be written; ImportError without python3-onnx."""
    model = build_model(policy, kind, inference_steps=inference_steps, clip=clip, batch=batch)
    data = model.SerializeToString()
    target = os.path.abspath(os.fspath(path))
    temporary = None
    try:
        fd, temporary = tempfile.mkstemp(prefix=".tmp-", suffix=".onnx", dir=os.path.dirname(target))
        with os.fdopen(fd, "wb") as out:
            os.fchmod(out.fileno(), 0o644)  # mkstemp's 0600 is for secrets: a model file is read by others
            out.write(data)
            out.flush()
            os.fsync(out.fileno())
        os.replace(temporary, target)
    except BaseException as e:
        if temporary and os.path.exists(temporary):
            os.unlink(temporary)
        if isinstance(e, OSError):
            raise IoError(f"{os.fspath(path)}: cannot be written ({e.strerror or e})") from None
        raise
    return model
