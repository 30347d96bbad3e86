"""dse.export_onnx without running a graph: the files (deterministic, atomic, a fixed or dynamic
batch), the typed errors for what it does not export, and python3 -m dse.export_onnx. The graphs'
numbers are checked in ONNX Runtime by test_onnx.py. Skipped when python3-onnx is missing (apt-get
install python3-onnx)."""

import os
import subprocess
import sys

import numpy as np
import pytest

onnx = pytest.importorskip("onnx", reason="python3-onnx is not installed (apt-get install python3-onnx)")

import dse  # noqa: E402
from dse.torch_interop import _layout  # noqa: E402


def test_export_is_deterministic_and_a_fixed_batch_is_fixed(tmp_path, circle_policy):
    a, b = tmp_path / "a.onnx", tmp_path / "b.onnx"
    dse.export_onnx(circle_policy, a)
    dse.export_onnx(circle_policy, b)
    assert a.read_bytes() == b.read_bytes()
    model = dse.export_onnx(circle_policy, tmp_path / "fixed.onnx", batch=4)
    dims = [[d.dim_value or d.dim_param for d in i.type.tensor_type.shape.dim] for i in model.graph.input]
    assert dims == [[4, 7], [4, 84]]
    dims = [d.dim_param for d in onnx.load(str(a)).graph.input[0].type.tensor_type.shape.dim]
    assert dims[0] == "batch"
    assert sorted(os.listdir(tmp_path)) == ["a.onnx", "b.onnx", "fixed.onnx"]  # no temporary left


def tiny_dit(normalizer, basis, schedule):
    architecture = dict(horizon=12, dof=7, observation_dim=7, hidden=16, depth=1, heads=2, mlp_ratio=2,
                        time_embedding=8)
    count = sum(int(np.prod(shape)) for _, shape in _layout("dit", architecture))
    return dse.DitPolicy.from_parameters(architecture, np.zeros(count, np.float32), schedule, normalizer, 32, 7, basis)


def test_bad_input_raises_dses_errors(tmp_path, circle_policy, normalizer, basis, schedule):
    out = tmp_path / "x.onnx"
    with pytest.raises(dse.InvalidArgument, match="DitPolicy is not exported"):
        dse.export_onnx(tiny_dit(normalizer, basis, schedule), out)
    with pytest.raises(dse.InvalidArgument, match="neither a dse.Policy nor a dse.ComposedPolicy"):
        dse.export_onnx("policy.dsepol", out)
    with pytest.raises(dse.InvalidArgument, match="kind"):
        dse.export_onnx(circle_policy, out, kind="graph")
    with pytest.raises(dse.InvalidArgument, match="batch"):
        dse.export_onnx(circle_policy, out, batch=0)
    with pytest.raises(dse.InvalidArgument, match="inference_steps"):
        dse.export_onnx(circle_policy, out, inference_steps=-1)
    with pytest.raises(dse.InvalidArgument, match="clip"):
        dse.export_onnx(circle_policy, out, clip=-1.0)
    with pytest.raises(dse.IoError):
        dse.export_onnx(circle_policy, tmp_path / "no such directory" / "x.onnx")
    assert os.listdir(tmp_path) == []


def test_without_onnx_the_call_says_what_to_install(tmp_path, monkeypatch, circle_policy):
    monkeypatch.setitem(sys.modules, "onnx", None)   # import onnx raises ImportError
    with pytest.raises(ImportError, match="apt-get install python3-onnx"):
        dse.export_onnx(circle_policy, tmp_path / "x.onnx")
    assert os.listdir(tmp_path) == []


def run_cli(*args):
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run([sys.executable, "-m", "dse.export_onnx", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=120)


def test_command_line(tmp_path, circle_policy, line_policy, normalizer, basis, schedule):
    done = run_cli("--help")
    assert done.returncode == 0 and "--inference-steps" in done.stdout and "--kind" in done.stdout
    done = run_cli("x.dsepol", "--out", tmp_path / "x.onnx", "--bogus")
    assert done.returncode == 2 and "unrecognized arguments: --bogus" in done.stderr

    policy_file = tmp_path / "circle.dsepol"
    circle_policy.save(policy_file)
    done = run_cli(policy_file, "--out", tmp_path / "circle.onnx", "--inference-steps", "5", "--clip", "3")
    assert done.returncode == 0, done.stderr
    assert "DDIM-5" in done.stdout and "trajectory (batch, 32, 7)" in done.stdout
    api = dse.export_onnx(circle_policy, tmp_path / "api.onnx", inference_steps=5, clip=3.0)
    assert (tmp_path / "circle.onnx").read_bytes() == api.SerializeToString()

    composed_file = tmp_path / "pair.composed"
    dse.compose([circle_policy, line_policy], [0.5, 0.5]).save(composed_file)
    done = run_cli(composed_file, "--out", tmp_path / "pair.onnx", "--kind", "network", "--batch", "3")
    assert done.returncode == 0, done.stderr
    assert "eps (3, 84)" in done.stdout

    # Bad input: a typed error's message, exit 1, and the existing output is left as it was.
    garbage = tmp_path / "garbage.dsepol"
    garbage.write_text("not a policy\n")
    before = (tmp_path / "circle.onnx").read_bytes()
    done = run_cli(garbage, "--out", tmp_path / "circle.onnx")
    assert done.returncode == 1 and done.stderr.startswith("dse.export_onnx: ") and "garbage.dsepol" in done.stderr
    assert (tmp_path / "circle.onnx").read_bytes() == before
    dit_file = tmp_path / "dit.dsepol"
    tiny_dit(normalizer, basis, schedule).save(dit_file)
    done = run_cli(dit_file, "--out", tmp_path / "dit.onnx")
    assert done.returncode == 1 and "DitPolicy is not exported" in done.stderr
    assert not (tmp_path / "dit.onnx").exists()
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".tmp-")]


def test_the_submodule_does_not_hide_the_function(tmp_path, circle_policy):
    import dse.export_onnx  # binds the CLI module to dse.export_onnx: it calls the exporter too
    dse.export_onnx(circle_policy, tmp_path / "x.onnx", kind="network")
    assert onnx.load(str(tmp_path / "x.onnx")).graph.output[0].name == "eps"
