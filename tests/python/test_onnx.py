"""dse.export_onnx, checked in ONNX Runtime: the exported graphs of a tiny trained policy and of 2-3
member compositions, run by onnxruntime-node (tests/onnx/run_graph.mjs) on the noise of a
dse.NoiseTape, give the trajectories dse's sampler gives for that tape's seed, to float32 rounding.

Tolerances: ORT (MLAS) and dse sum the matrix products in other orders, and the graph evaluates the
composition in its fused form, so the two agree to float32 rounding, not bit for bit. Measured on
these policies (x86-64, ONNX Runtime 1.31.1): trajectories within 1.5e-6 rad of dse's sampler
(6.7e-6 of dse's fused composition, which is 6.2e-6 from dse's unfused one), the model-space
actions within 2.9e-6 and the network's eps within 4.2e-7 (standardised units, entries of order 1).
The asserts allow 2.5e-5 rad, 5e-5 and 1e-5: 4-25x that, for other CPUs' kernels. Without the x0
clip, DDIM's first step divides x0 by sqrt(alpha_bar_99) = 4.9e-4 unbounded and the joint values
reach hundreds of rad: there the bound is relative, 1e-5 of the largest (measured 3.2e-7). One weight off by 1e-3
moves the trajectories by 2.5e-4 rad, another seed's noise by more than 1e-2 (asserted too).

Skipped when python3-onnx is missing (apt-get install python3-onnx), or node or onnxruntime-node
(npm ci --prefix tests/onnx). The exporter's files, errors and command line: test_onnx_export.py."""

import pathlib
import shutil
import subprocess

import numpy as np
import pytest

onnx = pytest.importorskip("onnx", reason="python3-onnx is not installed (apt-get install python3-onnx)")
import onnx.numpy_helper  # noqa: E402

import dse  # noqa: E402

RUNNER = pathlib.Path(__file__).resolve().parents[1] / "onnx"
TRAJECTORY_ATOL = 2.5e-5   # rad
ACTIONS_ATOL = 5e-5        # model units (standardised coefficients)
EPS_ATOL = 1e-5


def assert_close(actual, expected, atol, what):
    """max |actual - expected| <= atol; prints the difference (pytest -s shows it)."""
    assert actual.shape == expected.shape
    difference = np.abs(actual.astype(np.float64) - expected).max()
    print(f"{what}: max |difference| {difference:.3g} (of values up to {np.abs(expected).max():.3g})")
    assert difference <= atol, f"{what}: max |difference| {difference}"


