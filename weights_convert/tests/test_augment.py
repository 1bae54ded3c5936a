"""The training augmentations (mib_ref/augment.py): exact invariances on a synthetic rig."""

import math

import numpy as np
import torch

from mib_ref.augment import Augment, Mirror, hold, partner_names, positions, slow_down
from mib_ref.data import matrix_to_ortho6d, ortho6d_to_matrix, quat_to_matrix

# A small humanoid: root, spine, and two arms whose right chain has its local axes turned 180°
# about +Y (offsets along −X where the left's are +X), as on rigs built by mirroring joints.
NAMES = ["Root", "Spine", "Shoulder_L", "Arm_L", "Hand_L", "Shoulder_R", "Arm_R", "Hand_R"]
PARENTS = [-1, 0, 1, 2, 3, 1, 5, 6]
OFFSETS = [[0, 0, 0], [0, 10, 0], [2, 8, 4], [6, 0, 0], [5, 0, 0], [2, 8, -4], [-6, 0, 0], [-5, 0, 0]]
FLIP = torch.tensor([[-1.0, 0, 0], [0, 1, 0], [0, 0, -1]], dtype=torch.float64)  # 180° about Y


def random_rotations(g, shape):
    q = torch.randn(*shape, 4, generator=g, dtype=torch.float64)
    q = q / q.norm(dim=-1, keepdim=True)
    return quat_to_matrix(q)


def rig_motion(frames=64, seed=0):
    """Rotations in which each side moves independently; the right chain's rest frame is FLIP."""
    g = torch.Generator().manual_seed(seed)
    R = random_rotations(g, (frames, len(NAMES)))
    R[:, 5] = R[:, 5] @ FLIP  # the right shoulder turns its chain's axes
    X = torch.tensor(OFFSETS, dtype=torch.float64).expand(frames, -1, -1).clone()
    X[:, 0] = torch.randn(frames, 3, generator=g, dtype=torch.float64) * 20
    return matrix_to_ortho6d(R).float(), X.float()


def test_partners_from_names():
    assert partner_names(NAMES) == [0, 1, 5, 6, 7, 2, 3, 4]
    assert partner_names(["Hips", "LeftUpLeg", "RightUpLeg", "Spine"]) == [0, 2, 1, 3]
    assert partner_names(["mixamorig:LeftHand", "mixamorig:RightHand"]) == [1, 0]


def test_mirror_is_an_involution_and_moves_joints_to_their_reflection():
    Q, X = rig_motion()
    m = Mirror(NAMES, PARENTS, OFFSETS, Q)
    assert torch.allclose(torch.linalg.det(m.C), -torch.ones(len(NAMES), dtype=torch.float64))
    twice = m.rotations(m.rotations(Q))
    assert float((twice - Q).abs().max()) < 1e-5
    # every joint of the mirrored pose sits at the reflection of its partner (bones of 4-10 units)
    assert m.fk_error(Q, X) < 1e-2
    # and the mirror is not the identity
    assert float((m.rotations(Q) - Q).abs().max()) > 0.1


def test_mirror_of_fk_positions_by_hand():
    Q, X = rig_motion(frames=8, seed=3)
    m = Mirror(NAMES, PARENTS, OFFSETS, Q)
    P = positions(ortho6d_to_matrix(Q.double()), X.double(), PARENTS)
    Xm = X.double().clone()
    Xm[:, 0, 2] *= -1
    Pm = positions(ortho6d_to_matrix(m.rotations(Q).double()), Xm, PARENTS)
    # the left hand of the mirror is the reflected right hand of the original
    want = P[:, 7] * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)
    assert torch.allclose(Pm[:, 4], want, atol=1e-2)


def test_slow_down_at_full_speed_is_the_identity_and_halves_motion():
    Q, _ = rig_motion(frames=20)
    Qb = Q[None].repeat(2, 1, 1, 1)
    same = slow_down(Qb, torch.tensor([1.0, 1.0], dtype=torch.float64), torch.zeros(2, dtype=torch.float64))
    assert float((same - Qb).abs().max()) < 1e-5
    half = slow_down(Qb, torch.tensor([0.5, 0.5], dtype=torch.float64), torch.zeros(2, dtype=torch.float64))
    # frame 2k of the slowed window is source frame k
    assert float((half[:, ::2] - Qb[:, :10]).abs().max()) < 1e-5


def test_hold_freezes_one_side():
    Q, _ = rig_motion(frames=10)
    Qb = Q[None].repeat(2, 1, 1, 1)
    h = hold(Qb, torch.tensor([4, 6]), torch.tensor([True, False]))
    assert torch.equal(h[0, :5], Qb[0, :5]) and all(torch.equal(h[0, f], Qb[0, 4]) for f in range(5, 10))
    assert torch.equal(h[1, 6:], Qb[1, 6:]) and all(torch.equal(h[1, f], Qb[1, 6]) for f in range(6))


def test_augment_changes_only_what_its_probabilities_allow():
    Q, _ = rig_motion(frames=16)
    Qb = Q[None].repeat(8, 1, 1, 1)
    m = Mirror(NAMES, PARENTS, OFFSETS, Q)
    rng = np.random.default_rng(0)
    assert torch.equal(Augment(m, 0.0, 0.0, 0.0)(rng, Qb), Qb)
    out = Augment(m, 1.0, 0.0, 0.0)(rng, Qb)
    assert torch.allclose(out, m.rotations(Qb))
    out = Augment(None, 0.0, 1.0, 0.0)(rng, Qb)
    r = ortho6d_to_matrix(out.double())
    eye = torch.eye(3, dtype=torch.float64)
    assert float((r.transpose(-1, -2) @ r - eye).abs().max()) < 1e-5
    assert not math.isnan(float(out.sum()))
