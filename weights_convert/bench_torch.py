"""PyTorch side of ``cargo xtask bench-vs-torch``: times the reference modules (CPU, eager, f32,
``torch.no_grad``) on a mib bundle and prints one JSON object per case on stdout, the same format
as mib's ``bench_fill`` example (``side``, ``case``, ``backend`` = ``"torch"``, ``bundle``,
``times_ms``).

Cases (the same shapes and step counts as ``bench_fill``):

- ``forward_b1`` / ``forward_b16``: one UNet forward on ``[B, C_in, 50]`` at t = 500.
- ``lstm_b1``: one PositionLSTM forward on ``[1, 3J, 50]``.
- ``ddim50``: the network part of one fill: one LSTM forward, then DDIM-50 (input assembly,
  UNet, sampler arithmetic, write-back) on one window with a centred 15-frame gap.
- ``fill_ddim50`` / ``fill_ddpm1000``: the Python pipeline of ``evaluate.py`` on one window
  (interpolation baseline, LSTM terms and forward, UNet terms, sampler, 6D → quaternion).
  mib's fill additionally canonicalises and de-canonicalises the window (microseconds).

Usage: ``weights_convert/.venv/bin/python weights_convert/bench_torch.py BUNDLE --threads 1``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from mib_ref.bundle import read_bundle  # noqa: E402
from mib_ref.data import interpolate, lstm_terms, ortho6d_to_quat, unet_terms, unflat_cf  # noqa: E402
from mib_ref.diffusion import Schedule, ddim_sample, ddpm_sample  # noqa: E402
from mib_ref.unet import assemble_input  # noqa: E402

WINDOW, GAP = 50, 15
GAP_START = (WINDOW - GAP) // 2
FORWARD_T = 500.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundle")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--cases", default="forward_b1,forward_b16,lstm_b1,ddim50,fill_ddim50")
    ap.add_argument("--name", default=None, help="bundle name printed in the output")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    meta, unet, lstm = read_bundle(args.bundle)
    cfg = unet.cfg
    sched = Schedule.from_json(meta["schedule"])
    J = cfg.n_joints
    c6 = 6 * J
    g = torch.Generator().manual_seed(11)
    known1 = torch.ones(WINDOW, dtype=torch.bool)
    known1[GAP_START:GAP_START + GAP] = False
    x0 = torch.randn(1, c6, WINDOW, generator=g) * 0.1
    post = (torch.cat([torch.randn(1, c6, WINDOW, generator=g), known1.float()[None, None, :]], 1)
            if cfg.cond_post_channels() else None)
    pre = torch.randn(1, 3 * J, WINDOW, generator=g) if cfg.cond_pre_channels() else None
    lstm_in = torch.randn(1, 3 * J, WINDOW, generator=g) * 20

    def unet_input(b: int) -> torch.Tensor:
        x = torch.randn(b, c6, WINDOW, generator=torch.Generator().manual_seed(12))
        rep = (lambda t: None if t is None else t.expand(b, -1, -1).contiguous())
        return assemble_input(cfg, x, rep(pre), rep(post))

    def ddim50():
        if lstm is not None:
            lstm(lstm_in)
        z = torch.randn(x0.shape, generator=torch.Generator().manual_seed(3))

        def fn(x, t):
            return unet(assemble_input(cfg, x, pre, post), t)

        return ddim_sample(fn, sched, x0, known1, z, 50, prediction=cfg.prediction)

    # A window for the fill cases: identity-ish 6D rotations, a walking trajectory.
    f = torch.arange(WINDOW, dtype=torch.float32)
    a = 0.2 * torch.sin(f[:, None] * 0.15 + torch.arange(J)[None, :])
    Q = torch.zeros(1, WINDOW, J, 6)
    Q[..., 0] = torch.cos(a)
    Q[..., 2] = -torch.sin(a)
    Q[..., 4] = 1.0
    X = torch.zeros(1, WINDOW, J, 3)
    X[0, :, 1, 0] = 2.0 * f
    known = known1[None, :]

    def fill(sampler: str):
        Qi, Xi = interpolate(Q, X, known)
        if lstm is not None:
            inp, _, base = lstm_terms(lstm.cfg.residual, X, known)
            Xm = unflat_cf(base + lstm(inp), J)
            Xm = torch.where(known[:, :, None, None], X, Xm)
        else:
            Xm = Xi
        x0f, pref, postf, qi = unet_terms(cfg.variant, cfg.residual, Q, Xm, known,
                                          residual_scale=cfg.residual_scale)
        z = torch.randn(x0f.shape, generator=torch.Generator().manual_seed(7))

        def fn(x, t):
            return unet(assemble_input(cfg, x, pref, postf), t)

        if sampler == "ddim":
            x = ddim_sample(fn, sched, x0f, known1, z, 50, prediction=cfg.prediction)
        else:
            x = ddpm_sample(fn, sched, x0f, known1, z, generator=torch.Generator().manual_seed(8),
                            prediction=cfg.prediction)
        Qm = unflat_cf(x / cfg.residual_scale + qi if cfg.residual else x, J)
        return ortho6d_to_quat(Qm)

    cases = {
        "forward_b1": (lambda x=unet_input(1): unet(x, torch.full((1,), FORWARD_T))),
        "forward_b16": (lambda x=unet_input(16): unet(x, torch.full((16,), FORWARD_T))),
        "lstm_b1": (lambda: lstm(lstm_in)) if lstm is not None else None,
        "ddim50": ddim50,
        "fill_ddim50": lambda: fill("ddim"),
        "fill_ddpm1000": lambda: fill("ddpm"),
    }
    name = args.name or os.path.basename(args.bundle)
    for case in args.cases.split(","):
        fn = cases.get(case, "missing")
        if fn == "missing":
            print(f"bench_torch: unknown case {case!r}", file=sys.stderr)
            return 2
        if fn is None:
            print(f"bench_torch: {name} has no LSTM; skipping {case}", file=sys.stderr)
            continue
        with torch.inference_mode():
            for _ in range(args.warmup):
                fn()
            times = []
            for _ in range(args.reps):
                t0 = time.perf_counter()
                fn()
                times.append((time.perf_counter() - t0) * 1e3)
        print(json.dumps({"side": "torch", "case": case, "backend": "torch", "bundle": name,
                          "threads": torch.get_num_threads(), "times_ms": times}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
