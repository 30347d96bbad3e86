"""The PyTorch policy .npz read and written by NumPy alone (no torch needed): export and import
are exact inverses and the file carries the state_dict names of torch_modules.MlpDenoiser."""

import numpy as np
import pytest

import dse


def test_export_import_round_trip_is_bit_identical(tmp_path, circle_policy, circle):
    path = tmp_path / "circle.npz"
    dse.export_torch(circle_policy, str(path))
    with np.load(path) as arrays:
        names = sorted(k for k in arrays.files if not k.startswith("dse."))
        assert names == ["net.0.bias", "net.0.weight", "net.2.bias", "net.2.weight", "net.4.bias", "net.4.weight"]
        assert arrays["net.0.weight"].shape == (48, 84 + 64 + 7) and arrays["net.0.weight"].dtype == np.float32
        assert arrays["net.4.weight"].shape == (84, 48)
        # dse's flat vector is each layer's weight (row-major) then its bias.
        np.testing.assert_array_equal(arrays["net.0.weight"].ravel(), circle_policy.parameters[:48 * 155])
    imported = dse.import_torch(str(path))
    assert imported.parameters.tobytes() == circle_policy.parameters.tobytes()
    assert imported.normalizer == circle_policy.normalizer and imported.basis == circle_policy.basis
    assert imported.schedule == circle_policy.schedule
    obs = circle.observations[:3]
    assert imported.sample(obs, seed=1).tobytes() == circle_policy.sample(obs, seed=1).tobytes()


def test_import_errors_name_the_file_and_key(tmp_path, circle_policy):
    path = tmp_path / "broken.npz"
    dse.export_torch(circle_policy, str(path))
    with np.load(path) as arrays:
        kept = {k: arrays[k] for k in arrays.files if k != "net.2.bias"}
    np.savez(path, **kept)
    with pytest.raises(dse.ParseError, match=r"broken\.npz: no array 'net\.2\.bias'"):
        dse.import_torch(str(path))
    with pytest.raises(dse.IoError, match="absent.npz"):
        dse.import_torch(str(tmp_path / "absent.npz"))
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(dse.ParseError, match="text.npz"):
        dse.import_torch(str(tmp_path / "text.npz"))


# ---- The DiT's file (dse.DitPolicy, torch_modules.DitDenoiser) ------------------------------------

DIT = dict(horizon=12, dof=7, observation_dim=7, hidden=16, depth=2, heads=2, mlp_ratio=3, time_embedding=8)


def dit_parameter_count(a):
    """DitArchitecture::numParameters (dse/models/dit_architecture.hpp)."""
    c, r = a["hidden"], a["mlp_ratio"] * a["hidden"]
    block = 3 * c * (c + 1) + c * (c + 1) + r * (c + 1) + c * (r + 1) + 6 * c * (c + 1)
    return (c * (a["dof"] + 1) + c * (a["time_embedding"] + 1) + c * (c + 1) + c * a["observation_dim"]
            + a["depth"] * block + a["dof"] * (c + 1) + 2 * c * (c + 1))


@pytest.fixture(scope="module")
def dit_policy(normalizer, basis, schedule):
    parameters = (0.3 * np.random.default_rng(8).standard_normal(dit_parameter_count(DIT))).astype(np.float32)
    return dse.DitPolicy.from_parameters(DIT, parameters, schedule, normalizer, 32, 7, basis)


