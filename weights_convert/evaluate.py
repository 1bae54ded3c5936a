"""Quick Python-side quality check of a bundle on a ``mib export`` (val split), centred gaps.

Not the benchmark (that is ``mib eval`` in Rust): a proxy for model selection and sanity checks.
Reports, per gap, for the model (DDIM or DDPM sampling, LSTM or interpolated translations) and for
interpolation: L2Q on global quaternions (sign-aligned per joint, so the proxy does not depend on
the quaternion sign convention), L2P on global positions normalised by the bundle's stats, and NPSS
on the same sign-aligned quaternions of the generated frames (REFERENCE's rule: the real part of the
DFT squared, normalised per window and dimension, EMD of the cumulative spectra weighted by the
ground truth's power).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from mib_ref.bundle import read_bundle  # noqa: E402
from mib_ref.data import (centred_mask, flat_cf, hermite_rotations, interpolate, lstm_terms, matrix_to_quat, ortho6d_to_matrix,  # noqa: E402
                          denoiser_terms, unflat_cf)
from mib_ref.diffusion import Schedule, ddpm_sample, generate  # noqa: E402
from mib_ref.unet import assemble_input  # noqa: E402


def fk(R: torch.Tensor, X: torch.Tensor, parents: list[int]):
    """Local rotations ``[B, N, J, 3, 3]`` and translations ``[B, N, J, 3]`` → global (R, p)."""
    gR, gp = [], []
    for j, p in enumerate(parents):
        if p < 0:
            gR.append(R[:, :, j])
            gp.append(X[:, :, j])
        else:
            gR.append(gR[p] @ R[:, :, j])
            gp.append(gp[p] + (gR[p] @ X[:, :, j, :, None])[..., 0])
    return torch.stack(gR, 2), torch.stack(gp, 2)


def metrics(Q6, Xt, Qgt, Xgt, gen, parents, mean, std):
    R, p = fk(ortho6d_to_matrix(Q6.double()), Xt.double(), parents)
    Rg, pg = fk(ortho6d_to_matrix(Qgt.double()), Xgt.double(), parents)
    q, qg = matrix_to_quat(R), matrix_to_quat(Rg)
    sign = torch.where((q * qg).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    l2q = (q * sign - qg).flatten(-2).norm(dim=-1)[:, gen].mean()
    pn = (p.flatten(-2) - mean) / std
    pgn = (pg.flatten(-2) - mean) / std
    l2p = (pn - pgn).norm(dim=-1)[:, gen].mean()
    return float(l2q), float(l2p), npss((q * sign)[:, gen].flatten(-2), qg[:, gen].flatten(-2))


def npss(x: torch.Tensor, gt: torch.Tensor) -> float:
    """NPSS of ``x`` against ``gt``, both ``[W, n, D]`` (windows, generated frames, dimensions)."""
    p = torch.fft.fft(x, dim=1).real ** 2
    pg = torch.fft.fft(gt, dim=1).real ** 2
    tot, tot_g = p.sum(1, keepdim=True), pg.sum(1, keepdim=True)
    emd = (torch.cumsum(p / tot.clamp(min=1e-300), 1) - torch.cumsum(pg / tot_g.clamp(min=1e-300), 1)).abs().sum(1)
    w = tot_g[:, 0]
    ok = w > 0
    return float((emd[ok] * w[ok]).sum() / w[ok].sum())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundle")
    ap.add_argument("--data", required=True, help="mib export (val)")
    ap.add_argument("--gaps", default="5,10,15,20,30")
    ap.add_argument("--windows", type=int, default=128)
    ap.add_argument("--only", default="",
                    help="comma-separated words: only windows of clips whose name contains one (e.g. the "
                         "left-out actions, wave-,raise-up-both-hands)")
    ap.add_argument("--skip", default="", help="comma-separated words: leave out windows of clips whose name "
                                               "contains one")
    ap.add_argument("--sampler", choices=["ddim", "ddpm"], default="ddim")
    ap.add_argument("--steps", type=int, default=50, help="DDIM steps")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    from mib_ref.data import load_export
    meta, unet, lstm = read_bundle(args.bundle)
    ex = load_export(args.data)
    g = torch.Generator().manual_seed(args.seed)
    pool = torch.arange(ex.n_windows)
    clips = ex.meta.get("clips", [])
    for opt, want in ((args.only, True), (args.skip, False)):
        words = [w for w in opt.split(",") if w]
        if words:
            hit = [any(w in clips[c] for w in words) for c in ex.window_clip[pool].tolist()]
            pool = pool[torch.tensor(hit, dtype=torch.bool) == want]
    if len(pool) == 0:
        raise SystemExit(f"{args.data}: no window left after --only {args.only!r} --skip {args.skip!r}")
    sel = pool[torch.randperm(len(pool), generator=g)[: args.windows]]
    Q, X = ex.Q[sel], ex.X[sel]
    W, N, J = Q.shape[:3]
    parents = meta["skeleton"]["parents"]
    mean = torch.tensor(meta["stats"]["pos_mean"], dtype=torch.float64)
    std = torch.tensor([s if s > 0 else 1.0 for s in meta["stats"]["pos_std"]], dtype=torch.float64)
    cfg = unet.cfg
    sched = Schedule.from_json(meta["schedule"])
    rows = []
    for gap in [int(x) for x in args.gaps.split(",")]:
        known1 = centred_mask(N, gap)
        known = known1.expand(W, N)
        gen = ~known1
        Qi, Xi = interpolate(Q, X, known)
        if lstm is not None:
            inp, _, base = lstm_terms(lstm.cfg.residual, X, known)
            with torch.no_grad():
                Xm = unflat_cf(base + lstm(inp), J)
            Xm = torch.where(known[:, :, None, None], X, Xm)
        else:
            Xm = Xi
        x0, pre, post, qi = denoiser_terms(cfg, Q, Xm, known)
        z = torch.randn(x0.shape, generator=g)

        def fn(x, t):
            return unet(assemble_input(cfg, x, pre, post), t)

        with torch.no_grad():
            if args.sampler == "ddim" or cfg.objective == "regress":
                x = generate(fn, sched, x0, known1, z, args.steps, prediction=cfg.prediction, objective=cfg.objective)
            else:
                x = ddpm_sample(fn, sched, x0, known1, z, generator=g, prediction=cfg.prediction)
        Qm = unflat_cf(x / cfg.residual_scale + qi if cfg.residual else x, J)
        Qh = hermite_rotations(Q, known)
        for name, q6, xt in (("interp", Qi, Xi), ("hermite_rot+interp_pos", Qh, Xi), ("model", Qm, Xm),
                             ("model_rot+interp_pos", Qm, Xi), ("interp_rot+model_pos", Qi, Xm)):
            l2q, l2p, npss_ = metrics(q6, xt, Q, X, gen, parents, mean, std)
            rows.append({"gap": gap, "method": name, "l2q": round(l2q, 5), "l2p": round(l2p, 5),
                         "npss": round(npss_, 6)})
            print(json.dumps(rows[-1]), flush=True)
    return rows


if __name__ == "__main__":
    main()
