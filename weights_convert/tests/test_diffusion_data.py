"""Samplers (exactness with an oracle denoiser, write-back, DDIM timesteps), schedule, rotation maths,
interpolation and gap masks."""

import math

import numpy as np
import torch

from mib_ref.data import (centred_mask, hermite_rotations, interpolate, matrix_to_ortho6d, matrix_to_quat, neighbours,
                          ortho6d_to_matrix, quat_to_matrix, random_masks, rotation_base, slerp, unet_terms)
from mib_ref.diffusion import Schedule, ddim_sample, ddim_timesteps, ddpm_sample, q_sample


def test_schedule_f64():
    s = Schedule()
    assert s.betas.dtype == torch.float64 and s.betas[0] == 1e-4 and abs(float(s.betas[-1]) - 0.02) < 1e-15
    assert torch.allclose(s.alpha_bar, torch.cumprod(1 - s.betas, 0))


def test_ddim_timesteps():
    assert ddim_timesteps(20, 5) == [16, 12, 8, 4, 0]
    assert ddim_timesteps(1000, 50)[:2] == [980, 960] and ddim_timesteps(1000, 50)[-1] == 0
    assert ddim_timesteps(10, 10) == list(range(9, -1, -1))


def _oracle(sched, x0):
    """ε̂ that is exact for any x_t on the forward path of x0: ε = (x − √ᾱ x0)/√(1−ᾱ)."""
    def fn(x, t):
        ab = float(sched.alpha_bar[int(t[0])])
        return (x - math.sqrt(ab) * x0) / math.sqrt(1 - ab)
    return fn


def test_samplers_recover_x0_with_oracle():
    sched = Schedule(steps=50)
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(2, 12, 20, generator=g, dtype=torch.float64)
    known = centred_mask(20, 8)
    z = torch.randn(x0.shape, generator=g, dtype=torch.float64)
    out = ddim_sample(_oracle(sched, x0), sched, x0, known, z, 7)
    assert (out - x0).abs().max() < 1e-9
    # DDPM with zero noise follows the posterior mean and lands on x0 at t = 0
    zs = torch.zeros((sched.steps - 1,) + x0.shape, dtype=torch.float64)
    out = ddpm_sample(_oracle(sched, x0), sched, x0, known, z, zs)
    assert (out - x0).abs().max() < 1e-9


def test_x0_prediction_with_oracle():
    sched = Schedule(steps=40)
    g = torch.Generator().manual_seed(4)
    x0 = torch.randn(2, 12, 20, generator=g, dtype=torch.float64)
    known = centred_mask(20, 8)
    z = torch.randn(x0.shape, generator=g, dtype=torch.float64)
    oracle = lambda x, t: x0  # noqa: E731 — a perfect x̂_0
    assert (ddim_sample(oracle, sched, x0, known, z, 6, prediction="x0") - x0).abs().max() < 1e-9
    zs = torch.zeros((sched.steps - 1,) + x0.shape, dtype=torch.float64)
    assert (ddpm_sample(oracle, sched, x0, known, z, zs, prediction="x0") - x0).abs().max() < 1e-9
    # and it is the epsilon sampler after ε̂ = (x − √ᾱ x̂_0)/√(1−ᾱ)
    a = ddim_sample(lambda x, t: 0.5 * x, sched, x0, known, z, 5, prediction="x0")
    b = ddim_sample(lambda x, t: (x - math.sqrt(float(sched.alpha_bar[int(t[0])])) * 0.5 * x)
                    / math.sqrt(1 - float(sched.alpha_bar[int(t[0])])), sched, x0, known, z, 5)
    assert torch.allclose(a, b, atol=1e-12)


def test_known_frames_written_back_and_noise_order():
    sched = Schedule(steps=6)
    g = torch.Generator().manual_seed(1)
    x0 = torch.randn(1, 4, 10, generator=g)
    known = centred_mask(10, 4)
    z = torch.randn(x0.shape, generator=g)
    zs = torch.randn((5,) + x0.shape, generator=g)
    seen = []

    def fn(x, t):
        seen.append((int(t[0]), x.clone()))
        return torch.zeros_like(x)

    trace = []
    out = ddpm_sample(fn, sched, x0, known, z, zs, trace=trace)
    assert [t for t, _ in seen] == [5, 4, 3, 2, 1, 0]
    assert torch.equal(seen[0][1][..., known], x0[..., known])
    assert torch.equal(seen[0][1][..., ~known], z[..., ~known])
    assert all(torch.equal(x[..., known], x0[..., known]) for x in trace)
    # with ε̂ = 0 the first step is x/√α_t + √β̃_t z_steps[0] on generated frames
    t = 5
    var = float(sched.betas[t] * (1 - sched.alpha_bar[t - 1]) / (1 - sched.alpha_bar[t]))
    want = z / math.sqrt(float(sched.alphas[t])) + math.sqrt(var) * zs[0]
    assert torch.allclose(trace[0][..., ~known], want[..., ~known], atol=1e-6)
    assert torch.equal(out[..., known], x0[..., known])


