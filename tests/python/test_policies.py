"""Policies and composed policies: training, files, sampling (batch and batch-1, by seed)."""

import concurrent.futures

import numpy as np
import pytest

import dse


def test_policy_shape(circle_policy):
    p = circle_policy
    assert (p.horizon, p.dof, p.action_dim, p.observation_dim, p.num_train_steps) == (32, 7, 84, 7, 100)
    assert p.architecture == {"action_dim": 84, "observation_dim": 7, "width": 48, "depth": 2, "time_embedding": 64}
    assert p.parameters.dtype == np.float32 and p.parameters.size == 48 * (84 + 64 + 7 + 1) + 48 * 49 + 84 * 49


def test_training_is_deterministic_and_the_callback_does_not_change_it(circle, normalizer, basis, schedule,
                                                                       tiny_options, circle_policy):
    reports = []
    with_progress = dse.train_policy(circle, normalizer, basis, schedule, tiny_options, progress=reports.append,
                                     progress_every=30)
    assert with_progress.parameters.tobytes() == circle_policy.parameters.tobytes()
    assert [r.step for r in reports] == [30, 60, 90, 120]
    assert all(r.total_steps == 120 and np.isfinite(r.loss) for r in reports)
    assert reports[-1].smoothed_loss < reports[0].smoothed_loss  # it learns


def test_bf16_products_train_a_nearby_policy(circle, normalizer, basis, schedule, tiny_options, circle_policy):
    options = dse.TrainingOptions(steps=tiny_options.steps, width=tiny_options.width, depth=tiny_options.depth,
                                  batch_size=tiny_options.batch_size, seed=tiny_options.seed, bf16_products=True)
    assert options.bf16_products and not tiny_options.bf16_products
    bf16 = dse.train_policy(circle, normalizer, basis, schedule, options)
    start = dse.train_policy(circle, normalizer, basis, schedule,
                             dse.TrainingOptions(steps=1, width=tiny_options.width, depth=tiny_options.depth,
                                                 batch_size=tiny_options.batch_size, seed=tiny_options.seed,
                                                 learning_rate=1e-30, min_learning_rate=0.0, ema_decay=0.0))
    moved = np.linalg.norm(circle_policy.parameters - start.parameters)
    apart = np.linalg.norm(bf16.parameters - circle_policy.parameters)
    assert 0.0 < apart < 0.05 * moved, (apart, moved)
    assert np.abs(bf16.sample(circle.observations[:5], seed=2) - circle_policy.sample(circle.observations[:5],
                                                                                      seed=2)).max() < 0.1


def test_progress_callback_exception_stops_training(circle, normalizer, basis, schedule, tiny_options):
    def stop(progress):
        raise KeyboardInterrupt("stop")
    with pytest.raises(KeyboardInterrupt):
        dse.train_policy(circle, normalizer, basis, schedule, tiny_options, progress=stop)


def test_save_load_round_trip_is_bit_identical(tmp_path, circle_policy, circle):
    path = tmp_path / "circle.dsepol"
    circle_policy.save(path)
    loaded = dse.Policy.load(path)
    assert loaded.parameters.tobytes() == circle_policy.parameters.tobytes()
    assert loaded.normalizer == circle_policy.normalizer and loaded.basis == circle_policy.basis
    assert loaded.schedule == circle_policy.schedule
    obs = circle.observations[:5]
    assert loaded.sample(obs, seed=2).tobytes() == circle_policy.sample(obs, seed=2).tobytes()
    again = tmp_path / "again.dsepol"
    loaded.save(again)
    assert again.read_bytes() == path.read_bytes()


def test_sampling_by_seed_batch_and_batch_one(circle_policy, circle):
    obs = circle.observations[:6]
    a = circle_policy.sample(obs, seed=7)
    assert a.shape == (6, 32, 7) and a.dtype == np.float64
    assert circle_policy.sample(obs, seed=7).tobytes() == a.tobytes()
    assert not np.array_equal(circle_policy.sample(obs, seed=8), a)
    # Tape rows come from their own streams: row 0 of a batch is the batch-1 sample, up to the
    # float32 rounding of matrix products of another row count (measured 1.2e-5 rad).
    one = circle_policy.sample(obs[0], seed=7)
    assert one.shape == (32, 7)
    np.testing.assert_allclose(one, a[0], atol=1e-4)
    assert np.abs(one - a[1]).max() > 1e-2
    ddpm = circle_policy.sample(obs, seed=7, inference_steps=0)
    assert ddpm.shape == a.shape and not np.array_equal(ddpm, a)


def test_sample_decodes_the_actions(circle_policy, circle):
    obs = circle.observations[:4]
    actions = circle_policy.sample_actions(obs, seed=3)
    assert actions.shape == (4, 84) and actions.dtype == np.float32
    basis, n = circle_policy.basis, circle_policy.normalizer
    s = basis.standardization
    coefficients = (actions.astype(np.float64) * s.scale + s.shift).reshape(4, 12, 7)
    joints = n.denormalize(np.einsum("hk,bkj->bhj", basis.synthesis, coefficients))
    np.testing.assert_allclose(circle_policy.sample(obs, seed=3), joints, atol=1e-12)


