"""Training data: the ``mib export`` reader, rotation maths (ortho6D, quaternions, SLERP), the
interpolation baseline, known-frame masks / gap sampling, and assembly of network inputs.

Everything here follows docs/FORMATS.md: ortho6D is the first two columns of the rotation matrix,
quaternions are ``(x, y, z, w)``, interpolation is translation LERP and shortest-arc SLERP of local
rotations between the nearest known frames with weights ``k/(g+1)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import load_file


@dataclass
class Export:
    """A loaded ``mib export`` file."""

    Q: torch.Tensor  # [W, N, J, 6] f32
    X: torch.Tensor  # [W, N, J, 3] f32
    window_clip: torch.Tensor
    window_start: torch.Tensor
    pos_mean: torch.Tensor  # [J*3] f64
    pos_std: torch.Tensor  # [J*3] f64
    meta: dict
    path: str = ""

    @property
    def n_windows(self) -> int:
        return self.Q.shape[0]


def read_metadata(path: str, key: str) -> dict:
    """The JSON document stored under ``key`` in a safetensors header's ``__metadata__``."""
    with safe_open(path, framework="pt") as f:
        md = f.metadata() or {}
    if key not in md:
        raise ValueError(f"{path}: no {key!r} metadata key (found {sorted(md)})")
    return json.loads(md[key])


def load_export(path: str) -> Export:
    """Read a ``mib export`` file (FORMATS.md §1), checking shapes against its metadata."""
    t = load_file(path)
    meta = read_metadata(path, "mib_export")
    for name in ("Q", "X", "window_clip", "window_start", "pos_mean", "pos_std"):
        if name not in t:
            raise ValueError(f"{path}: missing tensor {name!r}")
    Q, X = t["Q"].float(), t["X"].float()
    W, N, J, six = Q.shape
    if six != 6 or X.shape != (W, N, J, 3):
        raise ValueError(f"{path}: Q {tuple(Q.shape)} / X {tuple(X.shape)} do not match [W,N,J,6]/[W,N,J,3]")
    if N != meta["window"] or J != len(meta["skeleton"]["names"]):
        raise ValueError(f"{path}: window {N} / joints {J} disagree with metadata")
    return Export(Q, X, t["window_clip"], t["window_start"], t["pos_mean"].double(), t["pos_std"].double(),
                  meta, path)


# ---------------------------------------------------------------------------------------------
# Rotation maths (vectorised over leading dims)


def ortho6d_to_matrix(q6: torch.Tensor) -> torch.Tensor:
    """``[..., 6]`` (column 0 then column 1) → rotation matrices ``[..., 3, 3]`` by Gram–Schmidt."""
    a0, a1 = q6[..., 0:3], q6[..., 3:6]
    b0 = torch.nn.functional.normalize(a0, dim=-1)
    b1 = torch.nn.functional.normalize(a1 - (b0 * a1).sum(-1, keepdim=True) * b0, dim=-1)
    b2 = torch.cross(b0, b1, dim=-1)
    return torch.stack([b0, b1, b2], dim=-1)


