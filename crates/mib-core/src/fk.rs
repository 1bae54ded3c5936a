//! Forward kinematics: local joint poses to global (model-space) rotations and positions.

use crate::error::{Error, Result};
use crate::motion::Motion;
use crate::skeleton::Skeleton;
use glam::{DQuat, DVec3};

/// Global rotations and positions of every joint at every frame, frame-major like [`Motion`].
/// Built by [`forward_kinematics`] (or [`forward_kinematics_into`]), so both arrays always hold
/// `frames × joints` entries. The default holds no frame, a buffer for
/// [`forward_kinematics_into`] to fill.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GlobalPoses {
    joints: usize,
    rotations: Vec<DQuat>,
    positions: Vec<DVec3>,
}

impl GlobalPoses {
    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// Global rotations, frame-major.
    pub fn rotations(&self) -> &[DQuat] {
        &self.rotations
    }

    /// Global positions, frame-major.
    pub fn positions(&self) -> &[DVec3] {
        &self.positions
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.rotations.len() / self.joints.max(1)
    }

    /// Global positions of one frame.
    pub fn frame_positions(&self, f: usize) -> &[DVec3] {
        &self.positions[f * self.joints..(f + 1) * self.joints]
    }

    /// Global rotations of one frame.
    pub fn frame_rotations(&self, f: usize) -> &[DQuat] {
        &self.rotations[f * self.joints..(f + 1) * self.joints]
    }

    /// Turns every pose by `q` about the origin: the poses of the same motion in a world
    /// turned by `q` (for example a Z-up clip stood upright for drawing).
    pub fn turn(&mut self, q: DQuat) {
        self.positions.iter_mut().for_each(|p| *p = q * *p);
        self.rotations.iter_mut().for_each(|r| *r = q * *r);
    }
}

/// Local → global for one frame: `G_rot[j] = G_rot[p] · L_rot[j]`,
/// `G_pos[j] = G_pos[p] + G_rot[p] · L_pos[j]`, root global = root local. The hot loop of every
/// FK; [`try_forward_kinematics_frame`] checks its arguments first.
///
/// # Panics
/// If a slice is shorter than `parents`, or a parent is not an earlier joint (a [`Skeleton`]'s
/// parents always are).
pub fn forward_kinematics_frame(
    parents: &[Option<usize>],
    local_rot: &[DQuat],
    local_pos: &[DVec3],
    global_rot: &mut [DQuat],
    global_pos: &mut [DVec3],
) {
    for j in 0..parents.len() {
        match parents[j] {
            None => {
                global_rot[j] = local_rot[j];
                global_pos[j] = local_pos[j];
            }
            Some(p) => {
                global_rot[j] = global_rot[p] * local_rot[j];
                global_pos[j] = global_pos[p] + global_rot[p] * local_pos[j];
            }
        }
    }
}

/// [`forward_kinematics_frame`] after checking that every slice holds `parents.len()` joints
/// and that every parent is an earlier joint; an error instead of a panic.
pub fn try_forward_kinematics_frame(
    parents: &[Option<usize>],
    local_rot: &[DQuat],
    local_pos: &[DVec3],
    global_rot: &mut [DQuat],
    global_pos: &mut [DVec3],
) -> Result<()> {
    let n = parents.len();
    if [
        local_rot.len(),
        local_pos.len(),
        global_rot.len(),
        global_pos.len(),
    ] != [n; 4]
    {
        return Err(Error::Mismatch(format!(
            "forward kinematics of {n} joints on {} and {} local, {} and {} global values",
            local_rot.len(),
            local_pos.len(),
            global_rot.len(),
            global_pos.len()
        )));
    }
    if let Some(j) = (0..n).find(|&j| parents[j].is_some_and(|p| p >= j)) {
        return Err(Error::Mismatch(format!(
            "forward kinematics: joint {j}'s parent is not an earlier joint"
        )));
    }
    forward_kinematics_frame(parents, local_rot, local_pos, global_rot, global_pos);
    Ok(())
}

/// `joints` and every joint above them, in skeleton order (parents first): the joints whose
/// global poses [`forward_kinematics_frame_of`] must compute to know those of `joints`.
pub(crate) fn with_ancestors(
    parents: &[Option<usize>],
    joints: impl IntoIterator<Item = usize>,
) -> Vec<usize> {
    let mut needed = vec![false; parents.len()];
    for j in joints {
        let mut c = Some(j);
        while let Some(x) = c {
            if needed[x] {
                break;
            }
            needed[x] = true;
            c = parents[x];
        }
    }
    (0..parents.len()).filter(|&j| needed[j]).collect()
}

