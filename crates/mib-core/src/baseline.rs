//! Baselines for arbitrary masks of known frames: interpolation (translation LERP and
//! shortest-arc rotation SLERP between the nearest known frames, weights `k/(g+1)`), the
//! velocity-aware Hermite base (rotations that carry the keys' angular velocity on), and
//! zero-velocity (the last known frame repeated). Generated frames before the first or after the
//! last known frame hold the nearest known frame.

use glam::{DQuat, DVec3};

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
            (Some(a), None) | (None, Some(a)) => out.copy_frame_from(f, motion, a)?,
            (None, None) => unreachable!("check() guarantees a known frame"),
        }
    }
    Ok(out)
}

/// How far [`hermite`] carries the keys' velocity on, in seconds: a gap of `g` missing frames
/// blends each key's tangent `min(1, reach / g)` of the way from the secant to the key's own
/// velocity, with `reach` this many seconds in frames (15 at 30 fps).
pub const HERMITE_REACH_SECONDS: f64 = 0.5;

/// How the share of the keys' velocity that [`hermite_with`] carries on, `λ`, falls with a gap of
/// `g` missing frames, for a reach of `r` frames ([`HERMITE_REACH_SECONDS`] in frames).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum HermiteFalloff {
    /// `λ = min(1, r/g)`: the base of models trained with `--base hermite` ([`hermite`]).
    #[default]
    Linear,
    /// `λ = min(1, r/g)²`: the base of models trained with `--base hermite2`. The same up to the
    /// reach, a quarter of the keys' velocity at twice the reach and a ninth at three times.
    Squared,
}

impl HermiteFalloff {
    /// `λ` for a gap of `gap` missing frames and a reach of `reach` frames.
    fn share(self, reach: f64, gap: f64) -> f64 {
        let linear = (reach / gap.max(1.0)).min(1.0);
        match self {
            HermiteFalloff::Linear => linear,
            HermiteFalloff::Squared => linear * linear,
        }
    }
}

/// Rotation vector (axis × angle, angle in `[0, π]`) of a unit quaternion.
fn log(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s > 1e-12 {
        v / s * (2.0 * s.atan2(q.w))
    } else {
        2.0 * v
    }
}

/// Unit quaternion of a rotation vector.
fn exp(r: DVec3) -> DQuat {
    let a = r.length();
    let k = if a > 1e-12 { (0.5 * a).sin() / a } else { 0.5 };
    DQuat::from_xyzw(r.x * k, r.y * k, r.z * k, (0.5 * a).cos())
}

/// The velocity-aware base: translations as [`interpolate`], rotations a cubic Hermite between the
/// keys in the tangent space at the left key. In a gap between known frames `a < f < b` with
/// `g = b − a − 1` missing frames and `w = (f − a)/(b − a)`, joint rotations are
/// `R_a · exp(h10(w)·(b−a)·m_a + h01(w)·L + h11(w)·(b−a)·m_b)` with `L = log(R_a⁻¹ R_b)`, the
/// cubic Hermite basis `h`, and tangents `m = s + λ (v − s)`: `s = L/(b − a)` the secant, `v` the
/// key's per-frame velocity from the known frame outside it (`log(R_{a−1}⁻¹ R_a)` and
/// `log(R_a⁻¹ R_{b+1}) − L`, in `R_a`'s frame), `λ = min(1, reach/g)` with `reach`
/// [`HERMITE_REACH_SECONDS`] in frames. Where the frame outside a key is not known, that tangent
/// is the secant; with both tangents the secant, this is SLERP. A steady turn is reproduced
/// exactly, and a short gap starts and ends at the keys' angular velocity. The same rule as
/// `weights_convert`'s `hermite_rotations`, the residual base of models trained with
/// `--base hermite`; [`hermite_with`] takes the other falloffs of `λ`.
pub fn hermite(motion: &Motion, known: &KnownFrames) -> Result<Motion> {
    hermite_with(motion, known, HermiteFalloff::Linear)
}

