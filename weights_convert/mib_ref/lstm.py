"""The position model "PositionLSTM" (REFERENCE.md), with the report's state-dict names.

The LSTM runs over the ``J*3`` translation channels as its sequence: each step is one channel's
whole ``N``-frame trajectory (``input_size = window``), then ``output_layer`` maps every hidden state
back to ``N`` frames. Option ``residual`` (ours): the input carries interpolated translations on
generated frames instead of zeros and the output is the difference from them (FORMATS.md).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn


@dataclass
class LstmConfig:
    """Architecture of the position LSTM; defaults are the report's (3 layers x 256)."""

    n_joints: int = 22
    window: int = 50
    hidden: int = 256
    num_layers: int = 3
    residual: bool = False

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_json(d: dict) -> "LstmConfig":
        return LstmConfig(n_joints=int(d["n_joints"]), window=int(d["window"]), hidden=int(d["hidden"]),
                          num_layers=int(d["num_layers"]), residual=bool(d.get("residual", False)))


class PositionLSTM(nn.Module):
    """# Shapes
    ``forward(x [B, J*3, N]) -> [B, J*3, N]``.
    """

    def __init__(self, cfg: LstmConfig):
        super().__init__()
        self.cfg = cfg
        self.temporal_processing = nn.LSTM(cfg.window, cfg.hidden, cfg.num_layers, batch_first=True)
        self.output_layer = nn.Linear(cfg.hidden, cfg.window)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.temporal_processing(x)
        return self.output_layer(h)
