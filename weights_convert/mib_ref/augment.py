"""Training-time augmentation of canonical windows (rotations ``Q [B, N, J, 6]``).

Three levers, each applied per window with its own probability (``train.py --mirror``,
``--slow``, ``--hold``):

- **Mirror**: the motion reflected left/right, with the left and right joints swapped.
- **Slow**: time warped to 0.5–1× speed (a random stretch of the window resampled to the whole
  window; rotations interpolated and re-orthonormalised).
- **Hold**: the window frozen before or after a random frame, as a character that stands still
  before it moves (or after), and as ``mib fill`` pads a short clip.

Only the rotations change: the default UNet (variant ``angles``) reads nothing else, and the
position LSTM is trained without augmentation.

# Mirroring on any rig
A reflection of the world ``M`` (``z → −z`` in the canonical frame: the character faces +X, +Y is
up) maps a pose with global joint rotations ``G_j`` to ``G'_σ(j) = M G_j C_j``, where ``σ`` swaps
left and right joints and ``C_j`` is a fixed reflection (det −1) of joint ``j``'s local frame onto its
partner's. In local rotations that is ``L'_σ(j) = C_p(j)ᵀ L_j C_j`` with ``C_world = M``. A rig whose
right chain has flipped local axes (as Bandai's: ``UpperArm_L`` offset +X, ``UpperArm_R`` −X) needs
a different ``C_j`` per joint, so ``C_j`` is estimated from the data: the mean of ``G_jᵀ M G_σ(j)`` over
every frame (left and right motions are equally common in the training set, so their average is
the mirror relation), projected to the nearest orthogonal matrix with det −1. ``C_σ(j) = C_jᵀ``
follows, so mirroring twice gives the window back exactly. :func:`Mirror.fk_error` measures how
well the estimate maps the rig (the joint positions of a mirrored pose against the reflected
positions of the original).
"""

from __future__ import annotations


import numpy as np
import torch

from .data import matrix_to_ortho6d, ortho6d_to_matrix

_SIDES = [("Left", "Right"), ("left", "right"), ("_L", "_R"), ("_l", "_r"), (".L", ".R"), ("L_", "R_")]


def partner_names(names: list[str]) -> list[int]:
    """Index of each joint's left/right partner (itself for centre joints), from the names."""
    index = {n: i for i, n in enumerate(names)}
    out = []
    for i, n in enumerate(names):
        p = i
        for a, b in _SIDES:
            for x, y in ((a, b), (b, a)):
                if x in n:
                    cand = n.replace(x, y)
                    if cand in index:
                        p = index[cand]
                        break
            if p != i:
                break
        out.append(p)
    for i, p in enumerate(out):
        if out[p] != i:
            raise ValueError(f"left/right partners are not symmetric: {names[i]} -> {names[p]} -> {names[out[p]]}")
    return out


def global_rotations(R: torch.Tensor, parents: list[int]) -> torch.Tensor:
    """Local rotation matrices ``[..., J, 3, 3]`` → global ones (parents before children)."""
    G = [None] * len(parents)
    for j, p in enumerate(parents):
        G[j] = R[..., j, :, :] if p < 0 else G[p] @ R[..., j, :, :]
    return torch.stack(G, dim=-3)


def positions(R: torch.Tensor, X: torch.Tensor, parents: list[int]) -> torch.Tensor:
    """Forward kinematics: local rotations ``[..., J, 3, 3]`` and translations ``[..., J, 3]`` →
    global positions ``[..., J, 3]``."""
    G, P = [None] * len(parents), [None] * len(parents)
    for j, p in enumerate(parents):
        if p < 0:
            G[j], P[j] = R[..., j, :, :], X[..., j, :]
        else:
            G[j] = G[p] @ R[..., j, :, :]
            P[j] = P[p] + (G[p] @ X[..., j, :, None])[..., 0]
    return torch.stack(P, dim=-2)