def test_dit_export_import_round_trip_is_bit_identical(tmp_path, dit_policy, circle):
    assert list(dit_policy.architecture) == list(DIT)  # the order of dse.architecture in the file
    assert dit_policy.architecture == DIT and dit_policy.parameters.size == dit_parameter_count(DIT) == 9959
    assert (dit_policy.horizon, dit_policy.dof, dit_policy.action_dim, dit_policy.observation_dim) == (32, 7, 84, 7)
    path = tmp_path / "dit.npz"
    dse.export_torch(dit_policy, str(path))
    with np.load(path) as arrays:
        assert str(arrays["dse.model"]) == "dit"
        assert arrays["dse.architecture"].tolist() == list(DIT.values())
        names = [k for k in arrays.files if not k.startswith("dse.")]
        block = [f"blocks.0.{m}.{p}" for m in ("attn.qkv", "attn.proj", "mlp.fc1", "mlp.fc2", "adaLN_modulation.1")
                 for p in ("weight", "bias")]
        assert names == (["x_embedder.weight", "x_embedder.bias", "t_embedder.0.weight", "t_embedder.0.bias",
                          "t_embedder.2.weight", "t_embedder.2.bias", "o_embedder.weight"] + block +
                         [n.replace("blocks.0", "blocks.1") for n in block] +
                         ["final_layer.linear.weight", "final_layer.linear.bias",
                          "final_layer.adaLN_modulation.1.weight", "final_layer.adaLN_modulation.1.bias"])
        shapes = {k: arrays[k].shape for k in names}
        assert shapes["x_embedder.weight"] == (16, 7) and shapes["t_embedder.0.weight"] == (16, 8)
        assert shapes["blocks.1.attn.qkv.weight"] == (48, 16) and shapes["blocks.1.mlp.fc1.weight"] == (48, 16)
        assert shapes["blocks.1.mlp.fc2.weight"] == (16, 48) and shapes["blocks.1.adaLN_modulation.1.bias"] == (96,)
        assert shapes["final_layer.linear.weight"] == (7, 16)
        assert shapes["final_layer.adaLN_modulation.1.weight"] == (32, 16)
        # dse's flat vector is each layer's weight (row-major) then its bias, in the order above.
        flat = np.concatenate([arrays[k].ravel() for k in names])
        assert all(arrays[k].dtype == np.float32 for k in names)
    assert flat.tobytes() == dit_policy.parameters.tobytes()
    imported = dse.import_torch(str(path))
    assert isinstance(imported, dse.DitPolicy) and imported.architecture == DIT
    assert imported.parameters.tobytes() == dit_policy.parameters.tobytes()
    assert imported.normalizer == dit_policy.normalizer and imported.basis == dit_policy.basis
    assert imported.schedule == dit_policy.schedule
    obs = circle.observations[:3]
    assert imported.sample(obs, seed=1).tobytes() == dit_policy.sample(obs, seed=1).tobytes()


def test_dit_policy_file_round_trip(tmp_path, dit_policy, circle):
    path = tmp_path / "dit.dsepol"
    dit_policy.save(path)
    loaded = dse.DitPolicy.load(path)
    assert loaded.architecture == DIT and loaded.parameters.tobytes() == dit_policy.parameters.tobytes()
    assert loaded.normalizer == dit_policy.normalizer and loaded.basis == dit_policy.basis
    assert loaded.schedule == dit_policy.schedule
    assert repr(loaded) == repr(dit_policy)
    assert repr(loaded).startswith("dse.DitPolicy(dit(horizon 12, dof 7, observation_dim 7, hidden 16, depth 2, "
                                   "heads 2, mlp_ratio 3, time_embedding 8), horizon 32, dof 7, dct K 12")
    obs = circle.observations[:4]
    samples = loaded.sample(obs, seed=6)
    assert samples.shape == (4, 32, 7) and samples.tobytes() == dit_policy.sample(obs, seed=6).tobytes()
    actions = loaded.sample_actions(obs, seed=6)
    assert actions.shape == (4, 84) and actions.dtype == np.float32
    # The file says which model it holds: the MLP's class does not read it.
    with pytest.raises(dse.ParseError, match="dit"):
        dse.Policy.load(path)


def test_file_without_dse_model_is_an_mlp(tmp_path, circle_policy):
    path = tmp_path / "older.npz"
    dse.export_torch(circle_policy, str(path))
    with np.load(path) as arrays:
        assert str(arrays["dse.model"]) == "mlp"
        kept = {k: arrays[k] for k in arrays.files if k != "dse.model"}
    np.savez(path, **kept)
    imported = dse.import_torch(str(path))
    assert isinstance(imported, dse.Policy)
    assert imported.parameters.tobytes() == circle_policy.parameters.tobytes()


