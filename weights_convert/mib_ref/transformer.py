"""A transformer denoiser over the frames of a window: the architecture lever of issue 26.

It takes exactly the UNet's input (FORMATS.md "Input assembly": ``x_t``, then ``Q_interp`` and the
known-frame mask) and returns the same ``[B, J*6, N]``, so the diffusion schedule, the residual
parameterisation and the samplers are unchanged. Every frame is a token and every token attends to
every other, as in the SILK-style in-betweener the issue measured, where the UNet's convolutions see
the keys only through its receptive field.

``objective = "regress"`` is the deterministic control: the network sees ``x_t = 0`` at ``t = 0``
and is trained to output the clean residual directly, so one forward pass generates.

Research code: ``mib`` (Rust) runs only the UNet, and refuses these bundles.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from .unet import SimpleUnet, SinusoidalPositionEmbeddings, UnetConfig


@dataclass
class TransformerConfig:
    """Architecture of the transformer denoiser (the input-assembly fields mean what they mean in
    ``UnetConfig``)."""

    arch: str = "transformer"
    variant: str = "angles"
    n_joints: int = 22
    window: int = 50
    d_model: int = 192
    layers: int = 6
    heads: int = 4
    ff: int = 768
    dropout: float = 0.1
    residual: bool = True
    residual_scale: float = 32.0
    prediction: str = "x0"
    objective: str = "diffusion"  # "diffusion" or "regress" (deterministic, one pass)

    def in_channels(self) -> int:
        return 6 * self.n_joints + (6 * self.n_joints + 1 if self.residual else 0)

    def cond_pre_channels(self) -> int:
        return 0

    def cond_post_channels(self) -> int:
        return 6 * self.n_joints + 1 if self.residual else 0

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_json(d: dict) -> "TransformerConfig":
        c = TransformerConfig(**{k: d[k] for k in asdict(TransformerConfig()) if k in d})
        c.validate()
        return c

    def validate(self) -> None:
        if self.arch != "transformer":
            raise ValueError(f"not a transformer config (arch {self.arch!r})")
        if self.variant != "angles":
            raise ValueError(f"the transformer has only the 'angles' variant, not {self.variant!r}")
        if self.prediction != "x0":
            raise ValueError(f"the transformer predicts x0, not {self.prediction!r}")
        if self.objective not in ("diffusion", "regress"):
            raise ValueError(f"unknown objective {self.objective!r} (expected 'diffusion' or 'regress')")
        if self.d_model % self.heads:
            raise ValueError(f"d_model {self.d_model} is not a multiple of heads {self.heads}")


class DenoiserTransformer(nn.Module):
    """Pre-norm transformer encoder over frames.

    # Shapes
    ``forward(x [B, C_in, N], t [B]) -> [B, J*6, N]``, ``C_in = cfg.in_channels()``, ``N <= cfg.window``.
    """

    def __init__(self, cfg: TransformerConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        d = cfg.d_model
        self.input = nn.Linear(cfg.in_channels(), d)
        self.pos = nn.Parameter(torch.randn(cfg.window, d) * 0.02)
        self.time_mlp = nn.Sequential(SinusoidalPositionEmbeddings(d), nn.Linear(d, d), nn.GELU(), nn.Linear(d, d))
        layer = nn.TransformerEncoderLayer(d, cfg.heads, cfg.ff, cfg.dropout, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)
        self.output = nn.Linear(d, 6 * cfg.n_joints)

    def forward(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        n = x.shape[-1]
        h = self.input(x.transpose(1, 2)) + self.pos[:n] + self.time_mlp(t)[:, None, :]
        h = self.norm(self.encoder(h))
        return self.output(h).transpose(1, 2)


def config_from_json(d: dict):
    """The denoiser config of a bundle's or checkpoint's ``unet`` entry: a UNet unless ``arch`` says
    otherwise."""
    arch = d.get("arch", "unet")
    if arch == "unet":
        return UnetConfig.from_json(d)
    if arch == "transformer":
        return TransformerConfig.from_json(d)
    raise ValueError(f"unknown denoiser arch {arch!r} (expected 'unet' or 'transformer')")


def build_denoiser(cfg) -> nn.Module:
    return DenoiserTransformer(cfg) if isinstance(cfg, TransformerConfig) else SimpleUnet(cfg)