class Mirror:
    """Left/right mirroring of canonical windows of one rig (see the module docs)."""

    WORLD = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))

    def __init__(self, names: list[str], parents: list[int], offsets, Q: torch.Tensor, max_frames: int = 200_000,
                 offset_weight: float = 1e4):
        self.parents = [int(p) for p in parents]
        self.sigma = partner_names(names)
        if any(self.sigma[p] != q for j, (p, q) in enumerate(zip(self.parents, [self.parents[s] for s in self.sigma]))
               if p >= 0 and q >= 0):
            raise ValueError("left/right partners do not have partnered parents")
        frames = Q.reshape(-1, Q.shape[-2], 6)
        if frames.shape[0] > max_frames:
            frames = frames[torch.linspace(0, frames.shape[0] - 1, max_frames).long()]
        G = global_rotations(ortho6d_to_matrix(frames.double()), self.parents)  # [F, J, 3, 3]
        A = (G.transpose(-1, -2) @ self.WORLD @ G[:, self.sigma]).mean(0)  # [J, 3, 3]
        # the rig's bones must map exactly: C_j o_σ(c) = o_c for every child c (unit directions,
        # weighted far above the data term, which then only settles the twist of one-child chains)
        off = torch.tensor(offsets, dtype=torch.float64)
        for c, p in enumerate(self.parents):
            if p >= 0 and off[c].norm() > 1e-9 and off[self.sigma[c]].norm() > 1e-9:
                a, b = off[c] / off[c].norm(), off[self.sigma[c]] / off[self.sigma[c]].norm()
                A[p] += offset_weight * torch.outer(a, b)
        C = []
        for j in range(len(names)):
            u, _, vt = np.linalg.svd(A[j].numpy())
            d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
            c = u @ d @ vt  # nearest orthogonal matrix...
            if np.linalg.det(c) > 0:  # ...with det -1 (flip the weakest direction)
                c = u @ np.diag([1.0, 1.0, -1.0]) @ d @ vt
            C.append(c)
        # exact C_σ(j) = C_jᵀ (the estimate satisfies it up to rounding)
        C = torch.tensor(np.stack(C))
        for j, s in enumerate(self.sigma):
            if s < j:
                C[j] = C[s].transpose(0, 1)
        self.C = C
        self.CpT = torch.stack([self.WORLD.T if p < 0 else C[p].T for p in self.parents])

    def rotations(self, Q: torch.Tensor) -> torch.Tensor:
        """Mirrored ortho6D rotations ``[..., J, 6]``."""
        R = ortho6d_to_matrix(Q.double())
        Rm = self.CpT.to(Q.device) @ R @ self.C.to(Q.device)
        return matrix_to_ortho6d(Rm[..., self.sigma, :, :]).to(Q.dtype)

    def fk_error(self, Q: torch.Tensor, X: torch.Tensor) -> float:
        """Largest distance between the joints of mirrored poses (rotations mirrored, each joint
        keeping its own offset; the trajectory translation reflected) and the reflected joints of
        the originals, in the export's units."""
        R = ortho6d_to_matrix(Q.double())
        P = positions(R, X.double(), self.parents) @ self.WORLD.T
        Rm = ortho6d_to_matrix(self.rotations(Q).double())
        Xm = X.double().clone()
        roots = [j for j, p in enumerate(self.parents) if p < 0]
        for j in roots:
            Xm[..., j, :] = X.double()[..., j, :] @ self.WORLD.T
        # joints whose translation varies (the trajectory joint) get C_pᵀ x of their partner
        var = X.reshape(-1, X.shape[-2], 3).std(0).amax(-1) > 1e-4
        for j in range(len(self.parents)):
            if var[j] and self.parents[j] >= 0:
                s = self.sigma[j]
                Xm[..., s, :] = (self.CpT[j] @ X.double()[..., j, :, None])[..., 0]
        Pm = positions(Rm, Xm, self.parents)[..., self.sigma, :]
        return float((Pm - P).norm(dim=-1).max())


def slow_down(Q: torch.Tensor, speed: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
    """Windows ``[B, N, J, 6]`` resampled at ``speed`` (``[B]``, ≤ 1) from frame ``start`` (``[B]``,
    with ``start + (N−1)·speed ≤ N−1``): frame ``i`` is the source at time ``start + i·speed``, rotations
    blended linearly between the two source frames and re-orthonormalised."""
    B, N = Q.shape[:2]
    t = start[:, None] + torch.arange(N, dtype=torch.float64)[None, :] * speed[:, None]
    t = t.clamp(0, N - 1)
    i0 = t.floor().long().clamp(max=N - 1)
    i1 = (i0 + 1).clamp(max=N - 1)
    w = (t - i0.double()).to(Q.dtype)[:, :, None, None]
    b = torch.arange(B)[:, None]
    q = (1 - w) * Q[b, i0] + w * Q[b, i1]
    return matrix_to_ortho6d(ortho6d_to_matrix(q))


def hold(Q: torch.Tensor, cut: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
    """Windows ``[B, N, J, 6]`` frozen at frame ``cut`` (``[B]``): every frame after it (``after``
    true) or before it copies it."""
    B, N = Q.shape[:2]
    i = torch.arange(N)[None, :].expand(B, N)
    src = torch.where(after[:, None], torch.minimum(i, cut[:, None]), torch.maximum(i, cut[:, None]))
    return Q[torch.arange(B)[:, None], src]


class Augment:
    """The three levers with their probabilities; ``__call__`` augments a batch in place of a copy."""

    def __init__(self, mirror: Mirror | None, p_mirror: float, p_slow: float, p_hold: float,
                 min_speed: float = 0.5):
        self.mirror, self.p_mirror, self.p_slow, self.p_hold = mirror, p_mirror, p_slow, p_hold
        self.min_speed = min_speed

    def active(self) -> bool:
        return (self.mirror is not None and self.p_mirror > 0) or self.p_slow > 0 or self.p_hold > 0

    def __call__(self, rng: np.random.Generator, Q: torch.Tensor) -> torch.Tensor:
        B, N = Q.shape[:2]
        Q = Q.clone()
        if self.mirror is not None and self.p_mirror > 0:
            m = torch.from_numpy(rng.random(B) < self.p_mirror)
            if m.any():
                Q[m] = self.mirror.rotations(Q[m])
        if self.p_slow > 0:
            m = torch.from_numpy(rng.random(B) < self.p_slow)
            if m.any():
                k = int(m.sum())
                speed = torch.from_numpy(rng.uniform(self.min_speed, 1.0, k))
                start = torch.from_numpy(rng.random(k)) * (N - 1) * (1 - speed)
                Q[m] = slow_down(Q[m], speed, start)
        if self.p_hold > 0:
            m = torch.from_numpy(rng.random(B) < self.p_hold)
            if m.any():
                k = int(m.sum())
                cut = torch.from_numpy(rng.integers(N // 4, 3 * N // 4 + 1, k))
                after = torch.from_numpy(rng.random(k) < 0.5)
                Q[m] = hold(Q[m], cut, after)
        return Q


