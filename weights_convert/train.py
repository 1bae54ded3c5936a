"""Train the rotation UNet or the position LSTM on ``mib export`` tensors and write a mib bundle.

One invocation trains one network (``--net unet`` or ``--net lstm``) in ``--run-dir``. Every
checkpoint (``<net>.ckpt.pt``, every ``--ckpt-every-min`` minutes and at the end) is followed by
writing ``model.mib.safetensors`` in the run dir from the EMA weights of every network checkpointed
there, so running ``--net lstm`` and ``--net unet`` into the same run dir yields one bundle with both
(the UNet is required for a bundle). Rerunning the same command resumes from the checkpoint; the
``--time-budget-min`` counts total training wall time across resumes. Logs go to
``<net>_log.jsonl`` (train loss every ``--log-every`` steps, validation loss per gap length at every
checkpoint, plus DDIM sample error vs interpolation for the UNet).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import subprocess
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from mib_ref.augment import Augment, Mirror  # noqa: E402
from mib_ref.bundle import make_meta, read_bundle, write_bundle  # noqa: E402
from mib_ref.data import (BASES, ReportCurriculum, centred_mask, load_export, lstm_terms, ortho6d_to_matrix,  # noqa: E402
                          ortho6d_to_quat, matrix_to_ortho6d, random_masks, denoiser_terms, unflat_cf)
from mib_ref.diffusion import Schedule, generate, q_sample  # noqa: E402
from mib_ref.lstm import LstmConfig, PositionLSTM  # noqa: E402
from mib_ref.transformer import TransformerConfig, build_denoiser, config_from_json  # noqa: E402
from mib_ref.unet import UnetConfig, assemble_input  # noqa: E402

VAL_GAPS = (5, 10, 15, 20, 30)
# Exit code of an invocation stopped by --session-min or --stop-at-step before the end of training.
PAUSED = 75


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", required=True, action="append",
                    help="mib export of the training split; repeat to train on several exports (one skeleton and "
                         "window), sampled by --train-weights")
    ap.add_argument("--train-weights", default="",
                    help="comma-separated sampling shares of the --train exports, e.g. 0.7,0.3 [default: in "
                         "proportion to their windows]")
    ap.add_argument("--val", help="mib export of the validation split")
    ap.add_argument("--net", choices=["unet", "lstm"], default="unet")
    ap.add_argument("--run-dir", required=True)
    ap.add_argument("--variant", choices=["angles", "cond"], default="angles")
    ap.add_argument("--residual", action=argparse.BooleanOptionalAction, default=True,
                    help="predict the difference from interpolation (ours; --no-residual = report)")
    ap.add_argument("--residual-scale", type=float, default=32.0,
                    help="residual only: x_0 = scale * (Q - Q_interp), so x_0 is not tiny next to unit noise")
    ap.add_argument("--base", choices=list(BASES), default="slerp",
                    help="residual only: the rotation base the network corrects: SLERP between the keys, the "
                         "velocity-aware cubic Hermite (mib_ref.data.hermite_rotations), or hermite2, whose share "
                         "of the keys' velocity falls with the square of the gap beyond 15 frames")
    ap.add_argument("--also-base", choices=list(BASES), default=None,
                    help="residual only, research: give the network a second rotation base beside --base (its "
                         "channels before the mask; hidden with the base by --base-dropout); the residual is still "
                         "from --base. `mib` does not run such a network")
    ap.add_argument("--prediction", choices=["epsilon", "x0"], default="x0",
                    help="UNet output: the noise (report) or the clean x_0 (ours; loss on x_0)")
    ap.add_argument("--arch", choices=["unet", "transformer"], default="unet",
                    help="rotation denoiser: the report's 1-D UNet, or a transformer over frames (research; "
                         "mib cannot run it yet)")
    ap.add_argument("--objective", choices=["diffusion", "regress"], default="diffusion",
                    help="diffusion, or deterministic regression of the residual (a research control; mib runs only "
                         "diffusion UNets)")
    ap.add_argument("--d-model", type=int, default=192, help="transformer width")
    ap.add_argument("--layers", type=int, default=6, help="transformer layers")
    ap.add_argument("--heads", type=int, default=4, help="transformer attention heads")
    ap.add_argument("--ff", type=int, default=768, help="transformer feed-forward width")
    ap.add_argument("--dropout", type=float, default=0.1, help="transformer dropout")
    ap.add_argument("--down-channels", default="64,128,256")
    ap.add_argument("--kernel-size", type=int, default=5)
    ap.add_argument("--time-emb-dim", type=int, default=32)
    ap.add_argument("--lstm-hidden", type=int, default=256)
    ap.add_argument("--lstm-layers", type=int, default=3)
    ap.add_argument("--steps", type=int, default=1000, help="diffusion steps")
    ap.add_argument("--batch", type=int, default=192)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--lr-min-frac", type=float, default=0.05, help="cosine decay floor, fraction of --lr")
    ap.add_argument("--warmup", type=int, default=200, help="linear warm-up steps")
    ap.add_argument("--weight-decay", type=float, default=1e-4)
    ap.add_argument("--ema", type=float, default=0.999, help="EMA decay of the weights (0 = off)")
    ap.add_argument("--max-gap", type=int, default=30)
    ap.add_argument("--min-gap", type=int, default=1)
    ap.add_argument("--two-gap-prob", type=float, default=0.15)
    ap.add_argument("--curriculum", choices=["random", "report"], default="random",
                    help="random: gap 1..max-gap anywhere (ours); report: centred, growing to 15")
    ap.add_argument("--curriculum-increment", type=int, default=4000,
                    help="report curriculum threshold growth (report: 4000 UNet, 2000 LSTM)")
    ap.add_argument("--mirror", type=float, default=0.0, metavar="P",
                    help="UNet: mirror a window left/right with probability P (mib_ref/augment.py)")
    ap.add_argument("--slow", type=float, default=0.0, metavar="P",
                    help="UNet: time-warp a window to --min-speed..1x speed with probability P")
    ap.add_argument("--min-speed", type=float, default=0.5)
    ap.add_argument("--hold", type=float, default=0.0, metavar="P",
                    help="UNet: freeze a window before or after a random frame with probability P")
    ap.add_argument("--base-dropout", type=dropout_shares, default=[0.0], metavar="P[,P…]",
                    help="with probability P per training window, hide the base rotations in its gap "
                         "frames (the known frames stay): the network must read the motion from the context; "
                         "one P for every window, or one per --train export")
    ap.add_argument("--exclude", default="",
                    help="comma-separated substrings: training windows of clips whose name contains one are dropped "
                         "(leave-actions-out validation)")
    ap.add_argument("--bf16", action="store_true", help="bfloat16 autocast")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--time-budget-min", type=float, default=60.0)
    ap.add_argument("--max-steps", type=int, default=0,
                    help="0 = until the time budget; otherwise the learning-rate schedule runs over these steps "
                         "(so a resumed run gives exactly the weights of an uninterrupted one)")
    ap.add_argument("--ckpt-every-min", type=float, default=5.0)
    ap.add_argument("--session-min", type=float, default=0.0,
                    help="stop this invocation after this many minutes of wall time with a checkpoint (exit code "
                         f"{PAUSED}); rerunning the same command resumes (0 = no limit)")
    ap.add_argument("--stop-at-step", type=int, default=0,
                    help=f"stop this invocation at this step with a checkpoint (exit code {PAUSED}), as a session "
                         "limit would; for tests and split runs (0 = no stop)")
    ap.add_argument("--log-every", type=int, default=50)
    ap.add_argument("--val-windows", type=int, default=512)
    ap.add_argument("--val-sample-windows", type=int, default=128)
    ap.add_argument("--val-sample-steps", type=int, default=10, help="DDIM steps of the sample check (0 = off)")
    ap.add_argument("--f16-bundle", action="store_true", help="store bundle weights as F16")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--init-from", metavar="BUNDLE",
                    help="a new run starts from this bundle's weights of --net (same config), e.g. the committed "
                         "candidate of an earlier session; optimiser, EMA and schedule start afresh (a warm start, "
                         "not an exact resume: that is the run dir's checkpoint). Ignored when resuming")
    ap.add_argument("--bench-seconds", type=float, default=0,
                    help="only measure training throughput for this long, write nothing")
    return ap.parse_args(argv)


# ---------------------------------------------------------------------------------------------


def unet_config(args, ex):
    """The rotation denoiser's config (a ``UnetConfig`` or, with ``--arch transformer``, a
    ``TransformerConfig``)."""
    if args.arch == "transformer":
        if args.base != "slerp" or args.also_base:
            raise SystemExit("--arch transformer trains on the SLERP base only (no --base, no --also-base)")
        if args.variant != "angles" or args.prediction != "x0" or not args.residual:
            raise SystemExit("--arch transformer needs --variant angles --prediction x0 --residual")
        return TransformerConfig(n_joints=ex.Q.shape[2], window=ex.Q.shape[1], d_model=args.d_model,
                                 layers=args.layers, heads=args.heads, ff=args.ff, dropout=args.dropout,
                                 residual=True, residual_scale=args.residual_scale, objective=args.objective)
    if args.objective != "diffusion" and (args.prediction != "x0" or not args.residual):
        raise SystemExit("--objective regress needs --prediction x0 --residual")
    if args.base != "slerp" and not args.residual:
        raise SystemExit(f"--base {args.base} needs --residual")
    if args.also_base and not args.residual:
        raise SystemExit(f"--also-base {args.also_base} needs --residual")
    if any(p > 0 for p in args.base_dropout) and not args.residual:
        raise SystemExit("--base-dropout needs --residual (without it the network sees no base)")
    return UnetConfig(variant=args.variant, n_joints=ex.Q.shape[2], window=ex.Q.shape[1],
                      time_emb_dim=args.time_emb_dim,
                      down_channels=[int(c) for c in str(args.down_channels).split(",")],
                      kernel_size=args.kernel_size, residual=args.residual,
                      residual_scale=args.residual_scale if args.residual else 1.0,
                      prediction=args.prediction, objective=args.objective, base=args.base,
                      also_base=args.also_base or "")


def lstm_config(args, ex) -> LstmConfig:
    return LstmConfig(n_joints=ex.Q.shape[2], window=ex.Q.shape[1], hidden=args.lstm_hidden,
                      num_layers=args.lstm_layers, residual=args.residual)


def dropout_shares(text: str) -> list[float]:
    """``--base-dropout``: probabilities in [0, 1], comma-separated."""
    try:
        ps = [float(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not a list of probabilities") from None
    if not ps or any(not 0.0 <= p <= 1.0 for p in ps):
        raise argparse.ArgumentTypeError(f"{text!r}: each probability must be between 0 and 1")
    return ps


def window_dropout(ps: list[float], paths: list[str], ex) -> np.ndarray:
    """The ``--base-dropout`` probability of every window of ``ex``: one for all, or each window's
    --train export's (found by the export name that prefixes its clip's name, as load_train
    writes it)."""
    n = ex.Q.shape[0]
    if len(ps) == 1:
        return np.full(n, ps[0])
    if len(ps) != len(paths):
        raise SystemExit(f"--base-dropout: {len(ps)} probabilities for {len(paths)} --train exports")
    names = [os.path.basename(p) for p in paths]
    if len(set(names)) != len(names):
        raise SystemExit("--base-dropout per export needs --train exports with distinct file names")
    clips = ex.meta.get("clips", [])
    per_clip = np.array([ps[names.index(c.split(":", 1)[0])] for c in clips])
    return per_clip[ex.window_clip.numpy()]


def hide_base_in_gaps(post: torch.Tensor, known: torch.Tensor, hide: torch.Tensor) -> torch.Tensor:
    """``cond_post`` (the base's channels, then the known-frame mask) with the base zeroed in the
    gap frames of the windows where ``hide`` is set; the known frames and the mask are unchanged."""
    gap = (~known.to(torch.bool)) & hide.to(torch.bool)[:, None]
    base = post[:, :-1, :].masked_fill(gap[:, None, :], 0.0)
    return torch.cat([base, post[:, -1:, :]], dim=1)


def masked_mse(pred: torch.Tensor, target: torch.Tensor, known: torch.Tensor) -> torch.Tensor:
    """MSE over generated frames, averaged per sample first so every gap length weighs the same."""
    gen = (~known.to(torch.bool)).to(pred.dtype)[:, None, :]
    se = ((pred.float() - target.float()) ** 2 * gen).sum(dim=(1, 2))
    return (se / (gen.sum(dim=(1, 2)) * pred.shape[1]).clamp(min=1)).mean()


class Trainer:
    def __init__(self, args, ex_train, ex_val=None):
        self.args, self.ex, self.val = args, ex_train, ex_val
        self.dev = torch.device(args.device)
        self.sched = Schedule(steps=args.steps)
        # Seeded before the networks are built: their initial weights depend on the seed alone.
        torch.manual_seed(args.seed)
        if args.net == "unet":
            self.cfg = unet_config(args, ex_train)
            self.model = build_denoiser(self.cfg)
        else:
            self.cfg = lstm_config(args, ex_train)
            self.model = PositionLSTM(self.cfg)
        self.model.to(self.dev)
        self.ema = copy.deepcopy(self.model).eval() if args.ema > 0 else None
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
        self.rng = np.random.default_rng(args.seed)
        # Sampling probability of each training window (None: uniform, the single-export case).
        self.window_p = getattr(ex_train, "window_p", None)
        # Per training window, the probability that its base is hidden (None: never).
        self.base_dropout = (window_dropout(args.base_dropout, args.train, ex_train)
                             if args.net == "unet" and any(p > 0 for p in args.base_dropout) else None)
        self.curriculum = ReportCurriculum(args.curriculum_increment, 15) if args.curriculum == "report" else None
        self.step, self.elapsed, self.samples = 0, 0.0, 0
        self.Q = ex_train.Q.to(self.dev)
        self.X = ex_train.X.to(self.dev)
        # quaternions of every training frame, once (interpolation then only gathers and SLERPs)
        self.quat = (torch.cat([ortho6d_to_quat(c) for c in ex_train.Q.split(1024)]).float().to(self.dev)
                     if args.net == "unet" and args.residual else None)
        self.last_val = {}
        self.augment = None
        self.mirror_fk_error = None  # FK error of the fitted mirror (export units), logged at start
        if args.net == "unet" and (args.mirror > 0 or args.slow > 0 or args.hold > 0):
            sk = ex_train.meta["skeleton"]
            mirror = Mirror(sk["names"], sk["parents"], sk["offsets"], ex_train.Q) if args.mirror > 0 else None
            self.augment = Augment(mirror, args.mirror, args.slow, args.hold, args.min_speed)
            if mirror is not None:
                self.mirror_fk_error = mirror.fk_error(ex_train.Q[:256], ex_train.X[:256])

    # -- one optimisation step
    def masks(self, b: int) -> torch.Tensor:
        n = self.Q.shape[1]
        if self.curriculum is not None:
            return self.curriculum.masks(self.rng, b, n, self.step)
        return random_masks(self.rng, b, n, self.args.max_gap, self.args.min_gap, self.args.two_gap_prob)

    def lr_at(self) -> float:
        a = self.args
        if self.step < a.warmup:
            return a.lr * (self.step + 1) / a.warmup
        # With a step count the schedule depends on steps only (exactly reproducible on resume);
        # otherwise on training wall time.
        prog = self.step / a.max_steps if a.max_steps else self.elapsed / (a.time_budget_min * 60)
        prog = min(max(prog, 0.0), 1.0)
        lo = a.lr * a.lr_min_frac
        return lo + 0.5 * (a.lr - lo) * (1 + math.cos(math.pi * prog))

    def loss_on(self, model, Q, X, known, t=None, noise=None, quat=None, hide_base=None) -> torch.Tensor:
        """The training loss of one batch. ``hide_base`` (``[B]`` bool, or None): the windows whose
        base rotations are zeroed in their gap frames (``--base-dropout``)."""
        a = self.args
        with torch.autocast(device_type=self.dev.type, dtype=torch.bfloat16, enabled=a.bf16):
            if a.net == "unet":
                x0, pre, post, _ = denoiser_terms(self.cfg, Q, X, known, quat)
                if hide_base is not None:
                    post = hide_base_in_gaps(post, known, hide_base)
                if self.cfg.objective == "regress":
                    t = torch.zeros((Q.shape[0],), dtype=torch.long, device=self.dev)
                    xt = torch.zeros_like(x0)
                else:
                    if t is None:
                        t = torch.randint(0, self.sched.steps, (Q.shape[0],), device=self.dev)
                    if noise is None:
                        noise = torch.randn_like(x0)
                    xt = q_sample(self.sched, x0, t, noise, known)
                pred = model(assemble_input(self.cfg, xt, pre, post), t.float())
                return masked_mse(pred, x0 if self.cfg.prediction == "x0" else noise, known)
            inp, target, _ = lstm_terms(self.cfg.residual, X, known)
            return masked_mse(model(inp), target, known)

    def train_step(self) -> float:
        a = self.args
        if self.window_p is None:
            idx = torch.from_numpy(self.rng.integers(0, self.Q.shape[0], a.batch)).to(self.dev)
        else:
            idx = torch.from_numpy(self.rng.choice(self.Q.shape[0], a.batch, p=self.window_p)).to(self.dev)
        known = self.masks(a.batch).to(self.dev)
        self.model.train()
        for g in self.opt.param_groups:
            g["lr"] = self.lr_at()
        Q, quat = self.Q[idx], self.quat[idx] if self.quat is not None else None
        if self.augment is not None:
            Q = self.augment(self.rng, Q)
            quat = ortho6d_to_quat(Q).float() if self.quat is not None else None
        hide = None
        if self.base_dropout is not None:
            hide = torch.from_numpy(self.rng.random(a.batch) < self.base_dropout[idx.cpu().numpy()]).to(self.dev)
        loss = self.loss_on(self.model, Q, self.X[idx], known, quat=quat, hide_base=hide)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), 1.0)
        self.opt.step()
        if self.ema is not None:
            d = min(a.ema, (1 + self.step) / (10 + self.step))
            with torch.no_grad():
                for pe, pm in zip(self.ema.parameters(), self.model.parameters()):
                    pe.lerp_(pm, 1 - d)
                for be, bm in zip(self.ema.buffers(), self.model.buffers()):
                    be.copy_(bm)
        self.step += 1
        self.samples += a.batch
        return float(loss.detach())

    def export_model(self):
        return self.ema if self.ema is not None else self.model

    # -- validation: fixed windows, centred gaps, fixed t and noise
    @torch.no_grad()
    def validate(self) -> dict:
        if self.val is None:
            return {}
        a = self.args
        g = torch.Generator().manual_seed(1234)
        W, N = self.val.Q.shape[:2]
        sel = torch.randperm(W, generator=g)[: min(a.val_windows, W)]
        Q, X = self.val.Q[sel].to(self.dev), self.val.X[sel].to(self.dev)
        model = self.export_model().eval()
        out = {"step": self.step, "loss_by_gap": {}}
        for gap in VAL_GAPS:
            if gap > N - 2:
                continue
            known = centred_mask(N, gap).expand(len(sel), N).to(self.dev)
            losses = []
            for s in range(0, len(sel), 256):
                q, x, k = Q[s:s + 256], X[s:s + 256], known[s:s + 256]
                t = torch.randint(0, self.sched.steps, (len(q),), generator=g).to(self.dev)
                nz = torch.randn(q.shape[0], q.shape[2] * 6, N, generator=g).to(self.dev)
                losses.append(float(self.loss_on(model, q, x, k, t, nz)) * len(q))
            out["loss_by_gap"][str(gap)] = sum(losses) / len(sel)
        if a.net == "lstm":  # reference: the loss of predicting zero (interpolation / zeros)
            out["baseline_by_gap"] = {}
            for gap in VAL_GAPS:
                if gap > N - 2:
                    continue
                known = centred_mask(N, gap).expand(len(sel), N).to(self.dev)
                inp, target, _ = lstm_terms(self.cfg.residual, X, known)
                out["baseline_by_gap"][str(gap)] = float(masked_mse(torch.zeros_like(target), target, known))
        elif a.val_sample_steps > 0:
            out.update(self.sample_check(model, Q[: a.val_sample_windows], X[: a.val_sample_windows], g))
        return out

    def sample_check(self, model, Q, X, g) -> dict:
        """DDIM sample of the gap vs ground truth: mean per-frame L2 of the Gram–Schmidt'd ortho6D over
        all joints, for the model and for interpolation (a cheap proxy of L2Q)."""
        a, N, J = self.args, Q.shape[1], Q.shape[2]
        res_m, res_i = {}, {}
        for gap in VAL_GAPS:
            if gap > N - 2:
                continue
            known1 = centred_mask(N, gap).to(self.dev)
            known = known1.expand(Q.shape[0], N)
            x0, pre, post, qi = denoiser_terms(self.cfg, Q, X, known)
            z = torch.randn(x0.shape, generator=g).to(self.dev)

            def fn(x, t):
                with torch.autocast(device_type=self.dev.type, dtype=torch.bfloat16, enabled=a.bf16):
                    return model(assemble_input(self.cfg, x, pre, post), t).float()

            x = generate(fn, self.sched, x0, known1, z, a.val_sample_steps, prediction=self.cfg.prediction,
                         objective=self.cfg.objective)
            q_hat = x / self.cfg.residual_scale + qi if self.cfg.residual else x
            gen = ~known1

            def err(q6):
                r = matrix_to_ortho6d(ortho6d_to_matrix(unflat_cf(q6, J)))
                d = (r - Q).reshape(Q.shape[0], N, -1).norm(dim=-1)
                return float(d[:, gen].mean())

            res_m[str(gap)] = err(q_hat)
            if self.cfg.residual:
                res_i[str(gap)] = err(qi)
            else:
                from mib_ref.data import flat_cf, interpolate
                res_i[str(gap)] = err(flat_cf(interpolate(Q, X, known)[0]))
        return {"sample_rot6_l2_by_gap": res_m, "interp_rot6_l2_by_gap": res_i}

    def init_from(self, path: str) -> dict:
        """Weights of ``--net`` (model and EMA) from a bundle; returns its provenance."""
        meta, unet, lstm = read_bundle(path)
        src = unet if self.args.net == "unet" else lstm
        if src is None:
            raise SystemExit(f"--init-from {path}: the bundle has no {self.args.net}")
        # The residual base may change (a SLERP-base model warm-starts a Hermite-base run: same
        # layers, the inputs' meaning moves a little); nothing else may.
        shape = lambda cfg: {k: v for k, v in cfg.to_json().items() if k != "base"}
        if shape(src.cfg) != shape(self.cfg):
            raise SystemExit(f"--init-from {path}: its {self.args.net} config {src.cfg.to_json()} differs from the "
                             f"arguments' {self.cfg.to_json()}")
        self.model.load_state_dict(src.state_dict())
        if self.ema is not None:
            self.ema.load_state_dict(src.state_dict())
        return meta.get("provenance", {})

    # -- checkpoints
    def ckpt_path(self) -> str:
        return os.path.join(self.args.run_dir, f"{self.args.net}.ckpt.pt")

    def save(self, provenance: dict) -> None:
        a = self.args
        state = {
            "kind": "mib-train-checkpoint", "net": a.net, "config": self.cfg.to_json(),
            "model": self.model.state_dict(), "ema": self.ema.state_dict() if self.ema is not None else None,
            "opt": self.opt.state_dict(), "step": self.step, "elapsed": self.elapsed, "samples": self.samples,
            "rng": self.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
            "args": vars(a), "last_val": self.last_val, "provenance": provenance,
            "schedule": self.sched.to_json(),
        }
        if self.curriculum is not None:
            state["curriculum"] = vars(self.curriculum)
        tmp = self.ckpt_path() + ".tmp"
        torch.save(state, tmp)
        os.replace(tmp, self.ckpt_path())

    def resume(self) -> bool:
        p = self.ckpt_path()
        if not os.path.exists(p):
            return False
        s = torch.load(p, map_location=self.dev, weights_only=False)
        if s["config"] != self.cfg.to_json():
            raise SystemExit(f"{p}: checkpoint config {s['config']} differs from the arguments' {self.cfg.to_json()}")
        self.model.load_state_dict(s["model"])
        if self.ema is not None and s["ema"] is not None:
            self.ema.load_state_dict(s["ema"])
        self.opt.load_state_dict(s["opt"])
        self.step, self.elapsed, self.samples = s["step"], s["elapsed"], s["samples"]
        self.rng.bit_generator.state = s["rng"]
        torch.set_rng_state(s["torch_rng"])
        self.last_val = s.get("last_val", {})
        if self.curriculum is not None and "curriculum" in s:
            vars(self.curriculum).update(s["curriculum"])
        return True


# ---------------------------------------------------------------------------------------------
# Provenance and bundle


def hardware(args) -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    if args.device.startswith("cuda") and torch.cuda.is_available():
        return f"{torch.cuda.get_device_name(0)} (torch {torch.__version__})"
    return f"{cpu}, {args.threads} threads, {platform.system()} {platform.machine()}, torch {torch.__version__}"


def git_revision() -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown (no commit)"
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "."], cwd=here, capture_output=True,
                               text=True, timeout=10).stdout.strip()
        return rev.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def export_info(ex) -> dict:
    m = ex.meta
    return {
        "skeleton": m["skeleton"],
        "canonical": {"trajectory_joint": m["trajectory_joint"], "forward_axis": m["forward_axis"],
                      "facing_frame": m["facing_frame"]},
        "stats": {"pos_mean": [float(v) for v in ex.pos_mean], "pos_std": [float(v) for v in ex.pos_std]},
    }


def write_run_bundle(run_dir: str, info: dict, f16: bool) -> str | None:
    """Bundle from the EMA weights of the checkpoints in ``run_dir``; None if no UNet yet."""
    ck = {}
    for net in ("unet", "lstm"):
        p = os.path.join(run_dir, f"{net}.ckpt.pt")
        if os.path.exists(p):
            ck[net] = torch.load(p, map_location="cpu", weights_only=False)
    if "unet" not in ck:
        return None

    def weights(s):
        return s["ema"] if s["ema"] is not None else s["model"]

    u = ck["unet"]
    lcfg = LstmConfig.from_json(ck["lstm"]["config"]) if "lstm" in ck else None
    prov = dict(u["provenance"])
    prov["steps"] = u["step"]
    prov["wall_time_s"] = round(u["elapsed"], 1)
    prov["val_metrics"] = {"unet": u.get("last_val", {})}
    if "lstm" in ck:
        prov["lstm_steps"] = ck["lstm"]["step"]
        prov["lstm_wall_time_s"] = round(ck["lstm"]["elapsed"], 1)
        prov["val_metrics"]["lstm"] = ck["lstm"].get("last_val", {})
    prov["unet_train_args"] = {k: v for k, v in u["args"].items() if k not in ("train", "val", "run_dir")}
    meta = make_meta(config_from_json(u["config"]), lcfg, Schedule.from_json(u["schedule"]),
                     info["skeleton"], info["canonical"], info["stats"], u["args"]["max_gap"], prov)
    path = os.path.join(run_dir, "model.mib.safetensors")
    # Atomic: the LSTM's and the UNet's runs may write it at the same time.
    tmp = f"{path}.{os.getpid()}.tmp"
    write_bundle(tmp, meta, weights(u), weights(ck["lstm"]) if "lstm" in ck else None, f16=f16)
    os.replace(tmp, path)
    return path


# ---------------------------------------------------------------------------------------------


def load_train(paths: list[str], weights: str):
    """The --train exports as one: windows concatenated, clip names prefixed by their export, the first
    export's statistics and canonical frame (the bundle's), and ``window_p`` from the sampling shares."""
    exs = [load_export(p) for p in paths]
    if len(exs) == 1 and not weights:
        return exs[0]
    first = exs[0]
    for e in exs[1:]:
        if e.meta["skeleton"]["names"] != first.meta["skeleton"]["names"] or e.Q.shape[1:] != first.Q.shape[1:]:
            raise SystemExit(f"{e.path}: skeleton or window differs from {first.path}'s")
    shares = [float(w) for w in weights.split(",")] if weights else [float(e.n_windows) for e in exs]
    if len(shares) != len(exs) or any(not (w >= 0) for w in shares) or sum(shares) <= 0:
        raise SystemExit(f"--train-weights {weights!r}: give one non-negative share per --train export")
    clips, wc, p = [], [], []
    for e, w in zip(exs, shares):
        names = e.meta.get("clips", [])
        wc.append(e.window_clip + len(clips))
        clips += [f"{os.path.basename(e.path)}:{c}" for c in names]
        p.append(np.full(e.n_windows, w / sum(shares) / max(e.n_windows, 1)))
    meta = dict(first.meta)
    meta["clips"] = clips
    meta["train_exports"] = [{"path": os.path.abspath(e.path), "windows": e.n_windows, "share": w / sum(shares)}
                             for e, w in zip(exs, shares)]
    out = type(first)(torch.cat([e.Q for e in exs]), torch.cat([e.X for e in exs]), torch.cat(wc),
                      torch.cat([e.window_start for e in exs]), first.pos_mean, first.pos_std, meta, first.path)
    pp = np.concatenate(p)
    out.window_p = pp / pp.sum()
    return out


def exclude_clips(ex, words: list[str]):
    """The export without the windows of clips whose name contains one of ``words``."""
    clips = ex.meta.get("clips", [])
    drop = torch.tensor([any(w in c for w in words) for c in clips], dtype=torch.bool)
    keep = ~drop[ex.window_clip]
    if not keep.any():
        raise SystemExit(f"--exclude {','.join(words)} leaves no training window")
    meta = dict(ex.meta)
    meta["excluded_clips"] = [c for c, d in zip(clips, drop.tolist()) if d]
    out = type(ex)(ex.Q[keep], ex.X[keep], ex.window_clip[keep], ex.window_start[keep], ex.pos_mean, ex.pos_std,
                   meta, ex.path)
    if getattr(ex, "window_p", None) is not None:
        p = ex.window_p[keep.numpy()]
        out.window_p = p / p.sum()
    return out


def log(path: str, rec: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(rec) + "\n")


def main(argv=None) -> None:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    ex = load_train(args.train, args.train_weights)
    if args.exclude:
        ex = exclude_clips(ex, [w for w in args.exclude.split(",") if w])
    val = load_export(args.val) if args.val else None
    if val is not None and (val.meta["skeleton"]["names"] != ex.meta["skeleton"]["names"]
                            or val.Q.shape[1:] != ex.Q.shape[1:]):
        raise SystemExit("train and val exports have different skeletons or windows")
    tr = Trainer(args, ex, val)

    if args.bench_seconds > 0:
        for _ in range(3):
            tr.train_step()
        t0, n0 = time.perf_counter(), tr.samples
        while time.perf_counter() - t0 < args.bench_seconds:
            tr.train_step()
        dt = time.perf_counter() - t0
        print(json.dumps({"net": args.net, "config": tr.cfg.to_json(), "bf16": args.bf16, "batch": args.batch,
                          "threads": args.threads, "steps": tr.step - 3, "seconds": round(dt, 2),
                          "samples_per_s": round((tr.samples - n0) / dt, 1),
                          "params": sum(p.numel() for p in tr.model.parameters())}))
        return

    os.makedirs(args.run_dir, exist_ok=True)
    logp = os.path.join(args.run_dir, f"{args.net}_log.jsonl")
    resumed = tr.resume()
    init = None
    if args.init_from and not resumed:
        init = {"bundle": os.path.abspath(args.init_from), "provenance": tr.init_from(args.init_from)}
    elif args.init_from:
        # A resumed warm start: the weights come from the checkpoint, but the bundle still names
        # where the run began (the same command resumes it, so --init-from is that bundle).
        init = {"bundle": os.path.abspath(args.init_from),
                "provenance": read_bundle(args.init_from)[0].get("provenance", {})}
    provenance = {
        "data": f"train: {', '.join(os.path.abspath(t) for t in args.train)} ({ex.n_windows} windows of {ex.Q.shape[1]}, "
                f"{len(ex.meta.get('clips', []))} clips); val: "
                + (f"{os.path.abspath(args.val)} ({val.n_windows} windows)" if val is not None else "none"),
        "split": "train (val used for selection and metrics)",
        "hardware": hardware(args), "code_revision": git_revision(),
    }
    if init is not None:
        provenance["init_from"] = init
    info = export_info(ex)
    log(logp, {"kind": "start", "resumed": resumed, "step": tr.step, "elapsed": tr.elapsed, "args": vars(args),
               "params": sum(p.numel() for p in tr.model.parameters()), "time": time.time(),
               "mirror_fk_error": tr.mirror_fk_error})
    budget = args.time_budget_min * 60
    session_end = time.perf_counter() + args.session_min * 60 if args.session_min > 0 else None
    last_ckpt = time.perf_counter()
    t_prev = time.perf_counter()
    acc, acc_n, s_prev = 0.0, 0, tr.samples

    def checkpoint():
        tr.last_val = tr.validate()
        if tr.last_val:
            log(logp, {"kind": "val", "elapsed": round(tr.elapsed, 1), **tr.last_val})
        tr.save(provenance)
        b = write_run_bundle(args.run_dir, info, args.f16_bundle)
        log(logp, {"kind": "checkpoint", "step": tr.step, "elapsed": round(tr.elapsed, 1), "bundle": b})

    while True:
        if tr.elapsed >= budget or (args.max_steps and tr.step >= args.max_steps):
            break
        if (args.stop_at_step and tr.step >= args.stop_at_step) or (
                session_end is not None and time.perf_counter() >= session_end):
            checkpoint()
            log(logp, {"kind": "paused", "step": tr.step, "elapsed": round(tr.elapsed, 1)})
            print(f"{args.net}: paused at step {tr.step} ({tr.elapsed / 60:.1f} min trained); rerun the same command "
                  "to resume", file=sys.stderr)
            raise SystemExit(PAUSED)
        loss = tr.train_step()
        now = time.perf_counter()
        tr.elapsed += now - t_prev
        t_prev = now
        acc += loss
        acc_n += 1
        if tr.step % args.log_every == 0:
            log(logp, {"kind": "train", "step": tr.step, "loss": acc / acc_n, "lr": tr.lr_at(),
                       "elapsed": round(tr.elapsed, 1), "samples": tr.samples})
            acc, acc_n = 0.0, 0
        if now - last_ckpt >= args.ckpt_every_min * 60:
            checkpoint()
            last_ckpt = t_prev = time.perf_counter()  # validation time is not training time
    checkpoint()
    log(logp, {"kind": "done", "step": tr.step, "elapsed": round(tr.elapsed, 1)})


if __name__ == "__main__":
    main()
