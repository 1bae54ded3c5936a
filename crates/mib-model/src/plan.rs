//! Planning a fill: which model windows are generated, in which round, and which of their frames
//! are kept. A clip shorter than the model's window is first padded to it; then every gap gets
//! a window, and a gap longer than a window is taken in overlapping pieces over several rounds,
//! each round using the frames generated before as known context.

use std::ops::Range;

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
}
