"""The DiT in PyTorch and in dse: dse.torch_modules.DitDenoiser's parameters() are dse's flat
vector in order, its forward is dse's DitPolicy.predict_noise within float32 rounding, and a DiT
trained in PyTorch (a few Adam steps), imported into dse, samples in C++ what PyTorch samples from
the same noise. Skipped when PyTorch is missing (Debian: apt-get install python3-torch); the
NumPy-only parts of the DiT's .npz (errors, dse's own round trips) are in test_torch_files.py."""

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="python3-torch is not installed (apt-get install python3-torch)")

import dse  # noqa: E402
import dse.torch_modules as tm  # noqa: E402
from torch_training import ddpm_train, policy_metadata  # noqa: E402

# A small DiT over the conftest data: 32 waypoints of the FR3's 7 joints as 12 DCT coefficients,
# so the DiT's horizon (its tokens) is 12.
HIDDEN, DEPTH, HEADS, MLP_RATIO, TIME_EMBEDDING = 32, 2, 4, 2, 16


def dit(basis, seed):
    """A torch DiT with every parameter random: DiT's initialisation zeros the adaLN modulations
    and the output layer, which would hide a wrong order or orientation of exactly those."""
    torch.manual_seed(seed)
    model = tm.DitDenoiser(basis.num_coefficients, 7, 7, hidden=HIDDEN, depth=DEPTH, heads=HEADS,
                           mlp_ratio=MLP_RATIO, time_embedding=TIME_EMBEDDING)
    with torch.no_grad():
        for p in model.parameters():  # weights of unit gain, biases 0.1: activations of order 1
            p.copy_(torch.randn_like(p) / np.sqrt(p.shape[1]) if p.ndim == 2 else 0.1 * torch.randn_like(p))
    return model.eval()


def flat_parameters(model):
    return torch.cat([p.detach().flatten() for p in model.parameters()]).numpy()


def test_parameters_are_dses_flat_vector_in_order(tmp_path, normalizer, basis, schedule):
    model = dit(basis, seed=1)
    path = str(tmp_path / "dit.npz")
    tm.save_npz(path, model, policy_metadata(normalizer, basis, schedule))
    with np.load(path) as arrays:
        assert str(arrays["dse.model"]) == "dit"
        assert arrays["dse.architecture"].tolist() == [12, 7, 7, HIDDEN, DEPTH, HEADS, MLP_RATIO, TIME_EMBEDDING]
        names = [k for k in arrays.files if not k.startswith("dse.")]
        assert arrays["blocks.1.attn.qkv.weight"].shape == (3 * HIDDEN, HIDDEN)
        assert arrays["final_layer.linear.weight"].shape == (7, HIDDEN)
        assert arrays["o_embedder.weight"].shape == (HIDDEN, 7) and "o_embedder.bias" not in arrays.files
    assert names == list(model.state_dict())
    assert names == [name for name, _ in model.named_parameters()]  # no buffers in the file
    policy = dse.import_torch(path)
    assert isinstance(policy, dse.DitPolicy)
    assert policy.architecture == dict(horizon=12, dof=7, observation_dim=7, hidden=HIDDEN, depth=DEPTH,
                                       heads=HEADS, mlp_ratio=MLP_RATIO, time_embedding=TIME_EMBEDDING)
    assert (policy.horizon, policy.dof, policy.action_dim) == (32, 7, 84)
    assert policy.parameters.size == sum(p.numel() for p in model.parameters()) == 33927
    assert policy.parameters.tobytes() == flat_parameters(model).tobytes()


