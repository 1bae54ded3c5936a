"""The rotation denoiser "SimpleUnet" (REFERENCE.md), with the report's state-dict names.

Module names equal the report's checkpoint keys (``time_mlp.1``, ``conv0``, ``downs.{i}.conv1``,
``ups.{i}.transform``, ``output``, ``output_linear``) so a Lightning checkpoint loads by stripping
its ``model.`` prefix. Two variants: ``"angles"`` (input Q only) and ``"cond"`` (X then Q). Our
option ``residual`` only widens the input (see FORMATS.md "Input assembly"); the layers are the same.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import torch
import torch.nn.functional as F
from torch import nn


@dataclass
class UnetConfig:
    """Architecture of the rotation UNet; defaults are the report's training config."""

    variant: str = "angles"  # "angles" (Q only) or "cond" (X then Q)
    n_joints: int = 22
    window: int = 50
    time_emb_dim: int = 32
    down_channels: list[int] = field(default_factory=lambda: [256, 512, 1024])
    kernel_size: int = 5
    residual: bool = False
    residual_scale: float = 1.0  # residual only: x_0 = residual_scale * (Q - Q_interp)
    prediction: str = "epsilon"  # what the output is: "epsilon" (report) or "x0" (clean x_0)
    # "diffusion", or "regress": a research control trained deterministically (x_t = 0, t = 0, one
    # pass; see transformer.py). Written only when not "diffusion", so bundles `mib` runs are unchanged.
    objective: str = "diffusion"
    # residual only: the rotation base, "slerp", "hermite" or "hermite2" (data.rotation_base). Written only when
    # not "slerp", so existing bundles are unchanged.
    base: str = "slerp"
    # residual only, research: a second rotation base given to the network beside ``base`` (its channels
    # after the base's, before the mask); the residual is still taken from ``base``. "" for none. Written only
    # when set; `mib` does not run such a network.
    also_base: str = ""

    def in_channels(self) -> int:
        """Channels of the assembled input ``[B, C_in, N]`` (FORMATS.md)."""
        j = self.n_joints
        return (3 * j if self.variant == "cond" else 0) + 6 * j + self.cond_post_channels()

    def cond_pre_channels(self) -> int:
        """Non-diffused channels placed before ``x_t``."""
        return 3 * self.n_joints if self.variant == "cond" else 0

    def cond_post_channels(self) -> int:
        """Non-diffused channels placed after ``x_t``."""
        if not self.residual:
            return 0
        return 6 * self.n_joints * (2 if self.also_base else 1) + 1

    def to_json(self) -> dict:
        d = asdict(self)
        if d["objective"] == "diffusion":
            del d["objective"]
        if d["base"] == "slerp":
            del d["base"]
        if not d["also_base"]:
            del d["also_base"]
        return d

    @staticmethod
    def from_json(d: dict) -> "UnetConfig":
        return UnetConfig(
            variant=d["variant"], n_joints=int(d["n_joints"]), window=int(d["window"]),
            time_emb_dim=int(d["time_emb_dim"]), down_channels=[int(c) for c in d["down_channels"]],
            kernel_size=int(d["kernel_size"]), residual=bool(d.get("residual", False)),
            residual_scale=float(d.get("residual_scale", 1.0)),
            prediction=str(d.get("prediction", "epsilon")),
            objective=str(d.get("objective", "diffusion")),
            base=str(d.get("base", "slerp")),
            also_base=str(d.get("also_base", "")),
        )


