"""Full-size parity fixture for ``cargo xtask parity-full`` (too large to commit).

Builds the report's exact configuration from seeded random reference modules — SimpleUnet
``angles`` with ``down_channels [256, 512, 1024]``, kernel 5, time embedding 32, 22 joints, window 50,
and the PositionLSTM 3 x 256 — writes them as PyTorch Lightning checkpoints the way the report's code
does (UNet keys ``model.*``, hyper-parameters inside), converts them with ``convert.py lightning``
into a bundle, reads that bundle back into PyTorch and records one forward of each network:

- ``OUT/full.mib.safetensors``: the converted bundle (what mib-model loads).
- ``OUT/full_golden.safetensors``: ``golden.input`` [2, 132, 50], ``golden.t`` [2], ``golden.time_emb``,
  ``golden.conv0``, ``golden.downs.{i}``, ``golden.ups.{i}``, ``golden.output_conv``, ``golden.output``,
  ``golden.lstm_input`` [2, 66, 50], ``golden.lstm_output``.

Usage: ``weights_convert/.venv/bin/python weights_convert/parity_full.py --out target/parity-full``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import convert  # noqa: E402
from golden import randomise_bn, skeleton  # noqa: E402
from mib_ref.bundle import read_bundle, save_safetensors  # noqa: E402
from mib_ref.lstm import LstmConfig, PositionLSTM  # noqa: E402
from mib_ref.unet import SimpleUnet, UnetConfig  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="target/parity-full", help="output folder")
    ap.add_argument("--seed", type=int, default=2024)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    os.makedirs(args.out, exist_ok=True)

    ucfg = UnetConfig()  # the report's configuration (defaults)
    torch.manual_seed(args.seed)
    unet = SimpleUnet(ucfg)
    randomise_bn(unet, torch.Generator().manual_seed(args.seed + 1))
    lcfg = LstmConfig()
    torch.manual_seed(args.seed + 2)
    lstm = PositionLSTM(lcfg)

    unet_ckpt = os.path.join(args.out, "unet.ckpt")
    lstm_ckpt = os.path.join(args.out, "lstm.ckpt")
    torch.save({"state_dict": {f"model.{k}": v for k, v in unet.state_dict().items()},
                "hyper_parameters": {"window": ucfg.window, "n_joints": ucfg.n_joints,
                                     "time_emb_dim": ucfg.time_emb_dim,
                                     "down_channels": list(ucfg.down_channels),
                                     "kernel_size": ucfg.kernel_size, "n_diffusion_timesteps": 1000},
                "global_step": 0}, unet_ckpt)
    torch.save({"state_dict": dict(lstm.state_dict()),
                "hyper_parameters": {"hidden_size": lcfg.hidden, "num_layers": lcfg.num_layers}},
               lstm_ckpt)
    sk_json = os.path.join(args.out, "skeleton.json")
    with open(sk_json, "w") as f:
        json.dump({"skeleton": skeleton(), "window": ucfg.window,
                   "canonical": {"trajectory_joint": 1, "forward_axis": [0.0, 0.0, 1.0], "facing_frame": 9}}, f)
    bundle = os.path.join(args.out, "full.mib.safetensors")
    rc = convert.main(["lightning", "--unet", unet_ckpt, "--lstm", lstm_ckpt, "--skeleton-json", sk_json,
                       "-o", bundle])
    if rc != 0:
        return rc

    _, unet_b, lstm_b = read_bundle(bundle)
    g = torch.Generator().manual_seed(args.seed + 3)
    x = torch.randn(2, ucfg.in_channels(), ucfg.window, generator=g)
    t = torch.tensor([7.0, 613.0])
    lx = torch.randn(2, 3 * lcfg.n_joints, lcfg.window, generator=g) * 20
    trace: dict = {}
    with torch.no_grad():
        unet_b(x, t, trace)
        lout = lstm_b(lx)
    tensors = {"golden.input": x, "golden.t": t, "golden.lstm_input": lx, "golden.lstm_output": lout}
    tensors.update({f"golden.{k}": v for k, v in trace.items()})
    golden = os.path.join(args.out, "full_golden.safetensors")
    save_safetensors(tensors, golden, {"mib_golden": json.dumps({"format_version": 1, "case": "parity_full",
                                                                 "seed": args.seed})})
    print(f"wrote {bundle} and {golden}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