def rewrite(path, **changes):
    """The .npz at `path` with entries replaced (an array) or removed (None)."""
    with np.load(path) as arrays:
        kept = {k: arrays[k] for k in arrays.files}
    for key, value in changes.items():
        key = key.replace("__", ".")
        if value is None:
            del kept[key]
        else:
            kept[key] = value
    np.savez(path, **kept)


@pytest.mark.parametrize("changes, message", [
    ({"blocks.1.attn.qkv.weight": np.zeros((16, 48), np.float32)},
     r"dit\.npz: blocks\.1\.attn\.qkv\.weight has shape \(16, 48\), the architecture needs \(48, 16\)"),
    ({"final_layer.adaLN_modulation.1.bias": None}, r"dit\.npz: no array 'final_layer\.adaLN_modulation\.1\.bias'"),
    ({"o_embedder.weight": None}, r"dit\.npz: no array 'o_embedder\.weight'"),
    ({"dse.model": np.array("transformer")}, r"dit\.npz: dse\.model = 'transformer' is not one of 'mlp', 'dit'"),
    ({"dse.architecture": np.array([12, 7, 7, 16, 2, 2, 3], np.int64)},
     r"dit\.npz: dse\.architecture has 7 entries, the dit model has 8 \(horizon, dof, observation_dim, hidden, "
     r"depth, heads, mlp_ratio, time_embedding\)"),
    # No weight's shape depends on heads or on the DiT's horizon: dse checks them.
    ({"dse.architecture": np.array([12, 7, 7, 16, 2, 3, 3, 8], np.int64)},
     r"dit\.npz: DitArchitecture: heads = 3 does not divide hidden = 16"),
    ({"dse.architecture": np.array([16, 7, 7, 16, 2, 2, 3, 8], np.int64)},
     r"dit\.npz: DiffusionPolicy: the model's actionDim is 112, expected coefficients \* dof = 12 \* 7"),
    # An MLP's architecture under dse.model "dit".
    ({"dse.model": np.array("dit"), "dse.architecture": np.array([84, 7, 48, 2, 64], np.int64)},
     r"dit\.npz: dse\.architecture has 5 entries, the dit model has 8"),
])
def test_dit_import_errors_name_the_file_and_key(tmp_path, dit_policy, changes, message):
    path = tmp_path / "dit.npz"
    dse.export_torch(dit_policy, str(path))
    rewrite(path, **{k.replace(".", "__"): v for k, v in changes.items()})
    with pytest.raises(dse.ParseError, match=message):
        dse.import_torch(str(path))


@pytest.mark.parametrize("cls", [dse.Policy, dse.DitPolicy])
def test_from_parameters_names_a_wrong_architecture_key(cls, circle_policy, dit_policy):
    policy = circle_policy if cls is dse.Policy else dit_policy
    arguments = (policy.parameters, policy.schedule, policy.normalizer, policy.horizon, policy.dof, policy.basis)
    assert cls.from_parameters(policy.architecture, *arguments).parameters.tobytes() == policy.parameters.tobytes()
    name = cls.__name__
    first = next(iter(policy.architecture))
    missing = {k: v for k, v in policy.architecture.items() if k != first}
    with pytest.raises(dse.InvalidArgument, match=rf"{name}\.from_parameters: the architecture has no '{first}'"):
        cls.from_parameters(missing, *arguments)
    with pytest.raises(dse.InvalidArgument, match=rf"{name}\.from_parameters: unknown architecture key 'widht'"):
        cls.from_parameters(dict(policy.architecture, widht=3), *arguments)
    with pytest.raises(dse.InvalidArgument, match=rf"{name}\.from_parameters: architecture 'depth' = 2\.5 is not an"):
        cls.from_parameters(dict(policy.architecture, depth=2.5), *arguments)
    with pytest.raises(dse.DimensionMismatch, match="setParameters: got"):
        cls.from_parameters(policy.architecture, policy.parameters[:-1], *arguments[1:])


def test_export_names_what_it_cannot_export(tmp_path, circle_policy):
    with pytest.raises(TypeError, match="ComposedPolicy is neither a dse.Policy nor a dse.DitPolicy"):
        dse.export_torch(dse.ComposedPolicy([circle_policy], [1.0]), str(tmp_path / "c.npz"))
