//! Planning a fill: which model windows are generated, in which round, and which of their frames
//! are kept. A clip shorter than the model's window is first padded to it; then every gap gets
//! a window, and a gap longer than a window is taken in overlapping pieces over several rounds,
//! each round using the frames generated before as known context.

use std::ops::Range;

use glam::DVec3;
use mib_core::{KnownFrames, Motion};

use crate::error::Result;

/// One window to generate: frames `start .. start + N` of the (padded) clip, of which the
/// frames in `accept` are kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Job {
    pub(crate) start: usize,
    pub(crate) accept: Range<usize>,
}

/// A clip brought to at least one window: the padded motion, its mask and the number of frames
/// added in front.
pub(crate) struct Padded {
    pub(crate) motion: Motion,
    pub(crate) known: KnownFrames,
    pub(crate) left: usize,
}

/// Pads a clip shorter than `n` frames to `n` by repeating its first and last frames (half the
/// padding on each side); the copies inherit the edge frames' known flags.
pub(crate) fn pad_to_window(motion: &Motion, known: &KnownFrames, n: usize) -> Result<Padded> {
    let frames = motion.frames();
    if frames >= n {
        return Ok(Padded {
            motion: motion.clone(),
            known: known.clone(),
            left: 0,
        });
    }
    let left = (n - frames) / 2;
    let j = motion.joints();
    let mut rot = Vec::with_capacity(n * j);
    let mut pos = Vec::with_capacity(n * j);
    let mut mask = Vec::with_capacity(n);
    for f in 0..n {
        let src = f.saturating_sub(left).min(frames - 1);
        rot.extend_from_slice(motion.frame_rotations(src));
        pos.extend_from_slice(motion.frame_translations(src));
        mask.push(known.is_known(src));
    }
    Ok(Padded {
        motion: Motion::new(j, motion.frame_time(), rot, pos)?,
        known: KnownFrames::from_mask(mask),
        left,
    })
}

/// Chooses the windows for one round: a window centred on every gap that fits in it with
/// context; for a longer gap, a window starting a quarter window before it, keeping the part of
/// the gap that has at least a quarter window of generated frames after it (or the whole rest,
/// when the gap ends inside the window).
pub(crate) fn plan(gaps: &[Range<usize>], frames: usize, n: usize) -> Vec<Job> {
    let last_start = frames - n;
    let tail = n / 4;
    gaps.iter()
        .map(|g| {
            let len = g.end - g.start;
            if len + 2 <= n {
                let start = g.start.saturating_sub((n - len) / 2).min(last_start);
                Job {
                    start,
                    accept: g.clone(),
                }
            } else {
                let start = g.start.saturating_sub(tail).min(last_start);
                let window_end = start + n;
                let end = if g.end <= window_end {
                    g.end
                } else if window_end - tail > g.start {
                    window_end - tail
                } else {
                    window_end
                };
                Job {
                    start,
                    accept: g.start..end.min(g.end),
                }
            }
        })
        .collect()
}

/// Whether a gap is taken in pieces by [`plan`] (it does not fit in one window with a known
/// frame on each side).
pub(crate) fn in_pieces(gap: &Range<usize>, n: usize) -> bool {
    gap.end - gap.start + 2 > n
}