/// [`forward_kinematics_frame`] on `joints` only (ascending and closed under parents, as
/// [`with_ancestors`] gives them): their global poses are what the whole frame's would be, to
/// the bit; the other joints' entries are left as they are.
pub(crate) fn forward_kinematics_frame_of(
    parents: &[Option<usize>],
    joints: &[usize],
    local_rot: &[DQuat],
    local_pos: &[DVec3],
    global_rot: &mut [DQuat],
    global_pos: &mut [DVec3],
) {
    for &j in joints {
        match parents[j] {
            None => {
                global_rot[j] = local_rot[j];
                global_pos[j] = local_pos[j];
            }
            Some(p) => {
                global_rot[j] = global_rot[p] * local_rot[j];
                global_pos[j] = global_pos[p] + global_rot[p] * local_pos[j];
            }
        }
    }
}

/// The global poses of `joints` (as [`forward_kinematics_frame_of`] takes them) at `frames` of
/// `motion`, written into `poses` (resized to the motion when its size differs): to the bit what
/// [`forward_kinematics`] gives for them. The other entries are left as they are (identity
/// rotations at the origin where `poses` was resized). The motion's joints must be the
/// skeleton's.
pub(crate) fn forward_kinematics_into(
    skeleton: &Skeleton,
    motion: &Motion,
    joints: &[usize],
    frames: impl IntoIterator<Item = usize>,
    poses: &mut GlobalPoses,
) -> Result<()> {
    let j = skeleton.len();
    if motion.joints() != j || joints.iter().any(|&x| x >= j) {
        return Err(Error::Mismatch(format!(
            "forward kinematics: the motion has {} joints, the skeleton {j}",
            motion.joints()
        )));
    }
    let n = motion.frames() * j;
    if poses.joints != j || poses.rotations.len() != n || poses.positions.len() != n {
        *poses = GlobalPoses {
            joints: j,
            rotations: vec![DQuat::IDENTITY; n],
            positions: vec![DVec3::ZERO; n],
        };
    }
    for f in frames.into_iter().filter(|&f| f < motion.frames()) {
        let r = f * j..(f + 1) * j;
        forward_kinematics_frame_of(
            skeleton.parents(),
            joints,
            motion.frame_rotations(f),
            motion.frame_translations(f),
            &mut poses.rotations[r.clone()],
            &mut poses.positions[r],
        );
    }
    Ok(())
}