def test_forward_is_dses_within_float32_rounding(tmp_path, normalizer, basis, schedule):
    model = dit(basis, seed=2)
    path = str(tmp_path / "dit.npz")
    tm.save_npz(path, model, policy_metadata(normalizer, basis, schedule))
    policy = dse.import_torch(path)
    reference = tm.DitDenoiser(*model.architecture).double()  # the same weights in float64
    reference.load_state_dict(model.state_dict())
    generator = torch.Generator().manual_seed(3)
    # 50 samples: three of dse's chunks of 256 // 12 = 21 samples.
    a_t = torch.randn(50, 84, generator=generator)
    obs = 2 * torch.rand(50, 7, generator=generator) - 1
    for t in (0, 1, 37, 99):
        steps = torch.full((50,), t, dtype=torch.long)
        with torch.no_grad():
            expected, exact = model(a_t, steps, obs).numpy(), reference(a_t.double(), steps, obs.double()).numpy()
        eps = policy.predict_noise(a_t.numpy(), t, obs.numpy())
        assert 2.0 < np.abs(exact).max() < 8.0  # outputs of order 1, where a float32 ulp is 2.4e-7 .. 4.8e-7
        # Measured: max |eps| 3.8 .. 4.6 and max |dse - torch| 1.4e-6 .. 2.0e-6 (t = 1 .. 37), a few
        # ulps, while dse is as close to the float64 evaluation (8.8e-7 .. 1.1e-6) as torch's own
        # float32 forward is (9.4e-7 .. 1.8e-6): the two differ by float32 rounding only.
        assert np.abs(eps - expected).max() < 1e-5
        assert np.abs(eps - exact).max() < 3 * np.abs(expected - exact).max()


def train(basis, actions, observations, schedule, steps, seed):
    """A DiT of DiT's initialisation trained for `steps` DDPM steps of Adam, deterministic in seed."""
    torch.manual_seed(seed)
    model = tm.DitDenoiser(basis.num_coefficients, 7, 7, hidden=HIDDEN, depth=DEPTH, heads=HEADS,
                           mlp_ratio=MLP_RATIO, time_embedding=TIME_EMBEDDING)
    return ddpm_train(model, actions, observations, schedule, steps=steps, lr=3e-3)


def test_torch_trained_dit_samples_the_same_in_dse(tmp_path, circle, normalizer, basis, schedule):
    torch.set_num_threads(2)
    normalized = normalizer.normalize(circle.trajectories)
    actions = torch.from_numpy(basis.encode(normalized).reshape(circle.count, -1).astype(np.float32))
    observations = torch.from_numpy(normalized[:, 0, :].astype(np.float32))
    model = train(basis, actions, observations, schedule, steps=60, seed=0)
    meta = policy_metadata(normalizer, basis, schedule)
    path = str(tmp_path / "torch_dit.npz")
    tm.save_npz(path, model, meta)
    policy = dse.import_torch(path)
    assert isinstance(policy, dse.DitPolicy)
    assert policy.parameters.tobytes() == flat_parameters(model).tobytes()

    start = circle.observations[:16]
    obs = meta.normalize_observations(start)
    exact = tm.DitDenoiser(*model.architecture).double().eval()  # the same network in float64
    exact.load_state_dict(model.state_dict())
    untrained = tm.DitDenoiser(*model.architecture).eval()  # DiT's initialisation: eps = 0
    rms = lambda d: np.sqrt(np.mean(np.square(d)))  # noqa: E731
    for inference_steps, tolerance in ((10, 5e-4), (0, 5e-5)):  # DDIM, then DDPM with the tape's step noise
        plan = dse.sampling_plan(policy.schedule, inference_steps=inference_steps)
        tape = dse.NoiseTape(plan, 16, policy.action_dim, 5)
        noise = [None if z is None else torch.from_numpy(z) for z in map(tape.step_noise, range(len(plan.steps)))]
        steps = tm.plan(schedule.betas, inference_steps=inference_steps)
        initial = torch.from_numpy(tape.initial)
        x = tm.sample(model, steps, obs, initial, noise).numpy()
        x64 = tm.sample(exact, steps, obs.double(), initial.double(),
                        [None if z is None else z.double() for z in noise]).numpy()
        cpp_actions = policy.sample_actions(start, seed=5, inference_steps=inference_steps)
        # Measured (actions of order 1, clipped at 4): max |dse - torch| 7.1e-5 for DDIM, 2.9e-6 for
        # DDPM. DDIM's first step (t = 99, alpha_bar 2.4e-7) scales the rounding of x - eps by
        # 1 / sqrt(alpha_bar) = 2029, then by coef_x0 0.155, wherever x0 is not clipped: float32
        # rounding (2.4e-7 .. 4.8e-7 at these magnitudes) becomes up to ~1.5e-4, and torch's own
        # float32 DDIM is 3.2e-5 from its float64 one. Over training seeds 0 .. 4 the differences
        # reached 1.4e-4 (DDIM) and 2.9e-6 (DDPM).
        assert np.abs(cpp_actions - x).max() < tolerance
        if inference_steps == 0:  # stochastic, no amplification: dse is as accurate as torch in float32
            assert rms(cpp_actions - x64) < 1.5 * rms(x - x64)
        torch_joints = meta.decode(torch.from_numpy(x))
        cpp_joints = policy.sample(start, seed=5, inference_steps=inference_steps)
        difference = np.abs(torch_joints - cpp_joints)
        # Measured: max 2.2e-6 (DDIM), 1.8e-7 (DDPM) rad; at most 9.7e-6 over the seeds above.
        assert difference.max() < 5e-5 and np.median(difference) < 1e-6  # rad
        assert np.abs(cpp_joints - cpp_joints.mean(axis=0)).max() > 0.5  # not a trivial, constant sample
        # (measured spread 1.0 DDIM, 0.7 DDPM) and not the noise alone: the trained network moves
        # the sample by over a radian (measured 2.0 DDIM, 1.6 DDPM) from the untrained one's.
        x_zero = tm.sample(untrained, steps, obs, initial, noise)
        assert np.abs(meta.decode(x_zero) - cpp_joints).max() > 0.5


