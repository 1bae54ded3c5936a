"""Golden fixtures are byte-reproducible and consistent with the bundle reader; one training run
(LSTM then UNet into one run dir) writes a loadable bundle; our checkpoint converter matches it."""

import filecmp
import json
import os

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file

import convert
import golden
import train
from mib_ref.bundle import read_bundle


def test_golden_reproducible_and_consistent(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    golden.main(["--out", str(a)])
    golden.main(["--out", str(b)])
    names = sorted(os.listdir(a))
    assert names == sorted(os.listdir(b)) and len(names) == 8
    for n in names:
        assert filecmp.cmp(a / n, b / n, shallow=False), n
    assert sum(os.path.getsize(a / n) for n in names) < 7_000_000
    for case in ("unet_angles", "unet_cond", "unet_residual", "unet_long"):
        p = str(a / f"{case}.safetensors")
        t = load_file(p)
        _, unet, _ = read_bundle(p)
        with torch.no_grad():
            out = unet(t["golden.input"], t["golden.t"])
        assert torch.equal(out, t["golden.output"])
        with safe_open(p, "pt") as f:
            assert json.loads(f.metadata()["mib_golden"])["case"] == case
        # a skipped BatchNorm would be visible: running stats are not the identity
        assert t["unet.downs.0.bnorm1.running_var"].sub(1).abs().max() > 0.1
    t = load_file(str(a / "lstm.safetensors"))
    _, _, lstm = read_bundle(str(a / "lstm.safetensors"))
    with torch.no_grad():
        assert torch.equal(lstm(t["golden.input"]), t["golden.output"])


def test_training_runs_and_writes_bundle(tmp_path, exports):
    tr, va = exports
    run = str(tmp_path / "run")
    common = ["--train", tr, "--val", va, "--run-dir", run, "--batch", "8", "--log-every", "1",
              "--val-windows", "8", "--val-sample-windows", "4", "--val-sample-steps", "2"]
    train.main(common + ["--net", "lstm", "--lstm-hidden", "16", "--lstm-layers", "1", "--max-steps", "2"])
    train.main(common + ["--net", "unet", "--down-channels", "8,16,32", "--max-steps", "2", "--bf16", "--f16-bundle"])
    meta, unet, lstm = read_bundle(os.path.join(run, "model.mib.safetensors"))
    assert meta["unet"]["residual"] and meta["unet"]["down_channels"] == [8, 16, 32] and lstm is not None
    assert meta["max_gap"] == 30 and meta["provenance"]["steps"] == 2 and meta["provenance"]["lstm_steps"] == 2
    assert len(meta["stats"]["pos_mean"]) == 66 and meta["canonical"]["trajectory_joint"] == 1
    recs = [json.loads(x) for x in open(os.path.join(run, "unet_log.jsonl"))]
    losses = [r["loss"] for r in recs if r["kind"] == "train"]
    assert len(losses) == 2 and all(torch.isfinite(torch.tensor(losses)))
    val = [r for r in recs if r["kind"] == "val"][-1]
    assert set(val["loss_by_gap"]) == {"5", "10", "15", "20", "30"} and "sample_rot6_l2_by_gap" in val
    # resume: the same command continues from step 2
    train.main(common + ["--net", "unet", "--down-channels", "8,16,32", "--max-steps", "3", "--bf16", "--f16-bundle"])
    assert read_bundle(os.path.join(run, "model.mib.safetensors"))[0]["provenance"]["steps"] == 3
    # our checkpoints → bundle through convert.py gives the same weights (f32 here)
    out = str(tmp_path / "ours.mib.safetensors")
    assert convert.main(["ours", "--unet", os.path.join(run, "unet.ckpt.pt"), "--lstm",
                         os.path.join(run, "lstm.ckpt.pt"), "--export", tr, "-o", out]) == 0
    ema = torch.load(os.path.join(run, "unet.ckpt.pt"), weights_only=False)["ema"]
    got = load_file(out)
    assert torch.equal(got["unet.conv0.weight"], ema["conv0.weight"])


def test_report_curriculum_trains(tmp_path, exports):
    tr, va = exports
    train.main(["--train", tr, "--run-dir", str(tmp_path / "r"), "--net", "unet", "--variant", "cond",
                "--no-residual", "--curriculum", "report", "--curriculum-increment", "1",
                "--down-channels", "8,16,32", "--batch", "4", "--max-steps", "3", "--ema", "0"])
    meta, _, lstm = read_bundle(str(tmp_path / "r" / "model.mib.safetensors"))
    assert meta["unet"]["variant"] == "cond" and not meta["unet"]["residual"] and lstm is None


def test_augmented_four_level_training_and_exclude(tmp_path, exports):
    tr, va = exports
    common = ["--train", tr, "--val", va, "--net", "unet", "--down-channels", "8,16,32,32", "--batch", "8",
              "--val-windows", "8", "--val-sample-windows", "4", "--val-sample-steps", "2", "--max-steps", "2",
              "--mirror", "0.5", "--slow", "0.5", "--hold", "0.5", "--max-gap", "40"]
    train.main(common + ["--run-dir", str(tmp_path / "a"), "--exclude", "no-such-clip"])
    meta, _, _ = read_bundle(str(tmp_path / "a" / "model.mib.safetensors"))
    assert meta["unet"]["down_channels"] == [8, 16, 32, 32] and meta["max_gap"] == 40
    assert meta["provenance"]["unet_train_args"]["mirror"] == 0.5
    start = json.loads(open(tmp_path / "a" / "unet_log.jsonl").readline())
    assert start["mirror_fk_error"] is not None and start["mirror_fk_error"] < 1e-2
    # leaving out every clip leaves nothing to train on
    with pytest.raises(SystemExit, match="leaves no training window"):
        train.main(common + ["--run-dir", str(tmp_path / "b"), "--exclude", "synthetic"])