def test_composed_policy(tmp_path, circle_policy, line_policy, circle):
    obs = circle.observations[:5]
    only_circle = dse.ComposedPolicy([circle_policy, line_policy], [1.0, 0.0], ["circle", "line"])
    assert only_circle.sample(obs, seed=4).tobytes() == circle_policy.sample(obs, seed=4).tobytes()
    mixed = dse.compose([circle_policy, line_policy], [0.3, 0.7], ["circle", "line"])
    samples = mixed.sample(obs, seed=4)
    assert samples.shape == (5, 32, 7)
    np.testing.assert_allclose(mixed.sample(obs[0], seed=4), samples[0], atol=1e-4)
    assert np.abs(samples - only_circle.sample(obs, seed=4)).max() > 1e-2
    path = tmp_path / "mixed.composed"
    mixed.save(path)
    assert (tmp_path / "mixed.member0.dsepol").exists() and (tmp_path / "mixed.member1.dsepol").exists()
    loaded = dse.load_composed_policy(path)
    assert loaded.names == ["circle", "line"] and loaded.weights.tolist() == [0.3, 0.7]
    assert loaded.sample(obs, seed=4).tobytes() == samples.tobytes()
    with pytest.raises(dse.InvalidArgument, match="weight"):
        dse.ComposedPolicy([circle_policy, line_policy], [0.5, 0.6])


def test_composed_policy_reuses_its_samplers_without_changing_samples(circle_policy, line_policy, circle):
    # The composition and each plan's sampler are kept between calls: calls of other batch sizes,
    # plans and threads in between must not change a single bit of a call's samples.
    obs = circle.observations[:6]
    fresh = dse.compose([circle_policy, line_policy], [0.4, 0.6])
    expected = fresh.sample(obs, seed=5).tobytes()
    expected_ddpm = dse.compose([circle_policy, line_policy], [0.4, 0.6]).sample(obs[:2], seed=6, inference_steps=0)
    reused = dse.compose([circle_policy, line_policy], [0.4, 0.6])
    reused.sample(obs[0], seed=1)
    reused.sample(obs[:2], seed=2, inference_steps=5, clip=0.0)
    assert reused.sample(obs, seed=5).tobytes() == expected
    np.testing.assert_array_equal(reused.sample(obs[:2], seed=6, inference_steps=0), expected_ddpm)
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda _: reused.sample(obs, seed=5).tobytes(), range(8)))
    assert all(r == expected for r in results)
    # The fused network: the same function to float rounding, deterministic, its own samplers.
    fused = reused.sample(obs, seed=5, fused=True)
    np.testing.assert_allclose(fused, fresh.sample(obs, seed=5), atol=1e-4)
    assert reused.sample(obs, seed=5, fused=True).tobytes() == fused.tobytes()
    # Its weights in half precision: near the float network's samples, not its bits, deterministic.
    half = reused.sample(obs, seed=5, fused=True, half_weights=True)
    np.testing.assert_allclose(half, fused, atol=2e-3)
    assert half.tobytes() != fused.tobytes()
    assert reused.sample(obs, seed=5, fused=True, half_weights=True).tobytes() == half.tobytes()
    assert reused.sample(obs, seed=5, fused=True).tobytes() == fused.tobytes()
    with pytest.raises(dse.InvalidArgument, match="half_weights=True needs fused=True"):
        reused.sample(obs, seed=5, half_weights=True)
    # Its products in bfloat16: near the float network's samples, not its bits, deterministic; only
    # with fused, not with half_weights. Activations are rounded too (to 2^-8, not half's 2^-11), so
    # a few entries move more: here a median of 5e-4 rad and at most 0.07, where another seed's
    # samples are a median 0.33 rad away.
    bf16 = reused.sample(obs, seed=5, fused=True, bf16_products=True)
    off = np.abs(bf16 - fused)
    assert np.median(off) < 2e-3 and off.max() < 0.1
    assert bf16.tobytes() != fused.tobytes()
    assert reused.sample(obs, seed=5, fused=True, bf16_products=True).tobytes() == bf16.tobytes()
    with pytest.raises(dse.InvalidArgument, match="bf16_products=True needs fused=True"):
        reused.sample(obs, seed=5, bf16_products=True)
    with pytest.raises(dse.InvalidArgument, match="exclude each other"):
        reused.sample(obs, seed=5, fused=True, half_weights=True, bf16_products=True)
    assert reused.sample(obs, seed=5).tobytes() == expected


def test_bad_composed_manifest_names_file_and_line(tmp_path, circle_policy, line_policy):
    path = tmp_path / "c.composed"
    dse.compose([circle_policy, line_policy], [0.5, 0.5]).save(path)
    text = path.read_text().replace("member 0.5 ", "member zero ", 1)
    path.write_text(text)
    with pytest.raises(dse.ParseError, match=r"c\.composed: line 2: weight 'zero'"):
        dse.ComposedPolicy.load(path)
