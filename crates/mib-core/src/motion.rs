//! Motion: per frame and per joint, a local rotation (`DQuat`) and a local translation (`DVec3`),
//! plus the frame time. Which frames are kept and which generated is [`crate::KnownFrames`].
//!
//! mib-core stores motion in f64 (glam's `DQuat`/`DVec3`) so that loading and saving a BVH file
//! reproduces its channel values and metrics are computed in f64 as the LaFAN1 protocol does.

use crate::error::{Error, Result};
use glam::{DQuat, DVec3};
use std::ops::Range;

/// Local joint poses over time, frame-major: frame `f`, joint `j` at index `f * joints + j`.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    joints: usize,
    frame_time: f64,
    rotations: Vec<DQuat>,
    translations: Vec<DVec3>,
}

impl Motion {
    /// Builds a motion from frame-major arrays of `frames * joints` entries.
    pub fn new(
        joints: usize,
        frame_time: f64,
        rotations: Vec<DQuat>,
        translations: Vec<DVec3>,
    ) -> Result<Self> {
        if joints == 0
            || rotations.len() != translations.len()
            || !rotations.len().is_multiple_of(joints)
        {
            return Err(Error::Mismatch(format!(
                "motion arrays: {} rotations, {} translations, {joints} joints",
                rotations.len(),
                translations.len()
            )));
        }
        if !(frame_time.is_finite() && frame_time > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "frame time {frame_time} is not positive"
            )));
        }
        Ok(Motion {
            joints,
            frame_time,
            rotations,
            translations,
        })
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.rotations.len() / self.joints
    }

    /// Seconds per frame.
    pub fn frame_time(&self) -> f64 {
        self.frame_time
    }

    /// All local rotations, frame-major.
    pub fn rotations(&self) -> &[DQuat] {
        &self.rotations
    }

    /// All local translations, frame-major.
    pub fn translations(&self) -> &[DVec3] {
        &self.translations
    }

    /// Mutable local rotations, frame-major.
    pub fn rotations_mut(&mut self) -> &mut [DQuat] {
        &mut self.rotations
    }

    /// Mutable local translations, frame-major.
    pub fn translations_mut(&mut self) -> &mut [DVec3] {
        &mut self.translations
    }

    /// Local rotations of one frame.
    pub fn frame_rotations(&self, frame: usize) -> &[DQuat] {
        &self.rotations[frame * self.joints..(frame + 1) * self.joints]
    }

    /// Local translations of one frame.
    pub fn frame_translations(&self, frame: usize) -> &[DVec3] {
        &self.translations[frame * self.joints..(frame + 1) * self.joints]
    }

    /// Local rotation of one joint at one frame.
    pub fn rotation(&self, frame: usize, joint: usize) -> DQuat {
        self.rotations[frame * self.joints + joint]
    }

    /// Local translation of one joint at one frame.
    pub fn translation(&self, frame: usize, joint: usize) -> DVec3 {
        self.translations[frame * self.joints + joint]
    }

    /// Copies frame `src` of `other` into frame `dst` of `self`. Fails if the motions have
    /// different joint counts or either frame is out of range.
    pub fn copy_frame_from(&mut self, dst: usize, other: &Motion, src: usize) -> Result<()> {
        if other.joints != self.joints || dst >= self.frames() || src >= other.frames() {
            return Err(Error::Mismatch(format!(
                "copying frame {src} of a motion of {} frames and {} joints into frame {dst} of \
                 one of {} frames and {} joints",
                other.frames(),
                other.joints,
                self.frames(),
                self.joints
            )));
        }
        let j = self.joints;
        self.rotations[dst * j..(dst + 1) * j].copy_from_slice(other.frame_rotations(src));
        self.translations[dst * j..(dst + 1) * j].copy_from_slice(other.frame_translations(src));
        Ok(())
    }

    /// A copy of the frames in `range`.
    pub fn slice(&self, range: Range<usize>) -> Result<Motion> {
        if range.start >= range.end || range.end > self.frames() {
            return Err(Error::InvalidArgument(format!(
                "frame range {range:?} outside 0..{}",
                self.frames()
            )));
        }
        let r = range.start * self.joints..range.end * self.joints;
        Ok(Motion {
            joints: self.joints,
            frame_time: self.frame_time,
            rotations: self.rotations[r.clone()].to_vec(),
            translations: self.translations[r].to_vec(),
        })
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        self.rotations.iter().all(|q| q.is_finite())
            && self.translations.iter().all(|t| t.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_is_copied_only_between_motions_of_the_same_joints() {
        let motion = |joints: usize, frames: usize, x: f64| {
            let n = joints * frames;
            Motion::new(
                joints,
                1.0 / 30.0,
                vec![DQuat::IDENTITY; n],
                vec![DVec3::X * x; n],
            )
            .expect("a motion")
        };
        let mut a = motion(2, 3, 0.0);
        let b = motion(2, 2, 5.0);
        a.copy_frame_from(2, &b, 1)
            .expect("same joints, frames in range");
        assert_eq!(a.frame_translations(2), &[DVec3::X * 5.0; 2]);
        assert_eq!(a.frame_translations(1), &[DVec3::ZERO; 2]);
        assert!(a.copy_frame_from(3, &b, 0).is_err(), "no frame 3");
        assert!(
            a.copy_frame_from(0, &b, 2).is_err(),
            "no frame 2 in the source"
        );
        assert!(
            a.copy_frame_from(0, &motion(3, 2, 1.0), 0).is_err(),
            "3 joints into 2"
        );
    }
}
