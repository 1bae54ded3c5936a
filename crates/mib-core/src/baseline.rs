//! Baselines for arbitrary masks of known frames: interpolation (translation LERP and
//! shortest-arc rotation SLERP between the nearest known frames, weights `k/(g+1)`) and
//! zero-velocity (the last known frame repeated). Generated frames before the first or after the
//! last known frame hold the nearest known frame.

use crate::error::{Error, Result};
use crate::known::KnownFrames;
use crate::motion::Motion;

fn check(motion: &Motion, known: &KnownFrames) -> Result<()> {
    if known.len() != motion.frames() {
        return Err(Error::Mismatch(format!(
            "mask covers {} frames, motion has {}",
            known.len(),
            motion.frames()
        )));
    }
    if known.generated_count() == known.len() {
        return Err(Error::InvalidArgument("no known frame to fill from".into()));
    }
    Ok(())
}

/// Nearest known frame at or before / at or after each frame.
fn neighbours(known: &KnownFrames) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    let n = known.len();
    let mut before = vec![None; n];
    let mut after = vec![None; n];
    let mut last = None;
    for f in 0..n {
        if known.is_known(f) {
            last = Some(f);
        }
        before[f] = last;
    }
    last = None;
    for f in (0..n).rev() {
        if known.is_known(f) {
            last = Some(f);
        }
        after[f] = last;
    }
    (before, after)
}

/// Interpolation baseline: generated frames between two known frames `a < f < b` get
/// `lerp(T_a, T_b, w)` and `slerp(R_a, R_b, w)` with `w = (f − a)/(b − a)`.
pub fn interpolate(motion: &Motion, known: &KnownFrames) -> Result<Motion> {
    check(motion, known)?;
    let (before, after) = neighbours(known);
    let mut out = motion.clone();
    let j = motion.joints();
    for f in 0..motion.frames() {
        if known.is_known(f) {
            continue;
        }
        match (before[f], after[f]) {
            (Some(a), Some(b)) => {
                let w = (f - a) as f64 / (b - a) as f64;
                for k in 0..j {
                    let r = motion.rotation(a, k).slerp(motion.rotation(b, k), w);
                    let t = motion.translation(a, k).lerp(motion.translation(b, k), w);
                    out.rotations_mut()[f * j + k] = r;
                    out.translations_mut()[f * j + k] = t;
                }
            }
            (Some(a), None) | (None, Some(a)) => out.copy_frame_from(f, motion, a),
            (None, None) => unreachable!("check() guarantees a known frame"),
        }
    }
    Ok(out)
}

/// Zero-velocity baseline: each generated frame repeats the last known frame before it (the
/// first known frame after it when there is none before).
pub fn zero_velocity(motion: &Motion, known: &KnownFrames) -> Result<Motion> {
    check(motion, known)?;
    let (before, after) = neighbours(known);
    let mut out = motion.clone();
    for f in 0..motion.frames() {
        if !known.is_known(f) {
            let src = before[f].or(after[f]).unwrap_or(f);
            out.copy_frame_from(f, motion, src);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DQuat, DVec3};

    fn ramp(frames: usize) -> Motion {
        let rot = (0..frames)
            .map(|f| DQuat::from_rotation_y(0.1 * f as f64))
            .collect();
        let pos = (0..frames)
            .map(|f| DVec3::new(f as f64, 0.0, 0.0))
            .collect();
        Motion::new(1, 1.0 / 30.0, rot, pos).expect("valid")
    }

    #[test]
    fn interpolation_recovers_linear_motion_for_any_gap_position() {
        let m = ramp(12);
        let masks = [
            KnownFrames::from_gaps(12, &[3..8]).expect("middle"),
            KnownFrames::from_gaps(12, &[5..6]).expect("one frame"),
            KnownFrames::from_gaps(12, &[1..3, 6..11]).expect("two gaps"),
        ];
        for k in &masks {
            let out = interpolate(&m, k).expect("fills");
            for f in 0..12 {
                assert!(
                    out.translation(f, 0)
                        .abs_diff_eq(m.translation(f, 0), 1e-12),
                    "{f}"
                );
                assert!(
                    out.rotation(f, 0).dot(m.rotation(f, 0)).abs() > 1.0 - 1e-12,
                    "{f}"
                );
            }
        }
        // Gaps at the start and end hold the nearest known frame.
        let k = KnownFrames::from_gaps(12, &[0..3, 9..12]).expect("edges");
        let out = interpolate(&m, &k).expect("fills");
        assert_eq!(out.translation(0, 0), m.translation(3, 0));
        assert_eq!(out.translation(11, 0), m.translation(8, 0));
        // Known frames are untouched, bit for bit.
        assert_eq!(out.translation(5, 0), m.translation(5, 0));
    }

    #[test]
    fn slerp_takes_the_short_way() {
        let a = DQuat::from_rotation_y(0.0);
        let b = -DQuat::from_rotation_y(0.4);
        let m =
            Motion::new(1, 0.1, vec![a, DQuat::IDENTITY, b], vec![DVec3::ZERO; 3]).expect("valid");
        let k = KnownFrames::from_gaps(3, &[1..2]).expect("valid");
        let out = interpolate(&m, &k).expect("fills");
        assert!(out.rotation(1, 0).dot(DQuat::from_rotation_y(0.2)).abs() > 1.0 - 1e-12);
    }

    #[test]
    fn zero_velocity_repeats_last_known() {
        let m = ramp(6);
        let k = KnownFrames::from_gaps(6, &[2..5]).expect("valid");
        let out = zero_velocity(&m, &k).expect("fills");
        for f in 2..5 {
            assert_eq!(out.translation(f, 0), m.translation(1, 0));
        }
        let k = KnownFrames::from_gaps(6, &[0..2]).expect("valid");
        assert_eq!(
            zero_velocity(&m, &k).expect("fills").translation(0, 0),
            m.translation(2, 0)
        );
        assert!(interpolate(&m, &KnownFrames::from_gaps(6, &[0..6]).expect("valid")).is_err());
    }
}