def test_q_sample_only_generated_frames():
    s = Schedule()
    x0 = torch.randn(3, 6, 10)
    known = torch.stack([centred_mask(10, k) for k in (2, 3, 4)])
    n = torch.randn_like(x0)
    xt = q_sample(s, x0, torch.tensor([0, 500, 999]), n, known)
    assert torch.equal(xt[known[:, None, :].expand_as(xt)], x0[known[:, None, :].expand_as(x0)])
    ab = float(s.alpha_bar[500])
    assert torch.allclose(xt[1][:, ~known[1]], (math.sqrt(ab) * x0[1] + math.sqrt(1 - ab) * n[1])[:, ~known[1]])


def _random_quats(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.nn.functional.normalize(torch.randn(n, 4, generator=g, dtype=torch.float64), dim=-1)


def test_rotation_round_trips():
    q = _random_quats(500)
    r = quat_to_matrix(q)
    assert torch.allclose(r @ r.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(500, 3, 3), atol=1e-12)
    q2 = matrix_to_quat(r)
    assert torch.minimum((q2 - q).abs().amax(-1), (q2 + q).abs().amax(-1)).max() < 1e-12
    six = matrix_to_ortho6d(r)
    assert torch.allclose(six[:, :3], r[:, :, 0]) and torch.allclose(six[:, 3:], r[:, :, 1])
    assert torch.allclose(ortho6d_to_matrix(six), r, atol=1e-12)


def test_slerp_shortest_arc_and_halfway():
    q0 = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64)
    a = math.radians(100)
    q1 = torch.tensor([[0.0, math.sin(a / 2), 0.0, math.cos(a / 2)]], dtype=torch.float64)
    h = slerp(q0, -q1, torch.tensor([[0.5]], dtype=torch.float64))  # sign of q1 must not matter
    want = torch.tensor([[0.0, math.sin(a / 4), 0.0, math.cos(a / 4)]], dtype=torch.float64)
    assert torch.minimum((h - want).abs().max(), (h + want).abs().max()) < 1e-12


def test_neighbours_and_interpolation_weights():
    known = torch.tensor([[1, 0, 0, 0, 1, 1, 0, 1, 0, 0]], dtype=torch.bool)
    prev, nxt, w = neighbours(known)
    assert prev.tolist() == [[0, 0, 0, 0, 4, 5, 5, 7, 7, 7]]
    assert nxt.tolist() == [[0, 4, 4, 4, 4, 5, 7, 7, 7, 7]]
    assert torch.allclose(w, torch.tensor([[0, .25, .5, .75, 0, 0, .5, 0, 0, 0]], dtype=torch.float64))
    g = torch.Generator().manual_seed(3)
    Q = matrix_to_ortho6d(quat_to_matrix(_random_quats(10 * 4, 3))).float().reshape(1, 10, 4, 6)
    X = torch.randn(1, 10, 4, 3, generator=g)
    Qi, Xi = interpolate(Q, X, known)
    assert torch.equal(Qi[known], Q[known]) and torch.equal(Xi[known], X[known])
    assert torch.allclose(Xi[0, 2], (X[0, 0] + X[0, 4]) / 2)
    assert torch.allclose(Xi[0, 8], X[0, 7])  # after the last known frame: hold it
    x0, pre, post, qi = unet_terms("angles", True, Q, X, known)
    assert pre is None and post.shape == (1, 4 * 6 + 1, 10) and torch.equal(x0[..., known[0]], torch.zeros(1, 24, 4))
    assert torch.equal(post[:, -1], known.float())