@pytest.fixture(scope="session")
def run_ort():
    """run_ort(model_path, {input name: array}, workdir) -> {output name: array}, in onnxruntime-node."""
    node = shutil.which("node")
    if node is None or not (RUNNER / "node_modules" / "onnxruntime-node").is_dir():
        pytest.skip(f"onnxruntime-node is not installed (needs node and `npm ci --prefix {RUNNER}`)")

    def run(model, feeds, workdir):
        workdir = pathlib.Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        args = [node, str(RUNNER / "run_graph.mjs"), str(model), str(workdir / "out")]
        for name, value in feeds.items():
            np.save(workdir / f"{name}.npy", value)
            args.append(f"{name}={workdir / f'{name}.npy'}")
        done = subprocess.run(args, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        out = workdir / "out"
        return {p.stem: np.load(p) for p in out.glob("*.npy")}
    return run


@pytest.fixture(scope="session")
def spiral_policy(chain, normalizer, basis, schedule, tiny_options):
    spiral = dse.generate_demonstrations(chain, "SpiralX", 24, seed=13)
    return dse.train_policy(spiral, normalizer, basis, schedule, tiny_options)


@pytest.fixture(scope="session")
def narrow_policy(circle, normalizer, basis, schedule):
    """Another architecture (width 32, depth 3): a group of its own in the graph."""
    options = dse.TrainingOptions(steps=120, width=32, depth=3, batch_size=32, seed=6)
    return dse.train_policy(circle, normalizer, basis, schedule, options)


def tape_feeds(policy_like, start, seed, inference_steps=10, clip=4.0):
    """The inputs of a sampler graph: the start and the noise of dse's tape for `seed`."""
    schedule = policy_like.members[0].schedule if isinstance(policy_like, dse.ComposedPolicy) else policy_like.schedule
    action_dim = (policy_like.members[0] if isinstance(policy_like, dse.ComposedPolicy) else policy_like).action_dim
    plan = dse.sampling_plan(schedule, inference_steps=inference_steps, clip=clip)
    tape = dse.NoiseTape(plan, len(start), action_dim, seed)
    feeds = {"start": start.astype(np.float32), "initial_noise": tape.initial}
    noise = [tape.step_noise(k) for k, s in enumerate(plan.steps) if s.is_stochastic]
    if noise:
        feeds["step_noise"] = np.stack(noise)
    return feeds


def test_policy_sampler_is_dses_sampler(tmp_path, run_ort, circle_policy, circle):
    p, start = circle_policy, circle.observations[:16]
    path = tmp_path / "circle.onnx"
    model = dse.export_onnx(p, path, kind="sampler", inference_steps=10, clip=4.0)
    onnx.checker.check_model(str(path), full_check=True)
    assert [i.name for i in model.graph.input] == ["start", "initial_noise"]
    assert [o.name for o in model.graph.output] == ["trajectory", "actions"]
    assert model.opset_import[0].version == 17

    out = run_ort(path, tape_feeds(p, start, seed=5), tmp_path / "seed5")
    expected = p.sample(start, seed=5)
    assert out["trajectory"].shape == expected.shape == (16, 32, 7) and out["trajectory"].dtype == np.float32
    assert_close(out["trajectory"], expected, TRAJECTORY_ATOL, "policy DDIM-10 trajectory")
    assert_close(out["actions"], p.sample_actions(start, seed=5), ACTIONS_ATOL, "policy DDIM-10 actions")
    assert np.abs(expected - expected.mean(axis=0)).max() > 0.1  # the samples differ: not a constant

    # Another tape: another trajectory, dse's for that seed.
    other = run_ort(path, tape_feeds(p, start, seed=6), tmp_path / "seed6")["trajectory"]
    assert np.abs(other - expected).max() > 1e-2
    assert_close(other, p.sample(start, seed=6), TRAJECTORY_ATOL, "policy DDIM-10, seed 6")
    # One row, as a replanning call: dse's batch-1 sample.
    one = run_ort(path, tape_feeds(p, start[:1], seed=5), tmp_path / "one")["trajectory"]
    assert_close(one[0], p.sample(start[0], seed=5), TRAJECTORY_ATOL, "policy DDIM-10, batch 1")


def test_clipping_and_ddpm_are_dses(tmp_path, run_ort, circle_policy, circle):
    p, start = circle_policy, circle.observations[:8]
    unclipped = tmp_path / "unclipped.onnx"
    dse.export_onnx(p, unclipped, inference_steps=10, clip=0.0)
    out = run_ort(unclipped, tape_feeds(p, start, 3, clip=0.0), tmp_path / "unclipped")["trajectory"]
    # Without the clip DDIM's first x0 is divided by sqrt(alpha_bar_99) = 4.9e-4 unbounded: joint
    # values of hundreds of rad, the same to float32's relative rounding.
    expected = p.sample(start, seed=3, clip=0.0)
    assert_close(out, expected, 1e-5 * np.abs(expected).max(), "policy unclipped")
    # The clip is in the graph: it changes these samples (dse's first DDIM step clips x0).
    assert np.abs(out - p.sample(start, seed=3, clip=4.0)).max() > 1e-3

    ddpm = tmp_path / "ddpm.onnx"
    model = dse.export_onnx(p, ddpm, inference_steps=0, clip=4.0)
    assert [i.name for i in model.graph.input] == ["start", "initial_noise", "step_noise"]
    feeds = tape_feeds(p, start, 4, inference_steps=0)
    assert feeds["step_noise"].shape == (99, 8, p.action_dim)   # every step but the last draws noise
    out = run_ort(ddpm, feeds, tmp_path / "ddpm")["trajectory"]
    expected = p.sample(start, seed=4, inference_steps=0)
    assert_close(out, expected, TRAJECTORY_ATOL, "policy DDPM")
    feeds["step_noise"] = np.zeros_like(feeds["step_noise"])   # the step noise is used
    assert np.abs(run_ort(ddpm, feeds, tmp_path / "ddpm0")["trajectory"] - expected).max() > 1e-2


def test_composition_sampler_is_dses_and_a_perturbed_weight_is_not(tmp_path, run_ort, circle_policy, line_policy,
                                                                    spiral_policy, circle, line):
    composed = dse.compose([circle_policy, line_policy, spiral_policy], [0.5, 0.3, 0.2], ["circle", "line", "spiral"])
    start = np.concatenate([circle.observations[:6], line.observations[:6]])
    path = tmp_path / "composed.onnx"
    model = dse.export_onnx(composed, path)
    weights = {t.name: onnx.numpy_helper.to_array(t) for t in model.graph.initializer}
    assert weights["group0.w0a"].shape == (3, 84, 48)   # one architecture: the members stacked
    assert model.metadata_props and {p.key for p in model.metadata_props} >= {"dse.members", "dse.weights"}

    feeds = tape_feeds(composed, start, seed=9)
    out = run_ort(path, feeds, tmp_path / "run")["trajectory"]
    unfused, fused = composed.sample(start, seed=9), composed.sample(start, seed=9, fused=True)
    assert_close(out, unfused, TRAJECTORY_ATOL, "composition of 3")
    assert_close(out, fused, TRAJECTORY_ATOL, "composition of 3, fused")
    # Not one member's samples: the composition's.
    assert np.abs(out - circle_policy.sample(start, seed=9)).max() > 1e-2

    # One weight of one member, off by 1e-3: the graph is no longer dse's.
    for t in model.graph.initializer:
        if t.name == "group0.w0a":
            w = onnx.numpy_helper.to_array(t).copy()
            w[1, 0, 0] += 1e-3
            t.CopyFrom(onnx.numpy_helper.from_array(w, t.name))
    perturbed = tmp_path / "perturbed.onnx"
    onnx.save(model, str(perturbed))
    moved = np.abs(run_ort(perturbed, feeds, tmp_path / "perturbed")["trajectory"] - unfused).max()
    assert moved > 5 * TRAJECTORY_ATOL, moved


def test_members_of_two_architectures_and_a_zero_weight(tmp_path, run_ort, circle_policy, narrow_policy,
                                                        line_policy, circle):
    composed = dse.compose([circle_policy, narrow_policy, line_policy], [0.6, 0.4, 0.0])
    start = circle.observations[:8]
    path = tmp_path / "mixed.onnx"
    model = dse.export_onnx(composed, path)
    shapes = {t.name: tuple(t.dims) for t in model.graph.initializer}
    assert shapes["group0.w0a"] == (1, 84, 48) and shapes["group1.w0a"] == (1, 84, 32)  # weight 0: left out
    assert "group2.w0a" not in shapes and "group1.w3" not in shapes and "group1.w2" in shapes
    out = run_ort(path, tape_feeds(composed, start, seed=2), tmp_path / "run")["trajectory"]
    assert_close(out, composed.sample(start, seed=2), TRAJECTORY_ATOL, "two architectures")


def test_network_graph_is_the_compositions_noise(tmp_path, run_ort, circle_policy, line_policy, normalizer, circle):
    rng = np.random.default_rng(1)
    steps = np.array([0, 1, 37, 37, 50, 98, 99, 12], np.int64)
    x = rng.standard_normal((8, 84)).astype(np.float32)
    obs = normalizer.normalize(circle.observations[:8]).astype(np.float32)

    def reference(members, weights):
        eps = np.zeros_like(x)
        for i, t in enumerate(steps):
            eps[i] = sum(np.float32(w) * m.predict_noise(x[i:i + 1], int(t), obs[i:i + 1])[0]
                         for m, w in zip(members, weights))
        return eps

    feeds = {"x_t": x, "t": steps, "observation": obs}
    single = tmp_path / "network.onnx"
    model = dse.export_onnx(circle_policy, single, kind="network")
    assert [i.name for i in model.graph.input] == ["x_t", "t", "observation"]
    eps = run_ort(single, feeds, tmp_path / "single")["eps"]
    expected = reference([circle_policy], [1.0])
    assert_close(eps, expected, EPS_ATOL, "policy network")
    assert np.abs(expected).max() > 0.5

    composed = dse.compose([circle_policy, line_policy], [0.25, 0.75])
    both = tmp_path / "composed_network.onnx"
    dse.export_onnx(composed, both, kind="network")
    eps = run_ort(both, feeds, tmp_path / "composed")["eps"]
    assert_close(eps, reference([circle_policy, line_policy], [0.25, 0.75]), EPS_ATOL, "composition network")
    assert np.abs(eps - expected).max() > 1e-2
