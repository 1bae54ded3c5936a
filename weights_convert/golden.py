"""Seeded generator of the golden fixtures under ``tests/golden/`` (docs/FORMATS.md §3).

Usage: ``python weights_convert/golden.py --out tests/golden`` (what ``cargo xtask golden`` runs;
it needs torch). Every case is a bundle (small random networks in eval mode, BatchNorm given
non-trivial running statistics and affine parameters) plus ``golden.*`` tensors: inputs,
intermediate activations and outputs, or a sampler run with its noise. Reruns on the same CPU give
identical bytes (torch's kernels on another CPU, e.g. AVX2 instead of AVX-512, may differ in the last bits).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from mib_ref.bundle import make_meta, write_bundle  # noqa: E402
from mib_ref.data import centred_mask, matrix_to_ortho6d, quat_to_matrix, rotation_base, unet_terms  # noqa: E402
from mib_ref.diffusion import Schedule, ddim_sample, ddpm_sample, q_sample  # noqa: E402
from mib_ref.lstm import LstmConfig, PositionLSTM  # noqa: E402
from mib_ref.unet import SimpleUnet, UnetConfig, assemble_input  # noqa: E402

J, N, B = 22, 50, 2
SMALL = dict(n_joints=J, window=N, time_emb_dim=32, down_channels=[16, 32, 64], kernel_size=5)
SAMPLER_SCHEDULE = Schedule(steps=10, beta_start=1e-3, beta_end=0.3)
DDIM_STEPS = 5


def skeleton() -> dict:
    g = torch.Generator().manual_seed(99)
    offs = (torch.randn(J, 3, generator=g) * 10).round(decimals=3)
    return {"names": [f"joint{i}" for i in range(J)], "parents": [-1] + list(range(J - 1)),
            "offsets": offs.tolist()}


def meta_for(unet_cfg: UnetConfig, lstm_cfg, sched: Schedule, case: str) -> dict:
    return make_meta(
        unet_cfg, lstm_cfg, sched, skeleton(),
        {"trajectory_joint": 1, "forward_axis": [0.0, 0.0, 1.0], "facing_frame": 9},
        {"pos_mean": [0.0] * (3 * J), "pos_std": [1.0] * (3 * J)}, 15,
        {"data": "none (random initialisation, golden fixture)", "split": "none", "steps": 0,
         "wall_time_s": 0, "hardware": "n/a", "code_revision": "n/a", "val_metrics": {}, "case": case})


def randomise_bn(model: torch.nn.Module, g: torch.Generator) -> None:
    """Non-trivial BatchNorm statistics and affine parameters, so a skipped BN is detected."""
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                c = m.num_features
                m.running_mean.copy_(torch.randn(c, generator=g) * 0.2)
                m.running_var.copy_(torch.rand(c, generator=g) * 1.5 + 0.25)
                m.weight.copy_(1 + torch.randn(c, generator=g) * 0.3)
                m.bias.copy_(torch.randn(c, generator=g) * 0.2)


def make_unet(cfg: UnetConfig, seed: int) -> SimpleUnet:
    torch.manual_seed(seed)
    m = SimpleUnet(cfg)
    randomise_bn(m, torch.Generator().manual_seed(seed + 1))
    return m.eval()


def motion(seed: int, n: int = N):
    """Smooth random local rotations ``Q [B, n, J, 6]`` and translations ``X [B, n, J, 3]``."""
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, n)[None, :, None, None]
    aa = (torch.rand(B, 1, J, 3, generator=g) * 0.8) * torch.sin(
        (torch.rand(B, 1, J, 3, generator=g) * 6 + 1) * t + torch.rand(B, 1, J, 3, generator=g) * 6)
    ang = aa.norm(dim=-1, keepdim=True).clamp(min=1e-8)
    quat = torch.cat([aa / ang * torch.sin(ang / 2), torch.cos(ang / 2)], -1)
    Q = matrix_to_ortho6d(quat_to_matrix(quat)).float()
    X = (torch.randn(1, 1, J, 3, generator=g) * 10).expand(B, n, J, 3).clone()
    X[:, :, 1] = torch.randn(B, 1, 3, generator=g) * 30 + t[..., 0] * torch.randn(B, 1, 3, generator=g) * 50
    return Q, X


def unet_case(out: str, name: str, cfg: UnetConfig, seed: int, desc: str, gaps=(15, 7), known=None) -> None:
    model = make_unet(cfg, seed)
    Q, X = motion(seed + 2, cfg.window)
    if known is None:
        known = torch.stack([centred_mask(cfg.window, g) for g in gaps])
    x0, pre, post, _ = unet_terms(cfg.variant, cfg.residual, Q, X, known, residual_scale=cfg.residual_scale,
                                  base=cfg.base)
    g = torch.Generator().manual_seed(seed + 3)
    t = torch.tensor([7, 613])
    noise = torch.randn(x0.shape, generator=g)
    xt = q_sample(Schedule(), x0, t, noise, known)
    inp = assemble_input(cfg, xt, pre, post)
    trace = {}
    with torch.no_grad():
        model(inp, t.float(), trace)
    tensors = {"golden.input": inp, "golden.t": t.float()}
    tensors.update({f"golden.{k}": v for k, v in trace.items()})
    if cfg.base != "slerp":  # the base itself, from the motion and mask that made the input
        tensors.update({"golden.q": Q, "golden.known": known.float(),
                        "golden.base": rotation_base(cfg.base, Q, known)})
    write_bundle(os.path.join(out, f"{name}.safetensors"), meta_for(cfg, None, Schedule(), name),
                 model.state_dict(), extra_tensors=tensors,
                 extra_meta={"mib_golden": {"format_version": 1, "case": name, "description": desc,
                                            "seeds": {"weights": seed, "motion": seed + 2, "noise": seed + 3}}})


def base_case(out: str, name: str, base: str, seed: int, desc: str, known: torch.Tensor) -> None:
    """A residual base alone (no network: its forward is the other cases')."""
    Q, _ = motion(seed, known.shape[1])
    tensors = {"golden.q": Q, "golden.known": known.float(), "golden.base": rotation_base(base, Q, known)}
    meta = {"mib_golden": json.dumps({"format_version": 1, "case": name, "description": desc, "base": base,
                                      "seeds": {"motion": seed}}, sort_keys=True)}
    save_file({k: v.contiguous() for k, v in tensors.items()}, os.path.join(out, f"{name}.safetensors"), meta)


def lstm_case(out: str, seed: int) -> None:
    lcfg = LstmConfig(n_joints=J, window=N, hidden=16, num_layers=2, residual=False)
    ucfg = UnetConfig(variant="angles", **SMALL)
    unet = make_unet(ucfg, seed + 10)
    torch.manual_seed(seed)
    lstm = PositionLSTM(lcfg).eval()
    with torch.no_grad():
        for p in lstm.parameters():  # wider than the default init so every gate matters
            p.uniform_(-0.5, 0.5)
    g = torch.Generator().manual_seed(seed + 1)
    inp = torch.randn(B, 3 * J, N, generator=g)
    with torch.no_grad():
        outp = lstm(inp)
    write_bundle(os.path.join(out, "lstm.safetensors"), meta_for(ucfg, lcfg, Schedule(), "lstm"),
                 unet.state_dict(), lstm.state_dict(),
                 extra_tensors={"golden.input": inp, "golden.output": outp},
                 extra_meta={"mib_golden": {"format_version": 1, "case": "lstm",
                                            "description": "PositionLSTM hidden 16, 2 layers, one forward "
                                                           "(the bundle also holds a small angles UNet)",
                                            "seeds": {"weights": seed, "input": seed + 1}}})


def sampler_case(out: str, name: str, cfg: UnetConfig, ddim: bool, seed: int, desc: str) -> None:
    """A whole sampler run; the network output is used as ``cfg.prediction`` says."""
    model = make_unet(cfg, seed)
    sched = SAMPLER_SCHEDULE
    Q, X = motion(seed + 2)
    known1 = centred_mask(N, 12)
    known = known1.expand(B, N)
    x0, pre, post, _ = unet_terms(cfg.variant, cfg.residual, Q, X, known, residual_scale=cfg.residual_scale)
    g = torch.Generator().manual_seed(seed + 3)
    z_init = torch.randn(x0.shape, generator=g)
    n_z = 0 if ddim else sched.steps - 1
    z_steps = torch.randn((n_z,) + tuple(x0.shape), generator=g)

    def fn(x, t):
        return model(assemble_input(cfg, x, pre, post), t)

    trace = []
    with torch.no_grad():
        if ddim:
            final = ddim_sample(fn, sched, x0, known1, z_init, DDIM_STEPS, trace, prediction=cfg.prediction)
        else:
            final = ddpm_sample(fn, sched, x0, known1, z_init, z_steps, trace=trace, prediction=cfg.prediction)
    tensors = {"golden.x0": x0, "golden.known": known1.float(), "golden.z_init": z_init,
               "golden.x_after_1": trace[0], "golden.final": final}
    if pre is not None:
        tensors["golden.cond_pre"] = pre
    if post is not None:
        tensors["golden.cond_post"] = post
    if ddim:
        tensors["golden.ddim_steps"] = torch.tensor(DDIM_STEPS, dtype=torch.int64)
    else:
        tensors["golden.z_steps"] = z_steps
    write_bundle(os.path.join(out, f"{name}.safetensors"), meta_for(cfg, None, sched, name),
                 model.state_dict(), extra_tensors=tensors,
                 extra_meta={"mib_golden": {"format_version": 1, "case": name, "description": desc,
                                            "seeds": {"weights": seed, "motion": seed + 2, "noise": seed + 3}}})


README = """# Golden fixtures

Written by `python weights_convert/golden.py --out tests/golden` (`cargo xtask golden`; needs torch,
see `weights_convert/README.md`). Seeded and byte-reproducible on one CPU (another CPU's torch kernels
may change the last bits; the files were written on the Intel AVX-512 machine, `unet_long` on an AMD
AVX2 one). Format: `docs/FORMATS.md` §3. Each
file is a complete model bundle (small random networks, BatchNorm with non-trivial running
statistics, evaluated in eval mode) plus `golden.*` case tensors and a `mib_golden` metadata key.
All tensors are F32 except `golden.ddim_steps` (I64 scalar). Shapes: B = 2, N = 50, J = 22;
UNet down_channels [16, 32, 64], kernel 5, time_emb 32.

| file | network config | what it checks |
|---|---|---|
| `unet_angles.safetensors` | variant `angles`, residual false (C_in 132) | forward: `golden.input`, `golden.t` = [7, 613] → `time_emb`, `conv0`, `downs.{0,1}`, `ups.{0,1}`, `output_conv`, `output` |
| `unet_cond.safetensors` | variant `cond`, residual false (C_in 198) | same, X channels first |
| `unet_residual.safetensors` | variant `angles`, residual true, residual_scale 32 (C_in 265) | same, with `Q_interp` and mask channels |
| `unet_long.safetensors` | as `unet_residual`, prediction `x0`, but **N = 128** and **4 levels**, down_channels [16, 32, 64, 64] (model v2's shape) | same, `downs.{0,1,2}`, `ups.{0,1,2}`; centred gaps of 90 and 30 frames |
| `unet_hermite.safetensors` | as `unet_residual`, prediction `x0`, **base `hermite`** | same forward; plus `golden.q` [2, 50, 22, 6], `golden.known` [2, 50] and `golden.base` (the Hermite rotations, ortho6D) for masks with one centred 15-frame gap and with gaps 1..4 and 20..46 (a key with no known frame before it; a 26-frame gap) |
| `base_hermite2.safetensors` | no network: the **`hermite2`** base alone | `golden.q` [2, 50, 22, 6], `golden.known` [2, 50] and `golden.base` for masks with one centred 30-frame gap (λ = 1/4, against `hermite`'s 1/2) and with gaps 1..4 and 20..46 |
| `lstm.safetensors` | LSTM hidden 16, 2 layers, residual false (+ a small angles UNet) | `golden.input` [2, 66, 50] → `golden.output` |
| `sampler_ddpm.safetensors` | variant `angles`, residual true, residual_scale 32, **prediction `x0`**; schedule 10 steps, betas 1e-3 → 0.3 | DDPM over all 10 steps with `z_init` and `z_steps` [9, 2, 132, 50]; `cond_post` present, `cond_pre` absent |
| `sampler_ddim.safetensors` | variant `cond`, residual false, prediction `epsilon`; same schedule | DDIM η=0, 5 steps (t = 8, 6, 4, 2, 0); `cond_pre` present, `cond_post` absent, no `z_steps` |

Sampler cases: known frames = all but the centred 12-frame gap (frames 19..30), the same for both
batch items; `golden.x_after_1` is the state after the first step (after known-frame write-back).
In the residual cases `golden.input` / `golden.x0` already hold `residual_scale * (Q - Q_interp)`
(zero on known frames); `cond_post` holds the unscaled `Q_interp` and the mask.
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="tests/golden", help="output folder")
    ap.add_argument("--only", default="", help="comma-separated case names: write only these (e.g. a new case, "
                                               "leaving the others' bytes as they are)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)  # one thread: reduction order (and so every bit) is fixed
    os.makedirs(args.out, exist_ok=True)
    only = {c for c in args.only.split(",") if c}
    cases = {"unet_case": unet_case, "lstm_case": lstm_case, "sampler_case": sampler_case, "base_case": base_case}

    def case(kind: str, name: str, *a, **k):
        if not only or name in only:
            cases[kind](args.out, *([name] if kind != "lstm_case" else []), *a, **k)

    case("unet_case", "unet_angles", UnetConfig(variant="angles", **SMALL), 100,
         "SimpleUnet 'angles' forward with intermediates")
    case("unet_case", "unet_cond", UnetConfig(variant="cond", **SMALL), 200,
         "SimpleUnet 'cond' (X then Q) forward with intermediates")
    case("unet_case", "unet_residual", UnetConfig(variant="angles", residual=True, residual_scale=32.0, **SMALL), 300,
         "SimpleUnet 'angles' residual (x_t, Q_interp, mask) forward with intermediates")
    case("unet_case", "unet_long", UnetConfig(variant="angles", residual=True, residual_scale=32.0, prediction="x0",
                                              **{**SMALL, "window": 128, "down_channels": [16, 32, 64, 64]}), 700,
         "SimpleUnet 'angles' residual, 4 levels over a 128-frame window (model v2's shape)", gaps=(90, 30))
    two_gaps = torch.ones(N, dtype=torch.bool)
    two_gaps[1:4] = False
    two_gaps[20:46] = False
    case("unet_case", "unet_hermite", UnetConfig(variant="angles", residual=True, residual_scale=32.0,
                                                 prediction="x0", base="hermite", **SMALL), 800,
         "SimpleUnet 'angles' residual on the Hermite base; the base itself from golden.q and golden.known",
         known=torch.stack([centred_mask(N, 15), two_gaps]))
    case("base_case", "base_hermite2", "hermite2", 900,
         "the hermite2 residual base (the Hermite blend squared) from golden.q and golden.known",
         torch.stack([centred_mask(N, 30), two_gaps]))
    case("lstm_case", "lstm", 400)
    case("sampler_case", "sampler_ddpm", UnetConfig(variant="angles", residual=True, residual_scale=32.0,
                                                    prediction="x0", **SMALL), False, 500,
         "DDPM, 10-step schedule, residual angles UNet predicting x0, supplied noise")
    case("sampler_case", "sampler_ddim", UnetConfig(variant="cond", **SMALL), True, 600,
         "DDIM eta=0, 5 of 10 steps, cond UNet")
    with open(os.path.join(args.out, "README.md"), "w") as f:
        f.write(README)


if __name__ == "__main__":
    main()