def matrix_to_ortho6d(r: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]`` → ``[R00, R10, R20, R01, R11, R21]``."""
    return torch.cat([r[..., :, 0], r[..., :, 1]], dim=-1)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternions ``(x, y, z, w)`` ``[..., 4]`` → ``[..., 3, 3]``."""
    x, y, z, w = q.unbind(-1)
    r = torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], dim=-1)
    return r.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(r: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``[..., 3, 3]`` → unit quaternions ``(x, y, z, w)`` (Shepperd's method)."""
    m00, m01, m02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    m10, m11, m12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    m20, m21, m22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    tr = m00 + m11 + m22
    cands = torch.stack([
        torch.stack([m21 - m12, m02 - m20, m10 - m01, 1 + tr], -1),
        torch.stack([1 + m00 - m11 - m22, m01 + m10, m02 + m20, m21 - m12], -1),
        torch.stack([m01 + m10, 1 - m00 + m11 - m22, m12 + m21, m02 - m20], -1),
        torch.stack([m02 + m20, m12 + m21, 1 - m00 - m11 + m22, m10 - m01], -1),
    ], dim=-2)  # [..., 4, 4]; row k is 4 q q_k-ish, pick the best conditioned
    diag = torch.stack([tr, m00, m11, m22], -1)
    best = diag.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    return torch.nn.functional.normalize(q, dim=-1)


def slerp(q0: torch.Tensor, q1: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Shortest-arc SLERP of unit quaternions ``[..., 4]`` with weights ``w`` ``[..., 1]``."""
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    s = torch.sin(theta)
    near = dot > 0.9995
    safe_s = torch.where(near, torch.ones_like(s), s)
    a = torch.where(near, 1 - w, torch.sin((1 - w) * theta) / safe_s)
    b = torch.where(near, w, torch.sin(w * theta) / safe_s)
    return torch.nn.functional.normalize(a * q0 + b * q1, dim=-1)


# ---------------------------------------------------------------------------------------------
# Interpolation baseline over an arbitrary known-frame mask


def neighbours(known: torch.Tensor):
    """For mask ``[B, N]`` (bool): previous and next known frame of every frame and the weight
    ``(f - prev) / (next - prev)``. A frame before the first (after the last) known frame uses the
    first (last) known frame with weight 0. Known frames: prev = next = f, weight 0."""
    B, N = known.shape
    idx = torch.arange(N, device=known.device).expand(B, N)
    prev = torch.where(known, idx, torch.full_like(idx, -1)).cummax(dim=1).values
    nxt = torch.where(known, idx, torch.full_like(idx, N)).flip(1).cummin(dim=1).values.flip(1)
    prev_ok, next_ok = prev >= 0, nxt < N
    prev = torch.where(prev_ok, prev, nxt)
    nxt = torch.where(next_ok, nxt, prev)
    span = (nxt - prev).to(torch.float64)
    w = torch.where(span > 0, (idx - prev).to(torch.float64) / span.clamp(min=1), torch.zeros_like(span))
    return prev, nxt, w


def ortho6d_to_quat(q6: torch.Tensor) -> torch.Tensor:
    """``[..., 6]`` → unit quaternions ``(x, y, z, w)`` ``[..., 4]`` (computed in f64)."""
    return matrix_to_quat(ortho6d_to_matrix(q6.double()))


def interpolate(Q: torch.Tensor, X: torch.Tensor, known: torch.Tensor, quat: torch.Tensor | None = None):
    """Interpolation baseline. ``Q [B, N, J, 6]``, ``X [B, N, J, 3]``, ``known [B, N]`` →
    ``(Q_interp, X_interp)``; on known frames both are the inputs exactly. Computed in f64.
    ``quat [B, N, J, 4]``, when given, is ``ortho6d_to_quat(Q)`` precomputed (a training speed-up)."""
    known = known.to(torch.bool)
    prev, nxt, w = neighbours(known)
    B, N, J, _ = Q.shape

    def gather(a, ix):
        return torch.gather(a, 1, ix[:, :, None, None].expand(B, N, J, a.shape[-1]))

    Qd, Xd = Q.double(), X.double()
    w4 = w[:, :, None, None]
    x_i = gather(Xd, prev) * (1 - w4) + gather(Xd, nxt) * w4
    if quat is None:
        q0 = matrix_to_quat(ortho6d_to_matrix(gather(Qd, prev)))
        q1 = matrix_to_quat(ortho6d_to_matrix(gather(Qd, nxt)))
    else:
        q0, q1 = gather(quat.double(), prev), gather(quat.double(), nxt)
    q_i = matrix_to_ortho6d(quat_to_matrix(slerp(q0, q1, w4.expand(B, N, J, 1))))
    k4 = known[:, :, None, None]
    return torch.where(k4, Q, q_i.to(Q.dtype)), torch.where(k4, X, x_i.to(X.dtype))


# The velocity-aware base: cubic Hermite between the keys in the tangent space at the left key.
# Tangents come from the key and the known frame just outside it (the secant where that frame is
# not known), blended toward the secant by ``min(1, HERMITE_REACH / gap)``: a short gap carries the
# keys' velocity on in full, a long one only part of it (at 30 fps, 15 frames = 0.5 s). The base
# ``"hermite2"`` squares that blend, ``min(1, HERMITE_REACH / gap)²``: the same up to 15 frames,
# a quarter of the keys' velocity at 30 and a ninth at 45.
HERMITE_REACH = 15.0


def _qmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], -1)


def _qconj(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([-q[..., :3], q[..., 3:]], -1)


def _qlog(q: torch.Tensor) -> torch.Tensor:
    """Rotation vector (axis × angle, angle in [0, π]) of unit quaternions ``[..., 4]``."""
    q = torch.where(q[..., 3:] < 0, -q, q)
    v = q[..., :3]
    s = v.norm(dim=-1, keepdim=True)
    angle = 2 * torch.atan2(s, q[..., 3:])
    return torch.where(s > 1e-12, v / s.clamp(min=1e-12) * angle, 2 * v)


def _qexp(r: torch.Tensor) -> torch.Tensor:
    """Unit quaternion of rotation vectors ``[..., 3]``."""
    a = r.norm(dim=-1, keepdim=True)
    half = 0.5 * a
    k = torch.where(a > 1e-12, torch.sin(half) / a.clamp(min=1e-12), torch.full_like(a, 0.5))
    return torch.cat([r * k, torch.cos(half)], -1)


def hermite_rotations(Q: torch.Tensor, known: torch.Tensor, quat: torch.Tensor | None = None,
                      reach: float = HERMITE_REACH, falloff: int = 1) -> torch.Tensor:
    """The velocity-aware rotation base ``[B, N, J, 6]``: in a gap between known frames ``a < f < b``
    with ``g = b - a - 1`` missing frames and ``w = (f - a) / (b - a)``, the rotation is
    ``q_a · exp(h10(w)·(b−a)·m_a + h01(w)·L + h11(w)·(b−a)·m_b)`` with ``L = log(q_a⁻¹ q_b)``, the
    cubic Hermite basis ``h``, and tangents ``m = s + λ (v − s)``: ``s = L / (b − a)`` the secant,
    ``v`` the per-frame velocity at the key from the known frame outside it (``log(q_{a−1}⁻¹ q_a)``
    and ``log(q_a⁻¹ q_{b+1}) − L``, in ``q_a``'s frame), ``λ = min(1, reach / g) ** falloff``; where the frame
    outside a key is not known, that tangent is the secant. With both tangents the secant this is
    SLERP exactly. Frames that are known, or before the first / after the last known frame, are as
    :func:`interpolate` gives them. Computed in f64."""
    known = known.to(torch.bool)
    prev, nxt, w = neighbours(known)
    B, N, J, _ = Q.shape

    def gather(a, ix):
        return torch.gather(a, 1, ix.clamp(0, N - 1)[:, :, None, None].expand(B, N, J, a.shape[-1]))

    q = matrix_to_quat(ortho6d_to_matrix(Q.double())) if quat is None else quat.double()
    before, after = prev - 1, nxt + 1
    ok_a = ((before >= 0) & torch.gather(known, 1, before.clamp(0, N - 1)))[:, :, None, None]
    ok_b = ((after < N) & torch.gather(known, 1, after.clamp(0, N - 1)))[:, :, None, None]
    span = (nxt - prev).to(torch.float64)[:, :, None, None]
    lam = (reach / (span - 1).clamp(min=1)).clamp(max=1.0) ** falloff
    qa = gather(q, prev)
    inv_a = _qconj(qa)
    L = _qlog(_qmul(inv_a, gather(q, nxt)))
    sec = L / span.clamp(min=1)
    v_a = -_qlog(_qmul(inv_a, gather(q, before)))
    v_b = _qlog(_qmul(inv_a, gather(q, after))) - L
    m_a = torch.where(ok_a, sec + lam * (v_a - sec), sec)
    m_b = torch.where(ok_b, sec + lam * (v_b - sec), sec)
    t = w[:, :, None, None]
    h10, h01, h11 = t * (1 - t) ** 2, t * t * (3 - 2 * t), t * t * (t - 1)
    r = h10 * span * m_a + h01 * L + h11 * span * m_b
    qh = matrix_to_ortho6d(quat_to_matrix(_qmul(qa, _qexp(r))))
    inside = (~known)[:, :, None, None] & (span > 0)
    Qi = interpolate(Q, torch.zeros_like(Q[..., :3]), known, quat)[0]
    return torch.where(inside, qh.to(Q.dtype), Qi)


BASES = ("slerp", "hermite", "hermite2")


def rotation_base(base: str, Q: torch.Tensor, known: torch.Tensor, quat: torch.Tensor | None = None) -> torch.Tensor:
    """The residual's rotation base: ``"slerp"`` (:func:`interpolate`), ``"hermite"``
    (:func:`hermite_rotations`) or ``"hermite2"`` (the same with the blend squared)."""
    if base == "slerp":
        return interpolate(Q, torch.zeros_like(Q[..., :3]), known, quat)[0]
    if base == "hermite":
        return hermite_rotations(Q, known, quat)
    if base == "hermite2":
        return hermite_rotations(Q, known, quat, falloff=2)
    raise ValueError(f"unknown residual base {base!r} (expected one of {BASES})")


def interpolate_translation(X: torch.Tensor, known: torch.Tensor) -> torch.Tensor:
    """Translation LERP only (the same rule as :func:`interpolate`), ``X [B, N, J, 3]``."""
    known = known.to(torch.bool)
    prev, nxt, w = neighbours(known)
    B, N, J, D = X.shape
    ix = lambda i: i[:, :, None, None].expand(B, N, J, D)
    w4 = w[:, :, None, None]
    Xd = X.double()
    x_i = torch.gather(Xd, 1, ix(prev)) * (1 - w4) + torch.gather(Xd, 1, ix(nxt)) * w4
    return torch.where(known[:, :, None, None], X, x_i.to(X.dtype))


# ---------------------------------------------------------------------------------------------
# Known-frame masks


def centred_mask(n: int, gap: int) -> torch.Tensor:
    """Mask ``[N]`` with one gap at ``start = (N - gap) // 2``."""
    m = torch.ones(n, dtype=torch.bool)
    s = (n - gap) // 2
    m[s:s + gap] = False
    return m


def random_masks(rng: np.random.Generator, batch: int, n: int, max_gap: int, min_gap: int = 1,
                 two_gap_prob: float = 0.15) -> torch.Tensor:
    """Our default training masks ``[B, N]``: gap length uniform in ``[min_gap, max_gap]`` (so short
    gaps keep their share), at a uniform position with at least one known frame at each end of the
    window; with probability ``two_gap_prob`` a second gap, separated by at least one known frame."""
    max_gap = min(max_gap, n - 2)
    m = np.ones((batch, n), dtype=bool)
    for b in range(batch):
        g = int(rng.integers(min_gap, max_gap + 1))
        s = int(rng.integers(1, n - g))  # s in [1, n-1-g]
        m[b, s:s + g] = False
        if rng.random() < two_gap_prob:
            # room left of the gap: frames 1..s-2, right: s+g+1..n-2
            left, right = s - 2, n - 2 - (s + g)
            side = left if rng.random() < 0.5 else right
            if side >= 1:
                g2 = int(rng.integers(1, min(side, max_gap) + 1))
                if side == left:
                    s2 = int(rng.integers(1, s - g2))  # ends at most at s-2
                else:
                    s2 = int(rng.integers(s + g + 1, n - g2))
                m[b, s2:s2 + g2] = False
    return torch.from_numpy(m)


class ReportCurriculum:
    """The report's schedule: centred gaps, length uniform in ``[lo, lo+2]``; ``lo`` grows by one
    every ``threshold`` steps, the threshold itself growing by ``increment`` each time, until the
    window reaches ``cap``."""

    def __init__(self, increment: int = 4000, cap: int = 15, lo: int = 1):
        self.increment, self.cap, self.lo = increment, cap, lo
        self.threshold = increment
        self.next_change = increment

    def advance_to(self, step: int):
        while step >= self.next_change and self.lo + 2 < self.cap:
            self.lo += 1
            self.threshold += self.increment
            self.next_change += self.threshold

    def masks(self, rng: np.random.Generator, batch: int, n: int, step: int) -> torch.Tensor:
        self.advance_to(step)
        gaps = rng.integers(self.lo, self.lo + 3, size=batch)
        return torch.stack([centred_mask(n, int(g)) for g in gaps])


# ---------------------------------------------------------------------------------------------
# Network inputs


def flat_cf(a: torch.Tensor) -> torch.Tensor:
    """``[B, N, J, D]`` → channels-first ``[B, J*D, N]`` flattened ``(joint, D)``."""
    B, N = a.shape[:2]
    return a.reshape(B, N, -1).transpose(1, 2).contiguous()


def unflat_cf(a: torch.Tensor, j: int) -> torch.Tensor:
    """Inverse of :func:`flat_cf`."""
    B, C, N = a.shape
    return a.transpose(1, 2).reshape(B, N, j, C // j)


def unet_terms(variant: str, residual: bool, Q: torch.Tensor, X: torch.Tensor, known: torch.Tensor,
               quat: torch.Tensor | None = None, residual_scale: float = 1.0, base: str = "slerp",
               also_base: str = ""):
    """``(x0, cond_pre, cond_post, Q_interp_cf)`` for the rotation UNet (FORMATS.md "Input
    assembly"); ``cond_pre``/``cond_post`` are None when they have no channels. ``X`` is the
    translation input of the ``cond`` variant (ground truth in training). Residual:
    ``x0 = residual_scale * (Q - Q_interp)``, so generated rotations are ``Q_interp + x0 / scale``;
    ``Q_interp`` is the rotation base ``base`` (:func:`rotation_base`). ``also_base`` (residual only,
    "" for none): a second base whose channels follow ``Q_interp``'s in ``cond_post``, before the mask."""
    cond_pre = flat_cf(X) if variant == "cond" else None
    if residual:
        qi = flat_cf(rotation_base(base, Q, known, quat))
        x0 = (flat_cf(Q) - qi) * residual_scale
        x0 = torch.where(known[:, None, :].to(torch.bool), torch.zeros_like(x0), x0)
        mask = known.to(Q.dtype)[:, None, :]
        also = [flat_cf(rotation_base(also_base, Q, known, quat)).to(qi.dtype)] if also_base else []
        return x0, cond_pre, torch.cat([qi, *also, mask], dim=1), qi
    return flat_cf(Q), cond_pre, None, None


def denoiser_terms(cfg, Q: torch.Tensor, X: torch.Tensor, known: torch.Tensor, quat: torch.Tensor | None = None):
    """:func:`unet_terms` with the settings of a rotation denoiser's config (``UnetConfig`` or
    ``TransformerConfig``): its variant, residual and scale, its base and second base."""
    return unet_terms(cfg.variant, cfg.residual, Q, X, known, quat, cfg.residual_scale,
                      getattr(cfg, "base", "slerp"), getattr(cfg, "also_base", ""))


def lstm_terms(residual: bool, X: torch.Tensor, known: torch.Tensor):
    """``(input, target, base)`` for the position LSTM: ``input [B, J*3, N]``; the model output is
    trained to equal ``target``; predicted translations are ``base + output``."""
    x = flat_cf(X)
    k = known.to(torch.bool)[:, None, :]
    if residual:
        xi = flat_cf(interpolate_translation(X, known))
        return xi, x - xi, xi
    inp = torch.where(k, x, torch.zeros_like(x))
    return inp, x, torch.zeros_like(x)