/// The trajectory joint's translation on the frames of `gap`, planned over the whole gap before
/// its pieces are generated: a window that does not reach the far key cannot know where the
/// character has to be (inside the window the gap is open-ended, and the trajectory, LSTM's or
/// interpolated, holds still), so the pieces fall behind and then rush to the key.
///
/// With `velocities`, horizontally a cubic Hermite curve from the key before the gap to the key
/// after it, leaving and arriving with the keys' velocities (the difference to the neighbouring
/// known frame, or the average speed over the gap where there is none), and along `up` the
/// straight line between the keys; without, the straight line (the interpolation baseline's
/// trajectory over the whole gap). `None` for a gap touching the clip's first or last frame
/// (nothing to plan toward).
pub(crate) fn root_plan(
    motion: &Motion,
    known: &KnownFrames,
    gap: &Range<usize>,
    traj: usize,
    up: DVec3,
    velocities: bool,
) -> Option<Vec<DVec3>> {
    if gap.start == 0 || gap.end >= motion.frames() || gap.is_empty() {
        return None;
    }
    let (a, b) = (gap.start - 1, gap.end);
    let (p0, p1) = (motion.translation(a, traj), motion.translation(b, traj));
    let span = (b - a) as f64;
    let chord = (p1 - p0) / span;
    let known_at = |f: usize| f < motion.frames() && known.is_known(f);
    let v0 = if velocities && a >= 1 && known_at(a - 1) {
        p0 - motion.translation(a - 1, traj)
    } else {
        chord
    };
    let v1 = if velocities && known_at(b + 1) {
        motion.translation(b + 1, traj) - p1
    } else {
        chord
    };
    // Horizontal tangents from the keys; the vertical part the chord's, so that the height is
    // the straight line (a Hermite curve with the chord's slope as both tangents is the line).
    let level = |v: DVec3| v - up * v.dot(up) + up * chord.dot(up);
    let (m0, m1) = (level(v0) * span, level(v1) * span);
    Some(
        gap.clone()
            .map(|f| {
                let s = (f - a) as f64 / span;
                let (s2, s3) = (s * s, s * s * s);
                p0 * (2.0 * s3 - 3.0 * s2 + 1.0)
                    + m0 * (s3 - 2.0 * s2 + s)
                    + p1 * (-2.0 * s3 + 3.0 * s2)
                    + m1 * (s3 - s2)
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_cover_every_gap() {
        assert_eq!(
            plan(&[10..15], 100, 50),
            vec![Job {
                start: 0,
                accept: 10..15
            }]
        );
        assert_eq!(plan(&[60..70], 100, 50)[0].start, 40);
        assert_eq!(plan(&[90..100], 100, 50)[0].start, 50);
        // A gap longer than the window is taken in pieces.
        let p = plan(&[5..95], 100, 50);
        assert_eq!(p[0].start, 0);
        assert_eq!(p[0].accept, 5..38);
    }

    fn line(frames: usize, v: DVec3) -> Motion {
        let pos = (0..frames).map(|f| v * f as f64).collect();
        Motion::new(1, 1.0 / 30.0, vec![glam::DQuat::IDENTITY; frames], pos).expect("valid")
    }

    #[test]
    fn a_steady_walk_is_planned_on_its_line_at_its_speed() {
        let m = line(120, DVec3::new(4.0, 0.5, -1.0));
        let known = KnownFrames::from_gaps(120, &[10..100]).expect("valid");
        let p = root_plan(&m, &known, &(10..100), 0, DVec3::Y, true).expect("planned");
        assert_eq!(p.len(), 90);
        for (i, v) in p.iter().enumerate() {
            assert!(
                (*v - m.translation(10 + i, 0)).length() < 1e-9,
                "frame {}",
                10 + i
            );
        }
        // Edge gaps are left to the pieces.
        let edge = KnownFrames::from_gaps(120, &[0..100]).expect("valid");
        assert!(root_plan(&m, &edge, &(0..100), 0, DVec3::Y, true).is_none());
    }

    #[test]
    fn the_plan_leaves_and_arrives_with_the_keys_velocities() {
        // Walks along +X, then (after the gap) along +Z: the plan starts along +X and ends
        // along +Z, and its height is the line between the keys.
        let frames: usize = 100;
        let mut pos = Vec::new();
        for f in 0..frames {
            let x = f.min(20) as f64 * 5.0;
            let z = f.saturating_sub(80) as f64 * 5.0;
            pos.push(DVec3::new(
                x + 300.0 * (f >= 80) as u8 as f64,
                f as f64 * 0.1,
                z,
            ));
        }
        let m = Motion::new(1, 1.0 / 30.0, vec![glam::DQuat::IDENTITY; frames], pos).expect("ok");
        let known = KnownFrames::from_gaps(frames, &[21..80]).expect("valid");
        let p = root_plan(&m, &known, &(21..80), 0, DVec3::Y, true).expect("planned");
        let first = p[0] - m.translation(20, 0);
        let last = m.translation(80, 0) - p[58];
        assert!(
            (first - DVec3::new(5.0, 0.1, 0.0)).length() < 0.6,
            "{first}"
        );
        assert!((last.normalize() - DVec3::Z).length() < 0.2, "{last}");
        for (i, v) in p.iter().enumerate() {
            assert!((v.y - (21 + i) as f64 * 0.1).abs() < 1e-9);
        }
        // Without the velocities: the straight line between the keys.
        let line = root_plan(&m, &known, &(21..80), 0, DVec3::Y, false).expect("planned");
        let (p0, p1) = (m.translation(20, 0), m.translation(80, 0));
        for (i, v) in line.iter().enumerate() {
            assert!((*v - p0.lerp(p1, (i + 1) as f64 / 60.0)).length() < 1e-9);
        }
    }
}
