"""Bundle round trip and the converter: our checkpoints, the report's Lightning checkpoints, refusals."""

import torch
import pytest

import convert
from golden import randomise_bn
from mib_ref.bundle import make_meta, read_bundle, write_bundle
from mib_ref.diffusion import Schedule
from mib_ref.lstm import LstmConfig, PositionLSTM
from mib_ref.unet import SimpleUnet, UnetConfig

J, N = 22, 50


def _meta(ucfg, lcfg):
    sk = {"names": [f"j{i}" for i in range(J)], "parents": [-1] + list(range(J - 1)), "offsets": [[0, 0, 0]] * J}
    return make_meta(ucfg, lcfg, Schedule(), sk, {"trajectory_joint": 1, "forward_axis": [0, 0, 1], "facing_frame": 9},
                     {"pos_mean": [0.0] * 66, "pos_std": [1.0] * 66}, 15, {"data": "test"})


def _nets(variant="angles", residual=True, down=(16, 32, 64)):
    torch.manual_seed(0)
    ucfg = UnetConfig(variant=variant, down_channels=list(down), residual=residual)
    unet = SimpleUnet(ucfg)
    randomise_bn(unet, torch.Generator().manual_seed(1))
    lcfg = LstmConfig(hidden=16, num_layers=2, residual=True)
    return ucfg, unet.eval(), lcfg, PositionLSTM(lcfg).eval()


@pytest.mark.parametrize("variant,residual", [("angles", False), ("cond", False), ("angles", True)])
def test_bundle_round_trip(tmp_path, variant, residual):
    ucfg, unet, lcfg, lstm = _nets(variant, residual)
    p = str(tmp_path / "m.mib.safetensors")
    write_bundle(p, _meta(ucfg, lcfg), unet.state_dict(), lstm.state_dict())
    meta, unet2, lstm2 = read_bundle(p)
    assert meta["unet"] == ucfg.to_json() and meta["lstm"] == lcfg.to_json()
    x, t = torch.randn(2, ucfg.in_channels(), N), torch.tensor([3.0, 700.0])
    xl = torch.randn(2, 3 * J, N)
    with torch.no_grad():
        assert torch.equal(unet(x, t), unet2(x, t))
        assert torch.equal(lstm(xl), lstm2(xl))
    from safetensors.torch import load_file
    names = set(load_file(p))
    assert "unet.downs.0.bnorm1.running_var" in names and "lstm.temporal_processing.weight_hh_l1" in names
    assert not any(n.endswith("num_batches_tracked") for n in names)


def test_bundle_f16(tmp_path):
    ucfg, unet, lcfg, lstm = _nets()
    p = str(tmp_path / "m.mib.safetensors")
    write_bundle(p, _meta(ucfg, None), unet.state_dict(), f16=True)
    _, unet2, lstm2 = read_bundle(p)
    assert lstm2 is None
    x, t = torch.randn(2, ucfg.in_channels(), N), torch.tensor([3.0, 700.0])
    with torch.no_grad():
        assert (unet(x, t) - unet2(x, t)).abs().max() < 2e-2


def _lightning_files(tmp_path, unet_sd, lstm_sd, hp):
    u, l_ = str(tmp_path / "unet.ckpt"), str(tmp_path / "lstm.ckpt")
    torch.save({"epoch": 3, "global_step": 1234, "state_dict": {"model." + k: v for k, v in unet_sd.items()},
                "hyper_parameters": hp}, u)
    torch.save({"epoch": 3, "global_step": 99, "state_dict": dict(lstm_sd),
                "hyper_parameters": {"hidden_size": 256, "num_layers": 3}}, l_)
    return u, l_