def test_random_masks():
    m = random_masks(np.random.default_rng(0), 2000, 50, 30)
    assert m[:, 0].all() and m[:, -1].all()
    gen = (~m).sum(1)
    assert gen.min() >= 1 and gen.max() <= 30 + 30
    # each gap length is drawn uniformly: short gaps keep their share
    runs = []
    for row in (~m).int().tolist():
        s = "".join(map(str, row))
        runs += [len(r) for r in s.split("0") if r]
    hist = np.bincount(runs, minlength=31)
    assert hist[1] > 0.5 * hist[15] and hist[30] > 0


def _axis_angle_quats(axis: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    axis = axis / axis.norm()
    return torch.cat([axis * torch.sin(angles / 2)[:, None], torch.cos(angles / 2)[:, None]], -1)


def test_hermite_base_is_exact_on_a_steady_turn_and_keeps_known_frames():
    # one joint turning at a constant rate about a fixed axis, over 12 frames: every tangent is the
    # secant, so the Hermite base is the motion itself (and SLERP's)
    n = 12
    q = _axis_angle_quats(torch.tensor([0.3, -0.5, 0.8], dtype=torch.float64), 0.11 * torch.arange(n) - 0.4)
    Q = matrix_to_ortho6d(quat_to_matrix(q)).reshape(1, n, 1, 6)
    known = torch.ones(1, n, dtype=torch.bool)
    known[0, 3:9] = False
    H = hermite_rotations(Q, known)
    assert (H - Q).abs().max() < 1e-6
    assert torch.equal(rotation_base("slerp", Q, known), interpolate(Q, torch.zeros(1, n, 1, 3), known)[0])


def test_hermite_base_carries_the_keys_velocity_and_falls_back_to_slerp():
    # an accelerating turn: rate 0.02·f rad/frame; Hermite meets the keys' one-sided velocity, SLERP does not
    n = 16
    f = torch.arange(n, dtype=torch.float64)
    q = _axis_angle_quats(torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), 0.01 * f * f)
    Q = matrix_to_ortho6d(quat_to_matrix(q)).reshape(1, n, 1, 6)
    known = torch.ones(1, n, dtype=torch.bool)
    known[0, 5:11] = False  # keys 4 and 11, 6 missing frames (λ = 1)
    angle = lambda Q6: 2 * torch.atan2(matrix_to_quat(ortho6d_to_matrix(Q6))[0, :, 0, 1],
                                       matrix_to_quat(ortho6d_to_matrix(Q6))[0, :, 0, 3])
    h, s = angle(hermite_rotations(Q, known)), angle(interpolate(Q, torch.zeros(1, n, 1, 3), known)[0])
    truth = 0.01 * f * f
    # on a quadratic angle the cubic through the keys with one-sided tangents is close; SLERP is not
    assert (h - truth)[5:11].abs().max() < 0.25 * (s - truth)[5:11].abs().max()
    # the first generated step continues the key's incoming step
    assert abs((h[5] - h[4]) - (truth[4] - truth[3])) < abs((s[5] - s[4]) - (truth[4] - truth[3]))
    # known frames are the inputs; with no known frame outside either key it is SLERP
    assert torch.equal(hermite_rotations(Q, known)[known], Q[known])
    alone = torch.zeros(1, n, dtype=torch.bool)
    alone[0, 4], alone[0, 11] = True, True
    Hs = hermite_rotations(Q, alone)
    assert (Hs - interpolate(Q, torch.zeros(1, n, 1, 3), alone)[0]).abs().max() < 1e-9


def test_hermite2_squares_the_blend_beyond_the_reach():
    # an accelerating turn with a 10-frame gap (λ = 1 either way) and a 30-frame gap: there the squared
    # blend, (15/30)² = 1/4, is the plain blend with half the reach, 7.5/30 = 1/4, exactly
    n = 50
    f = torch.arange(n, dtype=torch.float64)
    q = _axis_angle_quats(torch.tensor([0.2, 1.0, -0.1], dtype=torch.float64), 0.002 * f * f)
    Q = matrix_to_ortho6d(quat_to_matrix(q)).reshape(1, n, 1, 6)
    short = torch.ones(1, n, dtype=torch.bool)
    short[0, 20:30] = False
    assert torch.equal(rotation_base("hermite2", Q, short), rotation_base("hermite", Q, short))
    long = torch.ones(1, n, dtype=torch.bool)
    long[0, 10:40] = False
    assert torch.equal(rotation_base("hermite2", Q, long), hermite_rotations(Q, long, reach=7.5))
    assert not torch.equal(rotation_base("hermite2", Q, long), rotation_base("hermite", Q, long))
