"""bench_torch.py on a small bundle: the torch side's JSON lines, and (only where onnxruntime is
installed, i.e. not in CI's test venv) the ONNX export's agreement with torch and the ORT side."""

import json

import pytest
import torch

import bench_torch
from golden import randomise_bn
from mib_ref.bundle import make_meta, read_bundle, write_bundle
from mib_ref.diffusion import Schedule
from mib_ref.lstm import LstmConfig, PositionLSTM
from mib_ref.unet import SimpleUnet, UnetConfig

J = 22


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    """A small residual bundle (UNet 16/32/64, LSTM 2 x 16) with non-trivial BatchNorm."""
    torch.manual_seed(0)
    ucfg = UnetConfig(down_channels=[16, 32, 64], residual=True, residual_scale=4.0, prediction="x0")
    unet = SimpleUnet(ucfg)
    randomise_bn(unet, torch.Generator().manual_seed(1))
    lcfg = LstmConfig(hidden=16, num_layers=2, residual=True)
    sk = {"names": [f"j{i}" for i in range(J)], "parents": [-1] + list(range(J - 1)),
          "offsets": [[0, 0, 0]] * J}
    meta = make_meta(ucfg, lcfg, Schedule(), sk,
                     {"trajectory_joint": 1, "forward_axis": [0, 0, 1], "facing_frame": 9},
                     {"pos_mean": [0.0] * 66, "pos_std": [1.0] * 66}, 15, {"data": "test"})
    p = str(tmp_path_factory.mktemp("bench") / "m.mib.safetensors")
    write_bundle(p, meta, unet.state_dict(), PositionLSTM(lcfg).eval().state_dict())
    return p


def _main(*args):
    # conftest's two threads, which main would otherwise change for the tests after these.
    return bench_torch.main([*args, "--threads", "2"])


def _lines(capsys):
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def test_torch_side_prints_one_line_per_case(bundle, capsys):
    cases = "forward_b1,forward_b16,lstm_b1,ddim50,fill_ddim50"
    assert _main(bundle, "--reps", "2", "--warmup", "0", "--cases", cases) == 0
    lines = _lines(capsys)
    assert [v["case"] for v in lines] == cases.split(",")
    assert all(v["side"] == v["backend"] == "torch" and len(v["times_ms"]) == 2 for v in lines)
    assert _main(bundle, "--cases", "nope") == 2


def test_ort_export_agrees_with_torch(bundle, tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    onnx_dir = str(tmp_path / "onnx")
    _, unet, lstm = read_bundle(bundle)
    ort_unet, ort_lstm, exporter = bench_torch.ort_networks(unet, lstm, bundle, onnx_dir, 2)
    assert exporter in ("torchscript", "dynamo")
    # A batch and time steps other than the export's: the batch axis is dynamic and t is an input.
    g = torch.Generator().manual_seed(5)
    x = torch.randn(3, unet.cfg.in_channels(), 50, generator=g)
    t = torch.tensor([0.0, 250.0, 999.0])
    xl = torch.randn(1, 3 * J, 50, generator=g) * 20
    with torch.inference_mode():
        want, got = unet(x, t), ort_unet(x, t)
        assert (got - want).abs().max() < 1e-4 * want.abs().max()
        assert (ort_unet(x, t.flip(0)) - got).abs().max() > 1e-3  # t reaches the graph
        want = lstm(xl)
        assert (ort_lstm(xl) - want).abs().max() < 1e-4 * want.abs().max()

    dump = str(tmp_path / "check.safetensors")
    assert _main(bundle, "--dump", dump, "--onnx-dir", onnx_dir) == 0
    rows = {v["case"]: v for v in _lines(capsys)}
    assert set(rows) == {"forward_b1", "forward_b16", "lstm_b1", "ddim50"}
    for v in rows.values():
        assert v["check"] == "ort_vs_torch" and v["max_abs_diff"] < 1e-4 * max(1.0, v["max_abs"])
    from safetensors.torch import load_file
    t = load_file(dump)
    assert t["forward_b16.x"].shape == (16, unet.cfg.in_channels(), 50)
    assert torch.equal(t["forward_b16.t"], torch.full((16,), bench_torch.FORWARD_T))
    with torch.inference_mode():
        assert torch.equal(unet(t["forward_b1.x"], t["forward_b1.t"]), t["forward_b1.torch"])
        assert torch.equal(ort_lstm(t["lstm_b1.x"]), t["lstm_b1.ort"])

    cases = "forward_b1,lstm_b1,ddim50"
    assert _main(bundle, "--runtime", "ort", "--onnx-dir", onnx_dir, "--reps", "1",
                             "--warmup", "0", "--cases", cases) == 0
    lines = _lines(capsys)
    assert [v["case"] for v in lines] == cases.split(",")
    assert all(v["side"] == v["backend"] == "ort" for v in lines)
