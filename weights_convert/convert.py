"""Convert trained weights into a mib model bundle (docs/FORMATS.md §2).

Subcommands:
- ``ours``: our training checkpoints (``unet.ckpt.pt`` [+ ``lstm.ckpt.pt``] from ``train.py``) →
  bundle (EMA weights).
- ``lightning``: PyTorch Lightning ``.ckpt`` files as the report's code writes them (UNet keys
  prefixed ``model.``, ``hyper_parameters`` inside; LSTM keys ``temporal_processing.*``,
  ``output_layer.*``, with or without a ``model.`` prefix) → bundle. The architecture is inferred
  from the tensor names and shapes and checked against the hyper-parameters; anything that does not
  match a known architecture is refused with a message naming the tensor.
- ``merge``: the UNet of one bundle and the LSTM of another → one bundle.

Skeleton, canonicalisation and L2P statistics come from ``--export`` (a ``mib export`` file) or
``--skeleton-json`` (a JSON file with ``skeleton`` and optionally ``canonical`` and ``stats``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys

import torch
from safetensors.torch import load_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from mib_ref.bundle import _load_strict, make_meta, read_bundle, write_bundle  # noqa: E402
from mib_ref.data import load_export  # noqa: E402
from mib_ref.diffusion import Schedule  # noqa: E402
from mib_ref.lstm import LstmConfig, PositionLSTM  # noqa: E402
from mib_ref.unet import SimpleUnet, UnetConfig  # noqa: E402


class ConvertError(Exception):
    """A checkpoint that does not match a known architecture, or inconsistent inputs."""


def _strip_prefix(sd: dict, prefix: str) -> dict:
    if sd and all(k.startswith(prefix) for k in sd):
        return {k[len(prefix):]: v for k, v in sd.items()}
    return dict(sd)


def _check_strict(module: torch.nn.Module, sd: dict, what: str) -> None:
    """Same names and shapes as ``module`` (``num_batches_tracked`` optional), else ConvertError."""
    try:
        _load_strict(module, "", {k: v for k, v in sd.items() if not k.endswith("num_batches_tracked")}, what)
    except ValueError as e:
        raise ConvertError(str(e)) from None


def _need(sd: dict, key: str, what: str, ndim: int) -> torch.Tensor:
    if key not in sd:
        raise ConvertError(f"{what}: no tensor {key!r}; keys look like {sorted(sd)[:6]} — not a SimpleUnet/PositionLSTM")
    t = sd[key]
    if t.dim() != ndim:
        raise ConvertError(f"{what}: tensor {key} has shape {tuple(t.shape)}, expected {ndim} dimensions")
    return t


def infer_unet(sd: dict, hp: dict, what: str, window: int | None) -> UnetConfig:
    """Architecture of a SimpleUnet state dict (``model.`` already stripped)."""
    te = _need(sd, "time_mlp.1.weight", what, 2)
    c0 = _need(sd, "conv0.weight", what, 3)
    out = _need(sd, "output.weight", what, 3)
    n_down = len({int(m.group(1)) for k in sd for m in [re.match(r"downs\.(\d+)\.", k)] if m})
    down = [c0.shape[0]] + [_need(sd, f"downs.{i}.conv1.weight", what, 3).shape[0] for i in range(n_down)]
    if out.shape[0] % 6:
        raise ConvertError(f"{what}: output.weight has {out.shape[0]} output channels, not a multiple of 6 (J*6)")
    j = out.shape[0] // 6
    c_in = c0.shape[1]
    layouts = {6 * j: ("angles", False), 9 * j: ("cond", False), 12 * j + 1: ("angles", True),
               15 * j + 1: ("cond", True)}
    if c_in not in layouts:
        raise ConvertError(f"{what}: conv0.weight takes {c_in} input channels; with {j} joints a known UNet takes "
                           f"{6 * j} (angles), {9 * j} (cond), {12 * j + 1} or {15 * j + 1} (residual)")
    variant, residual = layouts[c_in]
    win = hp.get("window", window)
    if win is None:
        raise ConvertError(f"{what}: window length unknown (no hyper_parameters.window); pass --window or --export")
    cfg = UnetConfig(variant=variant, n_joints=j, window=int(win), time_emb_dim=te.shape[0],
                     down_channels=[int(c) for c in down], kernel_size=c0.shape[2], residual=residual)
    for key, val in (("n_joints", cfg.n_joints), ("time_emb_dim", cfg.time_emb_dim),
                     ("down_channels", cfg.down_channels), ("kernel_size", cfg.kernel_size)):
        if key in hp and (list(hp[key]) if isinstance(val, list) else hp[key]) != val:
            raise ConvertError(f"{what}: hyper_parameters.{key} = {hp[key]} but the tensors say {val}")
    if window is not None and int(win) != window:
        raise ConvertError(f"{what}: checkpoint window {win} differs from the export's / --window {window}")
    _check_strict(SimpleUnet(cfg), sd, what)
    return cfg


def infer_lstm(sd: dict, hp: dict, what: str, n_joints: int, window: int | None, residual: bool) -> LstmConfig:
    """Architecture of a PositionLSTM state dict."""
    w0 = _need(sd, "temporal_processing.weight_ih_l0", what, 2)
    hh = _need(sd, "temporal_processing.weight_hh_l0", what, 2)
    layers = len([k for k in sd if re.fullmatch(r"temporal_processing\.weight_ih_l\d+", k)])
    hidden = hh.shape[1]
    if w0.shape[0] != 4 * hidden:
        raise ConvertError(f"{what}: temporal_processing.weight_ih_l0 has {w0.shape[0]} rows, expected 4*{hidden}")
    win = w0.shape[1]
    if window is not None and win != window:
        raise ConvertError(f"{what}: LSTM input size {win} differs from the window {window}")
    cfg = LstmConfig(n_joints=n_joints, window=win, hidden=hidden, num_layers=layers, residual=residual)
    for key, val in (("hidden_size", hidden), ("num_layers", layers)):
        if key in hp and hp[key] != val:
            raise ConvertError(f"{what}: hyper_parameters.{key} = {hp[key]} but the tensors say {val}")
    _check_strict(PositionLSTM(cfg), sd, what)
    return cfg


def load_lightning(path: str) -> tuple[dict, dict]:
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 — any unreadable file is one clear error
        raise ConvertError(f"{path}: cannot read checkpoint: {e}") from None
    if not isinstance(ck, dict) or "state_dict" not in ck:
        raise ConvertError(f"{path}: not a PyTorch Lightning checkpoint (no 'state_dict')")
    hp = ck.get("hyper_parameters") or {}
    return ck["state_dict"], dict(hp)


def skeleton_info(args) -> dict:
    if args.export:
        ex = load_export(args.export)
        m = ex.meta
        return {"skeleton": m["skeleton"], "window": m["window"],
                "canonical": {"trajectory_joint": m["trajectory_joint"], "forward_axis": m["forward_axis"],
                              "facing_frame": m["facing_frame"]},
                "stats": {"pos_mean": [float(v) for v in ex.pos_mean], "pos_std": [float(v) for v in ex.pos_std]},
                "source": os.path.abspath(args.export)}
    if args.skeleton_json:
        with open(args.skeleton_json) as f:
            d = json.load(f)
        j = len(d["skeleton"]["names"])
        return {"skeleton": d["skeleton"], "window": d.get("window", args.window),
                "canonical": d.get("canonical", {"trajectory_joint": 0, "forward_axis": [0.0, 1.0, 0.0],
                                                 "facing_frame": 9}),
                "stats": d.get("stats", {"pos_mean": [0.0] * (3 * j), "pos_std": [1.0] * (3 * j)}),
                "source": os.path.abspath(args.skeleton_json)}
    raise ConvertError("skeleton unknown: pass --export EXPORT.safetensors or --skeleton-json FILE")


def convert_lightning(args) -> str:
    info = skeleton_info(args)
    window = info["window"] if info["window"] is not None else args.window
    usd, uhp = load_lightning(args.unet)
    usd = _strip_prefix(usd, "model.")
    ucfg = infer_unet(usd, uhp, args.unet, window)
    if ucfg.n_joints != len(info["skeleton"]["names"]):
        raise ConvertError(f"{args.unet}: {ucfg.n_joints} joints but the skeleton has {len(info['skeleton']['names'])}")
    lcfg, lsd = None, None
    if args.lstm:
        lsd, lhp = load_lightning(args.lstm)
        lsd = _strip_prefix(lsd, "model.")
        lcfg = infer_lstm(lsd, lhp, args.lstm, ucfg.n_joints, ucfg.window, args.lstm_residual)
    steps = int(uhp.get("n_diffusion_timesteps", 1000))
    # The report's code rescales the linear schedule as 1000/steps * (1e-4, 0.02).
    scale = 1000 / steps
    sched = Schedule(steps=steps, beta_start=scale * 1e-4, beta_end=scale * 0.02)
    prov = {"data": f"converted from {os.path.abspath(args.unet)}" + (f" and {os.path.abspath(args.lstm)}" if args.lstm else ""),
            "split": "unknown", "steps": int(torch.load(args.unet, map_location="cpu", weights_only=False).get("global_step", 0)),
            "wall_time_s": 0, "hardware": "unknown", "code_revision": "report (Lightning checkpoint)",
            "val_metrics": {}, "skeleton_from": info["source"]}
    meta = make_meta(ucfg, lcfg, sched, info["skeleton"], info["canonical"], info["stats"], args.max_gap, prov)
    write_bundle(args.out, meta, usd, lsd, f16=args.f16)
    return args.out


def convert_ours(args) -> str:
    from train import write_run_bundle  # the same code the training run uses

    info = skeleton_info(args)
    d = os.path.dirname(os.path.abspath(args.unet))
    tmp = os.path.join(os.path.dirname(os.path.abspath(args.out)), ".convert_tmp")
    os.makedirs(tmp, exist_ok=True)
    try:
        for net, p in (("unet", args.unet), ("lstm", args.lstm)):
            if p:
                s = torch.load(p, map_location="cpu", weights_only=False)
                if not isinstance(s, dict) or s.get("kind") != "mib-train-checkpoint" or s.get("net") != net:
                    raise ConvertError(f"{p}: not a train.py {net} checkpoint")
                torch.save(s, os.path.join(tmp, f"{net}.ckpt.pt"))
        b = write_run_bundle(tmp, info, args.f16)
        os.replace(b, args.out)
    finally:
        for f in os.listdir(tmp):
            os.remove(os.path.join(tmp, f))
        os.rmdir(tmp)
    del d
    return args.out


def merge(args) -> str:
    meta_u, unet, _ = read_bundle(args.unet_bundle)
    meta_l, _, lstm = read_bundle(args.lstm_bundle)
    if lstm is None:
        raise ConvertError(f"{args.lstm_bundle}: has no LSTM")
    for key in ("skeleton",):
        if meta_u[key]["names"] != meta_l[key]["names"] or meta_u[key]["parents"] != meta_l[key]["parents"]:
            raise ConvertError("the two bundles were made for different skeletons")
    if meta_u["unet"]["window"] != meta_l["lstm"]["window"]:
        raise ConvertError("the two bundles have different windows")
    meta = dict(meta_u)
    meta["lstm"] = meta_l["lstm"]
    prov = dict(meta_u["provenance"])
    prov["lstm_from"] = meta_l["provenance"]
    meta["provenance"] = prov
    write_bundle(args.out, meta, unet.state_dict(), lstm.state_dict(), f16=args.f16)
    return args.out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)

    def common(p):
        p.add_argument("--export", help="mib export file: skeleton, canonical, stats, window")
        p.add_argument("--skeleton-json", help="JSON with 'skeleton' (and optional 'canonical', 'stats', 'window')")
        p.add_argument("--window", type=int, default=None, help="window length when no export/hparams give it")
        p.add_argument("--max-gap", type=int, default=15, help="largest gap the model supports (metadata)")
        p.add_argument("--f16", action="store_true", help="store weights as F16")
        p.add_argument("-o", "--out", required=True)

    p = sub.add_parser("lightning", help="report's Lightning checkpoints → bundle")
    p.add_argument("--unet", required=True, help="UNet .ckpt (state_dict keys 'model.*')")
    p.add_argument("--lstm", help="PositionLSTM .ckpt (keys 'temporal_processing.*', 'output_layer.*')")
    p.add_argument("--lstm-residual", action="store_true", help="the LSTM was trained on residuals (not the report)")
    common(p)
    p = sub.add_parser("ours", help="train.py checkpoints → bundle")
    p.add_argument("--unet", required=True, help="unet.ckpt.pt")
    p.add_argument("--lstm", help="lstm.ckpt.pt")
    common(p)
    p = sub.add_parser("merge", help="UNet of one bundle + LSTM of another")
    p.add_argument("unet_bundle")
    p.add_argument("lstm_bundle")
    p.add_argument("--f16", action="store_true")
    p.add_argument("-o", "--out", required=True)
    args = ap.parse_args(argv)
    try:
        out = {"lightning": convert_lightning, "ours": convert_ours, "merge": merge}[args.cmd](args)
    except (ConvertError, ValueError, OSError, KeyError) as e:
        print(f"convert: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out} ({os.path.getsize(out)} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
