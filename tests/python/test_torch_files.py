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