class SinusoidalPositionEmbeddings(nn.Module):
    """``[sin(t f_i), cos(t f_i)]`` with ``f_i = exp(-ln(10000) i / (half - 1))``; no parameters."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        i = torch.arange(half, device=t.device, dtype=torch.float32)
        freqs = torch.exp(i * (-math.log(10000.0) / (half - 1)))
        arg = t.to(torch.float32)[:, None] * freqs[None, :]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class Block(nn.Module):
    """One U-Net level: conv-mish-BN, + time, conv-mish-BN, then ``transform``.

    Down blocks: ``conv1`` has stride 2 and ``transform`` is the identity. Up blocks: ``conv1`` takes
    ``2*in`` channels (current and skip) and ``transform`` is a ConvTranspose1d(k4, s2, p1).
    """

    def __init__(self, in_ch: int, out_ch: int, time_emb_dim: int, kernel_size: int, up: bool):
        super().__init__()
        pad = kernel_size // 2
        self.time_mlp = nn.Linear(time_emb_dim, out_ch)
        if up:
            self.conv1 = nn.Conv1d(2 * in_ch, out_ch, kernel_size, padding=pad)
            self.transform = nn.ConvTranspose1d(out_ch, out_ch, 4, stride=2, padding=1)
        else:
            self.conv1 = nn.Conv1d(in_ch, out_ch, kernel_size, stride=2, padding=pad)
            self.transform = nn.Identity()
        self.conv2 = nn.Conv1d(out_ch, out_ch, kernel_size, padding=pad)
        self.bnorm1 = nn.BatchNorm1d(out_ch)
        self.bnorm2 = nn.BatchNorm1d(out_ch)

    def forward(self, x: torch.Tensor, t_emb: torch.Tensor) -> torch.Tensor:
        h = self.bnorm1(F.mish(self.conv1(x)))
        h = h + F.mish(self.time_mlp(t_emb))[:, :, None]
        h = self.bnorm2(F.mish(self.conv2(h)))
        return self.transform(h)


class SimpleUnet(nn.Module):
    """The report's 1-D U-Net over frames.

    # Shapes
    ``forward(x [B, C_in, N], t [B]) -> [B, J*6, N]`` where ``C_in = cfg.in_channels()``.
    """

    def __init__(self, cfg: UnetConfig):
        super().__init__()
        if cfg.variant not in ("angles", "cond"):
            raise ValueError(f"unknown UNet variant {cfg.variant!r} (expected 'angles' or 'cond')")
        if cfg.objective not in ("diffusion", "regress"):
            raise ValueError(f"unknown objective {cfg.objective!r} (expected 'diffusion' or 'regress')")
        if cfg.prediction not in ("epsilon", "x0"):
            raise ValueError(f"unknown UNet prediction {cfg.prediction!r} (expected 'epsilon' or 'x0')")
        self.cfg = cfg
        down = list(cfg.down_channels)
        up = down[::-1]
        k = cfg.kernel_size
        out_dim = 6 * cfg.n_joints
        self.time_mlp = nn.Sequential(
            SinusoidalPositionEmbeddings(cfg.time_emb_dim),
            nn.Linear(cfg.time_emb_dim, cfg.time_emb_dim),
            nn.ReLU(),
        )
        self.conv0 = nn.Conv1d(cfg.in_channels(), down[0], k, padding=k // 2)
        self.downs = nn.ModuleList(
            [Block(down[i], down[i + 1], cfg.time_emb_dim, k, up=False) for i in range(len(down) - 1)]
        )
        self.ups = nn.ModuleList(
            [Block(up[i], up[i + 1], cfg.time_emb_dim, k, up=True) for i in range(len(up) - 1)]
        )
        self.output = nn.Conv1d(up[-1], out_dim, 1)
        self.output_linear = nn.Linear(out_dim, out_dim)

    def forward(self, x: torch.Tensor, t: torch.Tensor, trace: dict | None = None) -> torch.Tensor:
        """Predict ε. When ``trace`` is a dict, intermediate activations are stored in it under the
        golden-fixture names (FORMATS.md §3) without the ``golden.`` prefix."""
        t_emb = self.time_mlp(t)
        h = self.conv0(x)
        if trace is not None:
            trace["time_emb"] = t_emb
            trace["conv0"] = h
        skips = []
        for i, blk in enumerate(self.downs):
            h = blk(h, t_emb)
            skips.append(h)
            if trace is not None:
                trace[f"downs.{i}"] = h
        for i, blk in enumerate(self.ups):
            s = skips.pop()
            n = min(h.shape[-1], s.shape[-1])
            h = blk(torch.cat([h[..., :n], s[..., :n]], dim=1), t_emb)
            if trace is not None:
                trace[f"ups.{i}"] = h
        h = self.output(h)
        if trace is not None:
            trace["output_conv"] = h
        out = self.output_linear(h.transpose(1, 2)).transpose(1, 2)
        if trace is not None:
            trace["output"] = out
        return out


def assemble_input(cfg: UnetConfig, x_t: torch.Tensor, cond_pre: torch.Tensor | None,
                   cond_post: torch.Tensor | None) -> torch.Tensor:
    """Concatenate ``[cond_pre, x_t, cond_post]`` on channels (each ``[B, C, N]``; None if C is 0)."""
    parts = []
    if cfg.cond_pre_channels():
        parts.append(cond_pre)
    parts.append(x_t)
    if cfg.cond_post_channels():
        parts.append(cond_post)
    return torch.cat(parts, dim=1) if len(parts) > 1 else x_t
