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
from mib_ref.data import rotation_base


def test_golden_reproducible_and_consistent(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    golden.main(["--out", str(a)])
    golden.main(["--out", str(b)])
    names = sorted(os.listdir(a))
    assert names == sorted(os.listdir(b)) and len(names) == 10
    for n in names:
        assert filecmp.cmp(a / n, b / n, shallow=False), n
    assert sum(os.path.getsize(a / n) for n in names) < 8_000_000
    for case in ("unet_angles", "unet_cond", "unet_residual", "unet_long", "unet_hermite"):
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
    t = load_file(str(a / "unet_hermite.safetensors"))
    assert read_bundle(str(a / "unet_hermite.safetensors"))[1].cfg.base == "hermite"
    assert torch.equal(t["golden.base"], rotation_base("hermite", t["golden.q"], t["golden.known"] > 0.5))
    t = load_file(str(a / "base_hermite2.safetensors"))
    assert torch.equal(t["golden.base"], rotation_base("hermite2", t["golden.q"], t["golden.known"] > 0.5))
    assert not torch.equal(t["golden.base"], rotation_base("hermite", t["golden.q"], t["golden.known"] > 0.5))
    # --only writes the named case alone, with the same bytes
    golden.main(["--out", str(tmp_path / "only"), "--only", "unet_hermite"])
    assert sorted(os.listdir(tmp_path / "only")) == ["README.md", "unet_hermite.safetensors"]
    assert filecmp.cmp(a / "unet_hermite.safetensors", tmp_path / "only" / "unet_hermite.safetensors", shallow=False)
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


def _states_equal(a: dict, b: dict, path: str = "") -> None:
    """Every tensor and number of two checkpoint sub-states is identical."""
    assert type(a) is type(b), path
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _states_equal(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _states_equal(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    else:
        assert a == b, path


def test_base_dropout_hides_the_base_in_the_gaps_of_the_chosen_windows_only():
    torch.manual_seed(0)
    post = torch.randn(3, 7, 10)  # 6 base channels, then the known-frame mask
    known = torch.ones(3, 10, dtype=torch.bool)
    known[:, 3:6] = False
    known[2, 8] = False
    post[:, -1] = known.float()
    hide = torch.tensor([True, False, True])
    out = train.hide_base_in_gaps(post, known, hide)
    assert torch.equal(out[1], post[1])  # not chosen
    assert torch.equal(out[:, -1], post[:, -1])  # the mask is kept
    for b in (0, 2):
        gap = ~known[b]
        assert torch.all(out[b, :-1][:, gap] == 0)
        assert torch.equal(out[b, :-1][:, ~gap], post[b, :-1][:, ~gap])  # the context is kept
    with pytest.raises(SystemExit):
        train.unet_config(train.parse_args(["--train", "x", "--run-dir", "r", "--base-dropout", "0.5",
                                            "--no-residual"]), None)


def test_base_dropout_per_export_follows_each_windows_export(exports):
    tr, va = exports
    ex = train.load_train([tr, va], "0.5,0.5")
    p = train.window_dropout([0.0, 1.0], [tr, va], ex)
    n_tr = train.load_export(tr).n_windows
    assert p.shape == (ex.Q.shape[0],)
    assert (p[:n_tr] == 0.0).all() and (p[n_tr:] == 1.0).all()
    assert (train.window_dropout([0.25], [tr, va], ex) == 0.25).all()
    with pytest.raises(SystemExit):
        train.window_dropout([0.1, 0.2, 0.3], [tr, va], ex)
    with pytest.raises(SystemExit):
        train.parse_args(["--train", tr, "--run-dir", "r", "--base-dropout", "1.5"])


@pytest.mark.parametrize("net", ["unet", "lstm"])
def test_resume_gives_the_weights_of_an_uninterrupted_run(tmp_path, exports, net):
    """A run stopped at step 3 (with its checkpoint, as a session limit would) and resumed to step 7 ends
    with exactly the weights, EMA, optimiser and sampler state of a run that went to step 7 at once; two
    exports sampled by shares exercise the weighted sampler."""
    tr, va = exports
    size = (["--down-channels", "8,16,32", "--mirror", "0.5", "--slow", "0.3", "--hold", "0.2", "--base-dropout", "0.5"]
            if net == "unet"
            else ["--lstm-hidden", "16", "--lstm-layers", "1"])

    def cmd(run):
        return ["--train", tr, "--train", va, "--train-weights", "0.7,0.3", "--val", va, "--run-dir", str(run),
                "--net", net, "--batch", "8", "--max-steps", "7", "--warmup", "2", "--val-windows", "8",
                "--val-sample-windows", "4", "--val-sample-steps", "2", "--threads", "1"] + size

    train.main(cmd(tmp_path / "whole"))
    with pytest.raises(SystemExit) as stop:
        train.main(cmd(tmp_path / "split") + ["--stop-at-step", "3"])
    assert stop.value.code == train.PAUSED
    paused = torch.load(tmp_path / "split" / f"{net}.ckpt.pt", weights_only=False)
    assert paused["step"] == 3
    train.main(cmd(tmp_path / "split"))
    whole = torch.load(tmp_path / "whole" / f"{net}.ckpt.pt", weights_only=False)
    split = torch.load(tmp_path / "split" / f"{net}.ckpt.pt", weights_only=False)
    assert whole["step"] == split["step"] == 7
    for key in ("model", "ema", "opt", "rng", "samples"):
        _states_equal(whole[key], split[key], key)
    assert torch.equal(whole["torch_rng"], split["torch_rng"])
    # and the two runs did differ from a run with other sampling shares (the shares are used)
    other = cmd(tmp_path / "other")
    other[other.index("0.7,0.3")] = "0.3,0.7"
    train.main(other)
    o = torch.load(tmp_path / "other" / f"{net}.ckpt.pt", weights_only=False)
    assert any(not torch.equal(o["model"][k], whole["model"][k]) for k in whole["model"])



@pytest.mark.parametrize("net", ["unet", "lstm"])
def test_a_warm_start_begins_from_the_bundles_weights(tmp_path, exports, net):
    """--init-from: a new run's weights and EMA start as the bundle's (the committed candidate of an earlier
    session, when the run dir's checkpoint is gone); its provenance names the bundle; a bundle of another
    config is refused."""
    tr, va = exports
    sizes = {"unet": ["--down-channels", "8,16,32"], "lstm": ["--lstm-hidden", "16", "--lstm-layers", "1"]}

    def cmd(run, which, size, *extra):
        return ["--train", tr, "--val", va, "--run-dir", str(run), "--net", which, "--batch", "8", "--warmup", "1",
                "--val-windows", "8", "--val-sample-windows", "4", "--val-sample-steps", "2", "--threads", "1",
                *size, *extra]

    # the earlier session's bundle: both networks, 3 steps each
    for which in ("lstm", "unet"):
        train.main(cmd(tmp_path / "first", which, sizes[which], "--max-steps", "3"))
    bundle = str(tmp_path / "first" / "model.mib.safetensors")
    _, unet, lstm = read_bundle(bundle)
    src = (unet if net == "unet" else lstm).state_dict()

    warm = cmd(tmp_path / "warm", net, sizes[net], "--max-steps", "2", "--init-from", bundle)
    args = train.parse_args(warm)
    t = train.Trainer(args, train.load_train(args.train, args.train_weights), train.load_export(va))
    t.init_from(bundle)
    for name, module in (("model", t.model), ("ema", t.ema)):
        for k, v in module.state_dict().items():
            assert torch.equal(v, src[k]), (name, k)
    with pytest.raises(SystemExit) as stop:
        train.main(warm + ["--stop-at-step", "1"])
    assert stop.value.code == train.PAUSED
    train.main(warm)  # resumed: the bundle it writes still names the warm start's bundle
    ck = torch.load(tmp_path / "warm" / f"{net}.ckpt.pt", weights_only=False)
    assert ck["step"] == 2 and ck["provenance"]["init_from"]["bundle"] == os.path.abspath(bundle)
    if net == "unet":  # (a run of the LSTM alone writes no bundle)
        meta, _, _ = read_bundle(str(tmp_path / "warm" / "model.mib.safetensors"))
        assert meta["provenance"]["init_from"]["bundle"] == os.path.abspath(bundle)

    if net == "unet":  # a SLERP-base bundle starts a Hermite-base run: only the base differs
        herm = cmd(tmp_path / "herm", net, sizes[net], "--max-steps", "1", "--init-from", bundle, "--base", "hermite")
        train.main(herm)
        _, hu, _ = read_bundle(str(tmp_path / "herm" / "model.mib.safetensors"))
        assert hu.cfg.base == "hermite" and unet.cfg.base == "slerp"
    other = {"unet": ["--down-channels", "8,16,16"], "lstm": ["--lstm-hidden", "8", "--lstm-layers", "1"]}[net]
    with pytest.raises(SystemExit, match="differs"):
        train.main(cmd(tmp_path / "bad", net, other, "--max-steps", "1", "--init-from", bundle))


@pytest.mark.parametrize("objective", ["diffusion", "regress"])
def test_the_transformer_denoiser_trains_resumes_and_evaluates(tmp_path, exports, objective):
    """--arch transformer: the run writes a bundle the reader rebuilds as the same network (its forward equals
    the EMA weights'), a resumed run ends with an uninterrupted one's weights, and evaluate.py generates from
    it (regress in one pass). The UNet-only options are refused."""
    import evaluate
    from mib_ref.transformer import DenoiserTransformer, TransformerConfig

    tr, va = exports
    size = ["--arch", "transformer", "--objective", objective, "--d-model", "16", "--layers", "2", "--heads", "2",
            "--ff", "32"]

    def cmd(run):
        return ["--train", tr, "--val", va, "--run-dir", str(run), "--net", "unet", "--batch", "8", "--max-steps",
                "5", "--warmup", "2", "--val-windows", "8", "--val-sample-windows", "4", "--val-sample-steps", "2",
                "--threads", "1", "--residual", "--prediction", "x0", "--residual-scale", "32"] + size

    train.main(cmd(tmp_path / "whole"))
    with pytest.raises(SystemExit) as stop:
        train.main(cmd(tmp_path / "split") + ["--stop-at-step", "2"])
    assert stop.value.code == train.PAUSED
    train.main(cmd(tmp_path / "split"))
    whole = torch.load(tmp_path / "whole" / "unet.ckpt.pt", weights_only=False)
    split = torch.load(tmp_path / "split" / "unet.ckpt.pt", weights_only=False)
    for key in ("model", "ema", "opt", "rng"):
        _states_equal(whole[key], split[key], key)

    bundle = str(tmp_path / "whole" / "model.mib.safetensors")
    meta, net, _ = read_bundle(bundle)
    assert isinstance(net, DenoiserTransformer)
    assert meta["unet"]["arch"] == "transformer" and meta["unet"]["objective"] == objective
    ref = DenoiserTransformer(TransformerConfig.from_json(meta["unet"]))
    ref.load_state_dict(whole["ema"])
    ref.eval()
    x = torch.randn(3, net.cfg.in_channels(), net.cfg.window)
    t = torch.tensor([0.0, 10.0, 999.0])
    with torch.no_grad():
        assert torch.equal(net(x, t), ref(x, t))
        assert net(x[..., :20], t).shape == (3, 6 * net.cfg.n_joints, 20)

    rows = evaluate.main([bundle, "--data", va, "--gaps", "5", "--windows", "4", "--steps", "2"])
    assert {r["method"] for r in rows} >= {"interp", "model"}
    assert all(torch.isfinite(torch.tensor([r["l2q"], r["l2p"]])).all() for r in rows)

    with pytest.raises(SystemExit, match="--arch transformer needs"):
        train.main(cmd(tmp_path / "bad") + ["--variant", "cond"])
    if objective == "regress":
        with pytest.raises(SystemExit, match="--objective regress needs"):
            train.main(cmd(tmp_path / "bad2")[:-len(size)] + ["--objective", "regress", "--prediction", "epsilon"])


def test_a_regress_unet_is_marked_and_a_diffusion_unet_is_unchanged(tmp_path, exports):
    """--objective regress on the UNet: its bundle's config says so (mib refuses it) and evaluate.py generates in
    one pass; a diffusion UNet's config has no objective key, so the bundles mib runs are as before."""
    import evaluate

    tr, va = exports
    base = ["--train", tr, "--net", "unet", "--down-channels", "8,16,32", "--batch", "4", "--max-steps", "1",
            "--residual", "--prediction", "x0", "--residual-scale", "32"]
    train.main(base + ["--run-dir", str(tmp_path / "d")])
    train.main(base + ["--run-dir", str(tmp_path / "r"), "--objective", "regress"])
    assert "objective" not in read_bundle(str(tmp_path / "d" / "model.mib.safetensors"))[0]["unet"]
    b = str(tmp_path / "r" / "model.mib.safetensors")
    meta, unet, _ = read_bundle(b)
    assert meta["unet"]["objective"] == "regress" and unet.cfg.objective == "regress"
    one = evaluate.main([b, "--data", va, "--gaps", "5", "--windows", "2", "--steps", "1"])
    many = evaluate.main([b, "--data", va, "--gaps", "5", "--windows", "2", "--steps", "7"])
    assert one == many  # one pass whatever the step count


def test_evaluate_selects_windows_by_clip_name(tmp_path, exports):
    """evaluate.py --only / --skip: the left-out protocol's windows by clip name; nothing left is an error."""
    import evaluate

    tr, va = exports
    run = tmp_path / "r"
    train.main(["--train", tr, "--run-dir", str(run), "--net", "unet", "--down-channels", "8,16,32", "--batch", "4",
                "--max-steps", "1", "--ema", "0"])
    b = str(run / "model.mib.safetensors")
    assert evaluate.main([b, "--data", va, "--gaps", "5", "--windows", "2", "--steps", "2", "--only", "synthetic"])
    with pytest.raises(SystemExit, match="no window left"):
        evaluate.main([b, "--data", va, "--gaps", "5", "--steps", "2", "--skip", "synthetic"])


def test_evaluate_npss_is_the_reference_rule():
    """The proxy's NPSS: the real part of the DFT squared (not |X|²), zero for identical signals, and a
    by-hand value: a truth whose power is flat against a constant prediction (all power at k = 0)."""
    import evaluate

    x = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=torch.float64)[None, :, None]
    assert evaluate.npss(x, x) == 0.0
    flat = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)[None, :, None]
    const = torch.ones(1, 4, 1, dtype=torch.float64)
    # Truth [1, 0, 0, 0]: every bin has power 1, so its cumulative spectrum is 1/4, 1/2, 3/4, 1.
    # A constant's spectrum is all at k = 0: 1, 1, 1, 1. EMD = 3/4 + 1/2 + 1/4 = 1.5.
    assert abs(evaluate.npss(const, flat) - 1.5) < 1e-12
    # Truth [0, 1, 0, 0]: real parts 1, 0, −1, 0, so power 1, 0, 1, 0 (|X|² would be flat): 1/2, 1/2, 1, 1.
    # Against the constant: 1/2 + 1/2 = 1.
    assert abs(evaluate.npss(const, x) - 1.0) < 1e-12
    # A dimension with no power in the truth has no weight.
    two = torch.cat([x, torch.zeros_like(x)], -1)
    assert abs(evaluate.npss(torch.cat([const, const], -1), two) - 1.0) < 1e-12


def test_a_second_base_is_given_beside_the_first_and_hidden_with_it(tmp_path, exports):
    """--also-base: its channels follow the base's in cond_post, before the mask; the residual is still the
    first base's; --base-dropout hides both; the bundle's config names it and evaluate.py runs it. A UNet
    without it has no also_base key, so the bundles mib runs are as before."""
    import evaluate
    from mib_ref.data import load_export, unet_terms

    tr, va = exports
    ex = load_export(va)
    Q, X = ex.Q[:2].float(), ex.X[:2].float()
    known = torch.ones(2, Q.shape[1], dtype=torch.bool)
    known[:, 10:25] = False
    x0, _, post, qi = unet_terms("angles", True, Q, X, known, residual_scale=32.0, base="hermite2")
    x0b, _, postb, qib = unet_terms("angles", True, Q, X, known, residual_scale=32.0, base="hermite2",
                                    also_base="slerp")
    c = qi.shape[1]
    assert torch.equal(x0b, x0) and torch.equal(qib, qi)
    assert postb.shape[1] == 2 * c + 1 and torch.equal(postb[:, :c], qi) and torch.equal(postb[:, -1], post[:, -1])
    slerp = rotation_base("slerp", Q, known).reshape(2, Q.shape[1], -1).transpose(1, 2)
    assert torch.allclose(postb[:, c:2 * c], slerp)
    hidden = train.hide_base_in_gaps(postb, known, torch.tensor([True, False]))
    assert torch.all(hidden[0, :-1][:, ~known[0]] == 0) and torch.equal(hidden[1], postb[1])

    base = ["--train", tr, "--net", "unet", "--down-channels", "8,16,32", "--batch", "4", "--max-steps", "1",
            "--residual", "--prediction", "x0", "--residual-scale", "32", "--base", "hermite2"]
    train.main(base + ["--run-dir", str(tmp_path / "a"), "--also-base", "slerp", "--base-dropout", "0.5"])
    meta, unet, _ = read_bundle(str(tmp_path / "a" / "model.mib.safetensors"))
    assert meta["unet"]["also_base"] == "slerp" and unet.cfg.in_channels() == 6 * 22 * 3 + 1
    assert unet.conv0.weight.shape[1] == 6 * 22 * 3 + 1
    rows = evaluate.main([str(tmp_path / "a" / "model.mib.safetensors"), "--data", va, "--gaps", "5",
                          "--windows", "2", "--steps", "1"])
    assert all(torch.isfinite(torch.tensor(r["l2q"])) for r in rows)
    train.main(base + ["--run-dir", str(tmp_path / "b")])
    assert "also_base" not in read_bundle(str(tmp_path / "b" / "model.mib.safetensors"))[0]["unet"]
    with pytest.raises(SystemExit):
        train.unet_config(train.parse_args(["--train", "x", "--run-dir", "r", "--also-base", "slerp",
                                            "--no-residual"]), None)
    with pytest.raises(SystemExit):  # the transformer would leave the second base out without a word
        train.unet_config(train.parse_args(["--train", "x", "--run-dir", "r", "--also-base", "slerp",
                                            "--arch", "transformer"]), None)
