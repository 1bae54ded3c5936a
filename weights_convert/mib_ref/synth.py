"""Tiny synthetic ``mib export`` files for tests and smoke runs (smooth random rotations).

Not motion capture: only the format and rough statistics resemble a real export.
"""

from __future__ import annotations

import json

import torch
from safetensors.torch import save_file

from .data import matrix_to_ortho6d, quat_to_matrix


def synthetic_export(path: str, windows: int = 64, window: int = 50, joints: int = 22, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, window)[None, :, None, None]
    freq = torch.rand(windows, 1, joints, 3, generator=g) * 6 + 1
    phase = torch.rand(windows, 1, joints, 3, generator=g) * 6.28
    amp = torch.rand(windows, 1, joints, 3, generator=g) * 0.8
    axis_angle = amp * torch.sin(freq * t + phase)  # [W, N, J, 3]
    angle = axis_angle.norm(dim=-1, keepdim=True).clamp(min=1e-8)
    quat = torch.cat([axis_angle / angle * torch.sin(angle / 2), torch.cos(angle / 2)], dim=-1)
    Q = matrix_to_ortho6d(quat_to_matrix(quat)).float()
    offsets = torch.randn(joints, 3, generator=g) * 10
    X = offsets.expand(windows, window, joints, 3).clone()
    X[:, :, 1, 0] = 100 * torch.sin(3 * t[..., 0, 0] + phase[:, :, 1, 0])
    X[:, :, 1, 1] = 90 + 3 * torch.sin(9 * t[..., 0, 0])
    X[:, :, 1, 2] = 50 * t[..., 0, 0]
    parents = [-1] + list(range(joints - 1))
    meta = {
        "format_version": 1, "window": window, "offset": 20, "facing_frame": 9,
        "trajectory_joint": 1, "forward_axis": [0.0, 0.0, 1.0], "frame_time": 1 / 30,
        "skeleton": {"names": [f"j{i}" for i in range(joints)], "parents": parents,
                     "offsets": offsets.tolist()},
        "clips": ["synthetic.bvh"], "skipped": [], "ortho6d": "columns01",
    }
    flat = X.reshape(-1, joints * 3).double()
    save_file({
        "Q": Q.contiguous(), "X": X.float().contiguous(),
        "window_clip": torch.zeros(windows, dtype=torch.int64),
        "window_start": torch.arange(windows, dtype=torch.int64) * 20,
        "pos_mean": flat.mean(0), "pos_std": flat.std(0, unbiased=False),
    }, path, metadata={"mib_export": json.dumps(meta)})