/// Global poses of every frame of `motion`; an error if the motion's joints are not the
/// skeleton's.
pub fn forward_kinematics(skeleton: &Skeleton, motion: &Motion) -> Result<GlobalPoses> {
    let j = skeleton.len();
    if motion.joints() != j {
        return Err(Error::Mismatch(format!(
            "forward kinematics: the motion has {} joints, the skeleton {j}",
            motion.joints()
        )));
    }
    let n = motion.frames() * j;
    let mut rotations = vec![DQuat::IDENTITY; n];
    let mut positions = vec![DVec3::ZERO; n];
    for f in 0..motion.frames() {
        let r = f * j..(f + 1) * j;
        forward_kinematics_frame(
            skeleton.parents(),
            motion.frame_rotations(f),
            motion.frame_translations(f),
            &mut rotations[r.clone()],
            &mut positions[r],
        );
    }
    Ok(GlobalPoses {
        joints: j,
        rotations,
        positions,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::Channel;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn the_checked_frame_fk_refuses_what_would_panic_and_agrees_otherwise() {
        let parents = [None, Some(0), Some(1)];
        let rot = [DQuat::from_rotation_z(0.4); 3];
        let pos = [DVec3::Y; 3];
        let (mut gr, mut gp) = ([DQuat::IDENTITY; 3], [DVec3::ZERO; 3]);
        let (mut wr, mut wp) = ([DQuat::IDENTITY; 3], [DVec3::ZERO; 3]);
        forward_kinematics_frame(&parents, &rot, &pos, &mut wr, &mut wp);
        try_forward_kinematics_frame(&parents, &rot, &pos, &mut gr, &mut gp).expect("valid");
        assert_eq!((gr, gp), (wr, wp));
        assert!(try_forward_kinematics_frame(&parents, &rot[..2], &pos, &mut gr, &mut gp).is_err());
        assert!(try_forward_kinematics_frame(&parents, &rot, &pos, &mut gr[..2], &mut gp).is_err());
        let late = [None, Some(2), Some(0)];
        assert!(try_forward_kinematics_frame(&late, &rot, &pos, &mut gr, &mut gp).is_err());
    }

    #[test]
    fn three_joint_chain_matches_hand_computation() {
        let rot = vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
        let s = Skeleton::new(
            vec!["root".into(), "a".into(), "b".into()],
            vec![None, Some(0), Some(1)],
            vec![
                DVec3::ZERO,
                DVec3::new(0.0, 2.0, 0.0),
                DVec3::new(3.0, 0.0, 0.0),
            ],
            vec![rot.clone(), rot.clone(), rot],
            vec![None, None, Some(DVec3::new(1.0, 0.0, 0.0))],
        )
        .expect("valid");
        // Root at (1,0,0) rotated +90° about Z; joint a rotated +90° about Y; b unrotated.
        let local_rot = vec![
            DQuat::from_rotation_z(FRAC_PI_2),
            DQuat::from_rotation_y(FRAC_PI_2),
            DQuat::IDENTITY,
        ];
        let local_pos = vec![DVec3::new(1.0, 0.0, 0.0), s.offsets()[1], s.offsets()[2]];
        let m = Motion::new(3, 1.0 / 30.0, local_rot, local_pos).expect("valid");
        let g = forward_kinematics(&s, &m).expect("matching joints");
        // a: root + Rz(90)·(0,2,0) = (1,0,0) + (-2,0,0) = (-1,0,0).
        assert!(g.positions[1].abs_diff_eq(DVec3::new(-1.0, 0.0, 0.0), 1e-12));
        // b: a + Rz(90)·Ry(90)·(3,0,0); Ry(90)·x = -z, Rz(90)·(-z) = -z → (-1,0,-3).
        assert!(
            g.positions[2].abs_diff_eq(DVec3::new(-1.0, 0.0, -3.0), 1e-12),
            "{}",
            g.positions[2]
        );
        let want = DQuat::from_rotation_z(FRAC_PI_2) * DQuat::from_rotation_y(FRAC_PI_2);
        assert!(g.rotations[2].abs_diff_eq(want, 1e-12));
    }

    #[test]
    fn the_poses_of_some_joints_are_the_whole_skeletons_to_the_bit() {
        // root → a → b, root → c: b's pose needs a and the root, not c.
        let parents = vec![None, Some(0), Some(1), Some(0)];
        let rot = vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
        let s = Skeleton::new(
            vec!["root".into(), "a".into(), "b".into(), "c".into()],
            parents.clone(),
            vec![
                DVec3::ZERO,
                DVec3::new(0.3, 2.0, 0.1),
                DVec3::new(3.0, 0.2, -0.7),
                DVec3::new(-1.0, 0.5, 0.0),
            ],
            vec![rot; 4],
            vec![None, None, Some(DVec3::new(1.0, 0.0, 0.0)), None],
        )
        .expect("valid");
        let frames = 3;
        let local_rot: Vec<DQuat> = (0..frames * 4)
            .map(|i| DQuat::from_euler(glam::EulerRot::ZXY, 0.1 * i as f64, 0.7, -0.3 * i as f64))
            .collect();
        let local_pos: Vec<DVec3> = (0..frames * 4)
            .map(|i| s.offsets()[i % 4] + DVec3::splat(0.01 * i as f64))
            .collect();
        let m = Motion::new(4, 1.0 / 30.0, local_rot, local_pos).expect("valid");
        let joints = with_ancestors(&parents, [2]);
        assert_eq!(joints, vec![0, 1, 2]);
        let all = forward_kinematics(&s, &m).expect("matching joints");
        let mut some = GlobalPoses {
            joints: 0,
            rotations: Vec::new(),
            positions: Vec::new(),
        };
        forward_kinematics_into(&s, &m, &joints, 0..frames, &mut some).expect("matching joints");
        for f in 0..frames {
            for &j in &joints {
                assert_eq!(some.frame_positions(f)[j], all.frame_positions(f)[j]);
                assert_eq!(some.frame_rotations(f)[j], all.frame_rotations(f)[j]);
            }
            assert_eq!(some.frame_positions(f)[3], DVec3::ZERO);
        }
    }
}