def test_dse_dit_exported_runs_in_torch_and_round_trips(tmp_path, circle, normalizer, basis, schedule):
    rng = np.random.default_rng(4)
    architecture = dict(horizon=12, dof=7, observation_dim=7, hidden=16, depth=3, heads=2, mlp_ratio=3,
                        time_embedding=8)
    count = sum(p.numel() for p in tm.DitDenoiser(*architecture.values()).parameters())
    parameters = (0.3 * rng.standard_normal(count)).astype(np.float32)
    policy = dse.DitPolicy.from_parameters(architecture, parameters, schedule, normalizer, 32, 7, basis)
    exported = str(tmp_path / "dse_dit.npz")
    dse.export_torch(policy, exported)
    model, meta = tm.load_npz(exported)
    assert isinstance(model, tm.DitDenoiser) and model.architecture == list(architecture.values())
    assert flat_parameters(model).tobytes() == parameters.tobytes()

    # The exported network in torch is dse's, and samples what dse samples.
    start = circle.observations[:8]
    tape = dse.NoiseTape(dse.sampling_plan(policy.schedule), 8, policy.action_dim, 2)
    with torch.no_grad():
        expected = model(torch.from_numpy(tape.initial), torch.full((8,), 50), meta.normalize_observations(start))
    eps = policy.predict_noise(tape.initial, 50, meta.normalize_observations(start).numpy())
    assert np.abs(eps - expected.numpy()).max() < 1e-5  # measured 2.2e-6, max |eps| 3.8
    x = tm.sample(model, tm.plan(meta.betas), meta.normalize_observations(start), torch.from_numpy(tape.initial))
    assert np.abs(meta.decode(x) - policy.sample(start, seed=2)).max() < 1e-4  # rad; measured 1.5e-5 (DDIM)

    # dse -> export_torch -> load_npz -> save_npz -> import_torch changes nothing.
    again = str(tmp_path / "torch_again.npz")
    tm.save_npz(again, model, meta)
    back = dse.import_torch(again)
    assert isinstance(back, dse.DitPolicy) and back.architecture == policy.architecture
    assert back.parameters.tobytes() == policy.parameters.tobytes()
    assert back.normalizer == policy.normalizer and back.basis == policy.basis and back.schedule == policy.schedule
    assert back.sample(start, seed=3).tobytes() == policy.sample(start, seed=3).tobytes()


def test_load_npz_reads_the_model_the_file_names(tmp_path, circle_policy, normalizer, basis, schedule):
    path = tmp_path / "older.npz"
    dse.export_torch(circle_policy, str(path))
    with np.load(path) as arrays:
        kept = {k: arrays[k] for k in arrays.files if k != "dse.model"}
    np.savez(path, **kept)  # as written before dse.model existed: an MLP
    model, _ = tm.load_npz(str(path))
    assert isinstance(model, tm.MlpDenoiser) and model.architecture == [84, 7, 48, 2, 64]
    kept["dse.model"] = np.array("unet")
    np.savez(path, **kept)
    with pytest.raises(ValueError, match=r"older\.npz: dse\.model = 'unet', this reader knows \['dit', 'mlp'\]"):
        tm.load_npz(str(path))