def test_report_lightning_checkpoint_converts(tmp_path, exports):
    """The report's exact configuration, random init, converts with no manual step."""
    torch.manual_seed(0)
    ucfg = UnetConfig(variant="cond", n_joints=22, window=50, time_emb_dim=32,
                      down_channels=[256, 512, 1024], kernel_size=5)
    unet = SimpleUnet(ucfg)
    randomise_bn(unet, torch.Generator().manual_seed(1))
    unet.eval()
    lstm = PositionLSTM(LstmConfig(n_joints=22, window=50, hidden=256, num_layers=3)).eval()
    hp = {"beta_start": 1e-4, "beta_end": 0.02, "n_diffusion_timesteps": 1000, "lr": 1e-4, "gap_size": 15,
          "type_masking": "continued", "time_emb_dim": 32, "window": 50, "n_joints": 22,
          "down_channels": [256, 512, 1024], "type_model": "unet"}
    u, l_ = _lightning_files(tmp_path, unet.state_dict(), lstm.state_dict(), hp)
    out = str(tmp_path / "report.mib.safetensors")
    assert convert.main(["lightning", "--unet", u, "--lstm", l_, "--export", exports[0], "-o", out]) == 0
    meta, unet2, lstm2 = read_bundle(out)
    assert meta["unet"] == ucfg.to_json()
    assert meta["lstm"] == {"n_joints": 22, "window": 50, "hidden": 256, "num_layers": 3, "residual": False}
    assert meta["schedule"] == {"kind": "linear", "steps": 1000, "beta_start": 1e-4, "beta_end": 0.02}
    assert meta["provenance"]["steps"] == 1234
    x, t = torch.randn(1, ucfg.in_channels(), 50), torch.tensor([500.0])
    xl = torch.randn(1, 66, 50)
    with torch.no_grad():
        assert torch.equal(unet(x, t), unet2(x, t))
        assert torch.equal(lstm(xl), lstm2(xl))


def _small_lightning(tmp_path, mutate):
    ucfg, unet, lcfg, lstm = _nets("angles", False)
    sd = dict(unet.state_dict())
    mutate(sd)
    lsd = PositionLSTM(LstmConfig(hidden=16, num_layers=2)).state_dict()
    return _lightning_files(tmp_path, sd, lsd, {"window": 50, "n_joints": 22})


@pytest.mark.parametrize("mutate,needle", [
    (lambda sd: sd.__setitem__("downs.1.conv2.weight", torch.zeros(64, 64, 3)), "downs.1.conv2.weight"),
    (lambda sd: sd.pop("ups.0.bnorm2.running_mean"), "ups.0.bnorm2.running_mean"),
    (lambda sd: sd.__setitem__("ups.0.extra.weight", torch.zeros(3)), "ups.0.extra.weight"),
    (lambda sd: sd.__setitem__("conv0.weight", torch.zeros(16, 100, 5)), "conv0.weight"),
    (lambda sd: sd.pop("time_mlp.1.weight"), "time_mlp.1.weight"),
])
def test_mismatched_checkpoint_refused(tmp_path, exports, capsys, mutate, needle):
    u, l_ = _small_lightning(tmp_path, mutate)
    out = tmp_path / "bad.mib.safetensors"
    assert convert.main(["lightning", "--unet", u, "--lstm", l_, "--export", exports[0], "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.startswith("convert: error:")
    assert not out.exists()


def test_hyper_parameters_disagreeing_refused(tmp_path, exports, capsys):
    ucfg, unet, _, _ = _nets("angles", False)
    u, l_ = _lightning_files(tmp_path, unet.state_dict(), PositionLSTM(LstmConfig(hidden=8, num_layers=1)).state_dict(),
                             {"window": 50, "down_channels": [32, 64, 128]})
    assert convert.main(["lightning", "--unet", u, "--export", exports[0], "-o", str(tmp_path / "x")]) == 2
    assert "down_channels" in capsys.readouterr().err


def test_merge(tmp_path):
    ucfg, unet, lcfg, lstm = _nets()
    a, b, c = (str(tmp_path / f"{n}.mib.safetensors") for n in "abc")
    write_bundle(a, _meta(ucfg, None), unet.state_dict())
    write_bundle(b, _meta(ucfg, lcfg), unet.state_dict(), lstm.state_dict())
    assert convert.main(["merge", a, b, "-o", c]) == 0
    meta, _, lstm2 = read_bundle(c)
    xl = torch.randn(1, 66, 50)
    with torch.no_grad():
        assert torch.equal(lstm(xl), lstm2(xl))
