"""Linear DDPM schedule (f64), forward noising of generated frames, and the DDPM and DDIM samplers.

Implements FORMATS.md "Sampling" exactly; the Rust samplers in mib-model are checked against the
tensors these functions produce. Papers: Ho et al. 2020, "Denoising Diffusion Probabilistic Models"
(DDPM, posterior variance β̃); Song et al. 2021, "Denoising Diffusion Implicit Models" (DDIM, η=0).
Coefficients are computed in f64 and applied to f32 tensors as Python floats.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Callable

import torch

ModelFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass
class Schedule:
    """``betas = linspace(beta_start, beta_end, steps)`` in f64 and the quantities derived from it."""

    steps: int = 1000
    beta_start: float = 1e-4
    beta_end: float = 0.02
    kind: str = "linear"

    def __post_init__(self):
        if self.kind != "linear":
            raise ValueError(f"unknown schedule kind {self.kind!r}")
        self.betas = torch.linspace(self.beta_start, self.beta_end, self.steps, dtype=torch.float64)
        self.alphas = 1.0 - self.betas
        self.alpha_bar = torch.cumprod(self.alphas, dim=0)

    def to_json(self) -> dict:
        return {"kind": self.kind, "steps": self.steps, "beta_start": self.beta_start, "beta_end": self.beta_end}

    @staticmethod
    def from_json(d: dict) -> "Schedule":
        return Schedule(steps=int(d["steps"]), beta_start=float(d["beta_start"]),
                        beta_end=float(d["beta_end"]), kind=d.get("kind", "linear"))


def _known3(known: torch.Tensor) -> torch.Tensor:
    """Known-frame mask ``[N]`` or ``[B, N]`` as a bool tensor broadcastable to ``[B, C, N]``."""
    k = known.to(torch.bool)
    return k[None, None, :] if k.dim() == 1 else k[:, None, :]


def write_back(x: torch.Tensor, x0: torch.Tensor, known: torch.Tensor) -> torch.Tensor:
    """Known frames take the clean ``x0`` exactly; generated frames keep ``x``."""
    return torch.where(_known3(known), x0, x)


def q_sample(sched: Schedule, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor,
             known: torch.Tensor) -> torch.Tensor:
    """Noise generated frames to step ``t`` (``[B]`` int64); known frames stay clean."""
    ab = sched.alpha_bar.to(x0.device)[t].to(x0.dtype)[:, None, None]
    xt = ab.sqrt() * x0 + (1.0 - ab).sqrt() * noise
    return write_back(xt, x0, known)


def to_epsilon(out: torch.Tensor, x: torch.Tensor, ab: float, prediction: str) -> torch.Tensor:
    """The network output as ε̂: itself for ``"epsilon"``; for ``"x0"`` (output = x̂_0),
    ``ε̂ = (x − √ᾱ_t x̂_0) / √(1 − ᾱ_t)``."""
    if prediction == "epsilon":
        return out
    if prediction == "x0":
        return (x - math.sqrt(ab) * out) / math.sqrt(1.0 - ab)
    raise ValueError(f"unknown prediction {prediction!r}")


def ddpm_sample(model: ModelFn, sched: Schedule, x0: torch.Tensor, known: torch.Tensor,
                z_init: torch.Tensor, z_steps: torch.Tensor | None = None,
                generator: torch.Generator | None = None, trace: list | None = None,
                prediction: str = "epsilon") -> torch.Tensor:
    """Ancestral DDPM over all ``steps``. ``z_steps[k]`` is the noise of the k-th step with t > 0
    (``[steps-1, B, C, N]``); when None, noise is drawn from ``generator``. ``trace`` collects the
    state after every step (after write-back)."""
    x = write_back(z_init, x0, known)
    k = 0
    for t in range(sched.steps - 1, -1, -1):
        beta = float(sched.betas[t])
        ab = float(sched.alpha_bar[t])
        alpha = float(sched.alphas[t])
        tt = torch.full((x.shape[0],), float(t), dtype=torch.float32, device=x.device)
        eps = to_epsilon(model(x, tt), x, ab, prediction)
        mean = (x - (beta / math.sqrt(1.0 - ab)) * eps) / math.sqrt(alpha)
        if t > 0:
            ab_prev = float(sched.alpha_bar[t - 1])
            var = beta * (1.0 - ab_prev) / (1.0 - ab)
            if z_steps is not None:
                z = z_steps[k]
            else:
                z = torch.randn(x.shape, generator=generator, dtype=x.dtype).to(x.device)
            k += 1
            x = mean + math.sqrt(var) * z
        else:
            x = mean
        x = write_back(x, x0, known)
        if trace is not None:
            trace.append(x)
    return x


def ddim_timesteps(steps: int, n: int) -> list[int]:
    """``t_i = floor(i * steps / n)`` for ``i = n-1 … 0`` (the order the loop runs)."""
    return [(i * steps) // n for i in range(n - 1, -1, -1)]


def ddim_sample(model: ModelFn, sched: Schedule, x0: torch.Tensor, known: torch.Tensor,
                z_init: torch.Tensor, n_steps: int, trace: list | None = None,
                prediction: str = "epsilon") -> torch.Tensor:
    """Deterministic DDIM (η = 0) with ``n_steps`` steps."""
    ts = ddim_timesteps(sched.steps, n_steps)
    x = write_back(z_init, x0, known)
    for j, t in enumerate(ts):
        ab = float(sched.alpha_bar[t])
        ab_prev = float(sched.alpha_bar[ts[j + 1]]) if j + 1 < len(ts) else 1.0
        tt = torch.full((x.shape[0],), float(t), dtype=torch.float32, device=x.device)
        eps = to_epsilon(model(x, tt), x, ab, prediction)
        x0_hat = (x - math.sqrt(1.0 - ab) * eps) / math.sqrt(ab)
        x = math.sqrt(ab_prev) * x0_hat + math.sqrt(1.0 - ab_prev) * eps
        x = write_back(x, x0, known)
        if trace is not None:
            trace.append(x)
    return x


def generate(model: ModelFn, sched: Schedule, x0: torch.Tensor, known: torch.Tensor, z_init: torch.Tensor,
             n_steps: int, prediction: str = "epsilon", objective: str = "diffusion") -> torch.Tensor:
    """The generated ``x_0``: DDIM with ``n_steps`` steps, or for a ``regress`` network one pass at
    ``x_t = 0``, ``t = 0`` (the input it was trained on)."""
    if objective == "regress":
        x = write_back(torch.zeros_like(x0), x0, known)
        t = torch.zeros((x.shape[0],), dtype=torch.float32, device=x.device)
        return write_back(model(x, t), x0, known)
    return ddim_sample(model, sched, x0, known, z_init, n_steps, prediction=prediction)
