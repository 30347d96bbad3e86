"""A policy trained in PyTorch (dse.torch_modules.MlpDenoiser, a few Adam steps), imported into
dse, samples in C++ what PyTorch samples from the same noise: the same trajectories within float32
rounding. Skipped when PyTorch is missing (Debian: apt-get install python3-torch)."""

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="python3-torch is not installed (apt-get install python3-torch)")

import dse  # noqa: E402
import dse.torch_modules as tm  # noqa: E402
from torch_training import ddpm_train, policy_metadata  # noqa: E402


def test_torch_trained_policy_samples_the_same_in_dse(tmp_path, circle, normalizer, basis, schedule):
    torch.manual_seed(0)
    torch.set_num_threads(2)
    normalized = normalizer.normalize(circle.trajectories)
    actions = torch.from_numpy(basis.encode(normalized).reshape(circle.count, -1).astype(np.float32))
    observations = torch.from_numpy(normalized[:, 0, :].astype(np.float32))
    model = tm.MlpDenoiser(actions.shape[1], 7, width=64, depth=2)
    ddpm_train(model, actions, observations, schedule, steps=40, lr=1e-3)
    meta = policy_metadata(normalizer, basis, schedule)
    path = str(tmp_path / "torch_policy.npz")
    tm.save_npz(path, model, meta)

    policy = dse.import_torch(path)
    flat = np.concatenate([p.detach().numpy().ravel() for p in model.net.parameters()])
    assert policy.parameters.tobytes() == flat.tobytes()

    # The plan: torch_modules' own construction equals dse's.
    steps = tm.plan(schedule.betas, inference_steps=10, clip=4.0)
    for mine, theirs in zip(steps, dse.sampling_plan(policy.schedule, inference_steps=10, clip=4.0).steps):
        np.testing.assert_allclose(mine, (theirs.t, theirs.alpha_bar, theirs.coef_x0, theirs.coef_x,
                                          theirs.coef_eps, theirs.sigma), rtol=1e-15, atol=1e-15)

    start = circle.observations[:16]
    tape = dse.NoiseTape(dse.sampling_plan(policy.schedule), 16, policy.action_dim, 5)
    x = tm.sample(model, steps, meta.normalize_observations(start), torch.from_numpy(tape.initial), clip=4.0)
    cpp_actions = policy.sample_actions(start, seed=5)
    np.testing.assert_allclose(cpp_actions, x.numpy(), atol=2e-4)
    torch_joints, cpp_joints = meta.decode(x), policy.sample(start, seed=5)
    difference = np.abs(torch_joints - cpp_joints)
    assert difference.max() < 1e-4 and np.median(difference) < 1e-6   # rad
    assert np.abs(cpp_joints - cpp_joints.mean(axis=0)).max() > 1e-2   # not a trivial, constant sample

    # And the network alone, one call: float32 rounding only.
    a_t = torch.from_numpy(tape.initial)
    obs = meta.normalize_observations(start)
    with torch.no_grad():
        expected = model(a_t, torch.full((16,), 37, dtype=torch.long), obs).numpy()
    np.testing.assert_allclose(policy.predict_noise(tape.initial, 37, obs.numpy()), expected, atol=1e-5)


def test_dse_policy_exported_runs_in_torch(tmp_path, circle_policy, circle):
    path = str(tmp_path / "dse_policy.npz")
    dse.export_torch(circle_policy, path)
    model, meta = tm.load_npz(path)
    start = circle.observations[:8]
    tape = dse.NoiseTape(dse.sampling_plan(circle_policy.schedule), 8, circle_policy.action_dim, 2)
    x = tm.sample(model, tm.plan(meta.betas), meta.normalize_observations(start), torch.from_numpy(tape.initial))
    assert np.abs(meta.decode(x) - circle_policy.sample(start, seed=2)).max() < 1e-4