/// [`hermite`] with `λ` falling with the gap as `falloff` says.
pub fn hermite_with(
    motion: &Motion,
    known: &KnownFrames,
    falloff: HermiteFalloff,
) -> Result<Motion> {
    let mut out = interpolate(motion, known)?;
    let (before, after) = neighbours(known);
    let j = motion.joints();
    let n = motion.frames();
    let reach = HERMITE_REACH_SECONDS / motion.frame_time();
    let known_at = |f: Option<usize>| f.filter(|&f| f < n && known.is_known(f));
    for f in 0..n {
        let (Some(a), Some(b)) = (before[f], after[f]) else {
            continue;
        };
        if a == b {
            continue;
        }
        let span = (b - a) as f64;
        let lambda = falloff.share(reach, span - 1.0);
        let w = (f - a) as f64 / span;
        let (h10, h01, h11) = (
            w * (1.0 - w) * (1.0 - w),
            w * w * (3.0 - 2.0 * w),
            w * w * (w - 1.0),
        );
        let outside_a = known_at(a.checked_sub(1));
        let outside_b = known_at(Some(b + 1));
        for k in 0..j {
            let ra = motion.rotation(a, k);
            let inv = ra.conjugate();
            let l = log(inv * motion.rotation(b, k));
            let secant = l / span;
            let tangent = |v: Option<DVec3>| match v {
                Some(v) => secant + lambda * (v - secant),
                None => secant,
            };
            let m_a = tangent(outside_a.map(|p| -log(inv * motion.rotation(p, k))));
            let m_b = tangent(outside_b.map(|p| log(inv * motion.rotation(p, k)) - l));
            let r = h10 * span * m_a + h01 * l + h11 * span * m_b;
            out.rotations_mut()[f * j + k] = (ra * exp(r)).normalize();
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
            out.copy_frame_from(f, motion, src)?;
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

    /// One joint turning by `angle(f)` about a fixed tilted axis, with a sign flip on odd frames
    /// (the same rotations).
    fn turning(frames: usize, angle: impl Fn(f64) -> f64) -> Motion {
        let axis = DVec3::new(0.3, -0.5, 0.8).normalize();
        let rot = (0..frames)
            .map(|f| {
                let q = DQuat::from_axis_angle(axis, angle(f as f64));
                if f % 2 == 1 { -q } else { q }
            })
            .collect();
        Motion::new(1, 1.0 / 30.0, rot, vec![DVec3::ZERO; frames]).expect("valid")
    }

    fn angle_between(a: DQuat, b: DQuat) -> f64 {
        2.0 * a.dot(b).abs().min(1.0).acos()
    }

    #[test]
    fn hermite_reproduces_a_steady_turn_and_keeps_known_frames() {
        let m = turning(14, |f| 0.11 * f - 0.4);
        for gaps in [&[3..9][..], &[1..2, 4..12], &[0..3, 6..9]] {
            let k = KnownFrames::from_gaps(14, gaps).expect("valid");
            let out = hermite(&m, &k).expect("fills");
            for f in 0..14 {
                if k.is_known(f) {
                    assert_eq!(out.rotation(f, 0), m.rotation(f, 0));
                } else if f >= 3 || gaps[0].start > 0 {
                    assert!(
                        angle_between(out.rotation(f, 0), m.rotation(f, 0)) < 1e-9,
                        "{gaps:?} {f}"
                    );
                }
            }
        }
    }

    #[test]
    fn hermite_continues_the_keys_velocity_where_slerp_does_not() {
        // an accelerating turn; keys 4 and 11, 6 missing frames (λ = 1)
        let truth = |f: f64| 0.01 * f * f;
        let m = turning(16, truth);
        let k = KnownFrames::from_gaps(16, &[5..11]).expect("valid");
        let h = hermite(&m, &k).expect("fills");
        let s = interpolate(&m, &k).expect("fills");
        let err = |o: &Motion| {
            (5..11)
                .map(|f| angle_between(o.rotation(f, 0), m.rotation(f, 0)))
                .fold(0.0, f64::max)
        };
        assert!(err(&h) < 0.25 * err(&s), "{} {}", err(&h), err(&s));
        let first_step = |o: &Motion| angle_between(o.rotation(5, 0), o.rotation(4, 0));
        let key_step = truth(4.0) - truth(3.0);
        assert!((first_step(&h) - key_step).abs() < (first_step(&s) - key_step).abs());
        // with no known frame outside either key, both tangents are the secant: SLERP
        let alone = KnownFrames::from_gaps(16, &[0..4, 5..11, 12..16]).expect("valid");
        let (h, s) = (
            hermite(&m, &alone).expect("fills"),
            interpolate(&m, &alone).expect("fills"),
        );
        for f in 5..11 {
            assert!(
                angle_between(h.rotation(f, 0), s.rotation(f, 0)) < 1e-12,
                "{f}"
            );
        }
        assert!(hermite(&m, &KnownFrames::from_gaps(16, &[0..16]).expect("valid")).is_err());
    }
    #[test]
    fn hermite_squared_falloff_is_linear_up_to_the_reach_and_slower_beyond() {
        // an accelerating turn at 30 fps: a 12-frame gap (λ = 1 either way) and a 30-frame one
        let frames = 60;
        let rot = (0..frames)
            .map(|f| DQuat::from_rotation_y(0.001 * (f * f) as f64))
            .collect();
        let m = Motion::new(1, 1.0 / 30.0, rot, vec![DVec3::ZERO; frames]).expect("valid");
        let short = KnownFrames::from_gaps(frames, &[20..32]).expect("short");
        assert_eq!(
            hermite_with(&m, &short, HermiteFalloff::Squared).expect("squared"),
            hermite(&m, &short).expect("linear")
        );
        let long = KnownFrames::from_gaps(frames, &[15..45]).expect("long");
        let (lin, sq) = (
            hermite(&m, &long).expect("linear"),
            hermite_with(&m, &long, HermiteFalloff::Squared).expect("squared"),
        );
        let slerp = interpolate(&m, &long).expect("slerp");
        // the first generated step: the squared share (1/4) lies between SLERP's (0) and the
        // linear one's (1/2); here the key turns slower than the secant, so the order is falling
        let step = |o: &Motion| o.rotation(15, 0).angle_between(m.rotation(14, 0));
        assert!(step(&lin) < step(&sq) && step(&sq) < step(&slerp));
    }
}
