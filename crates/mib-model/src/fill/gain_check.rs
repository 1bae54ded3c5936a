//! How much of the network's departure from its base to keep on a clip
//! ([`FillOptions::residual_gain`]), judged on the clip's own known frames.
//!
//! On motions like its training data the network improves on its base (interpolation, or the
//! Hermite base); on motions unlike them (floor work, dance, a new kind of rig) it can add error
//! to it, and which of the two a clip is cannot be told from the gap alone. A gain check hides
//! test gaps in stretches of the clip that are known, fills them at each of [`GAIN_CANDIDATES`]
//! and measures the generated poses against the clip's own frames. The gain with the lowest
//! error is the one to fill the real gaps with. No frame of a real gap is ever used: test
//! windows lie wholly in known frames, and [`GainCheck::gain_away_from`] leaves out those near a
//! given gap (an evaluation's, whose frames are known to the check but not to that fill).

use std::ops::Range;

use mib_core::{KnownFrames, Motion, forward_kinematics};

use crate::error::{Error, Result};
use crate::fill::character::Character;
use crate::fill::inbetweener::Inbetweener;
use crate::fill::options::FillOptions;
use crate::fill::target::Target;

/// The gains a check compares: the base alone, half the network's departure from it, the model
/// as trained.
pub const GAIN_CANDIDATES: [f32; 3] = [0.0, 0.5, 1.0];

/// Most test windows one check fills; a clip with more room gets this many, evenly spread.
pub const MAX_TEST_WINDOWS: usize = 32;

/// The errors of the candidate gains on a clip's test windows ([`Inbetweener::check_gain`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GainCheck {
    windows: Vec<TestWindow>,
}

/// One test window: its span of clip time and each candidate's error there.
#[derive(Debug, Clone, PartialEq)]
struct TestWindow {
    seconds: Range<f64>,
    error: [f64; GAIN_CANDIDATES.len()],
}

impl GainCheck {
    /// Test windows the check filled (0 when the clip's known frames had no room for one).
    pub fn windows(&self) -> usize {
        self.windows.len()
    }

    /// The candidate with the lowest error summed over every test window; the largest of
    /// equals; 1 (the model as trained) when there was no test window.
    pub fn gain(&self) -> f32 {
        self.best(|_| true)
    }

    /// [`GainCheck::gain`] over the test windows that do not overlap `seconds` of clip time.
    pub fn gain_away_from(&self, seconds: Range<f64>) -> f32 {
        self.best(|w| w.seconds.end <= seconds.start || w.seconds.start >= seconds.end)
    }

    /// Each candidate's mean error over all test windows, in the model skeleton's units
    /// (centimetres for mib's models); `None` without a test window.
    pub fn mean_errors(&self) -> Option<[f64; GAIN_CANDIDATES.len()]> {
        if self.windows.is_empty() {
            return None;
        }
        let mut sum = [0.0; GAIN_CANDIDATES.len()];
        for w in &self.windows {
            for (s, e) in sum.iter_mut().zip(w.error) {
                *s += e;
            }
        }
        Some(sum.map(|s| s / self.windows.len() as f64))
    }

    fn best(&self, keep: impl Fn(&TestWindow) -> bool) -> f32 {
        let mut sum = [0.0; GAIN_CANDIDATES.len()];
        let mut any = false;
        for w in self.windows.iter().filter(|w| keep(w)) {
            any = true;
            for (s, e) in sum.iter_mut().zip(w.error) {
                *s += e;
            }
        }
        if !any {
            return 1.0;
        }
        let mut best = GAIN_CANDIDATES.len() - 1;
        for (i, &s) in sum.iter().enumerate().rev() {
            if s < sum[best] {
                best = i;
            }
        }
        GAIN_CANDIDATES[best]
    }
}

impl Inbetweener {
    /// Fills test gaps of `gap_seconds` (missing frames × frame time) hidden in the known frames
    /// of `motion` (on `target`'s skeleton) at each of [`GAIN_CANDIDATES`], through the model's
    /// skeleton at its frame rate, and measures each against the clip: the mean distance of the model
    /// skeleton's joints from where the clip's own frames put them, with the trajectory taken
    /// from the clip so that only the generated rotations count. Test windows are model windows
    /// wholly inside known frames, a gap centred in each, at most [`MAX_TEST_WINDOWS`] of them.
    /// `opts` gives the sampler, seed, samples and backend; its gain and clean-up are not used.
    /// A clip with no room for a test window, or a model that is not residual, gives a check
    /// with no window, whose gain is 1.
    pub fn check_gain(
        &self,
        target: &Target,
        motion: &Motion,
        known: &KnownFrames,
        gap_seconds: f64,
        opts: &FillOptions,
    ) -> Result<GainCheck> {
        match target {
            Target::Model => self.check_gain_on_model(motion, known, gap_seconds, opts),
            Target::Character(c) => self.check_gain_character(c, motion, known, gap_seconds, opts),
        }
    }

    /// [`Inbetweener::check_gain`] on a character.
    fn check_gain_character(
        &self,
        character: &Character,
        motion: &Motion,
        known: &KnownFrames,
        gap_seconds: f64,
        opts: &FillOptions,
    ) -> Result<GainCheck> {
        check_input(motion, known, gap_seconds)?;
        let model = self.retarget_motion(character, motion)?;
        let (dt, dm) = (motion.frame_time(), model.frame_time());
        // A model frame is known when the clip frames on either side of its instant are.
        let last = motion.frames() - 1;
        let model_known: Vec<bool> = (0..model.frames())
            .map(|k| {
                let x = (k as f64 * dm / dt).clamp(0.0, last as f64);
                let (a, b) = (x.floor() as usize, (x.ceil() as usize).min(last));
                known.is_known(a) && known.is_known(b)
            })
            .collect();
        self.check_on_model(&model, &model_known, gap_seconds, opts)
    }

    /// [`Inbetweener::check_gain`] for a clip on the model's own skeleton, at its own frame rate.
    fn check_gain_on_model(
        &self,
        motion: &Motion,
        known: &KnownFrames,
        gap_seconds: f64,
        opts: &FillOptions,
    ) -> Result<GainCheck> {
        check_input(motion, known, gap_seconds)?;
        if motion.joints() != self.skeleton().len() {
            return Err(Error::Fill(format!(
                "the motion has {} joints, the model's skeleton {}",
                motion.joints(),
                self.skeleton().len()
            )));
        }
        let mask: Vec<bool> = (0..motion.frames()).map(|f| known.is_known(f)).collect();
        self.check_on_model(motion, &mask, gap_seconds, opts)
    }

    /// The test windows of `model` (on the model's skeleton) wholly inside `known` frames, filled
    /// at each candidate gain.
    fn check_on_model(
        &self,
        model: &Motion,
        known: &[bool],
        gap_seconds: f64,
        opts: &FillOptions,
    ) -> Result<GainCheck> {
        if !self.meta().unet.residual {
            // A model without a base has no gain to choose.
            return Ok(GainCheck {
                windows: Vec::new(),
            });
        }
        let dm = model.frame_time();
        let n = self.window();
        let gap = ((gap_seconds / dm).round() as usize).clamp(1, self.max_gap().min(n - 2));
        let mut starts = Vec::new();
        let mut k = 0;
        while k + n <= model.frames() {
            match known[k..k + n].iter().rposition(|&known| !known) {
                Some(unknown) => k += unknown + 1,
                None => {
                    starts.push(k);
                    k += n;
                }
            }
        }
        if starts.len() > MAX_TEST_WINDOWS {
            let step = starts.len() as f64 / MAX_TEST_WINDOWS as f64;
            starts = (0..MAX_TEST_WINDOWS)
                .map(|i| starts[(i as f64 * step) as usize])
                .collect();
        }
        if starts.is_empty() {
            return Ok(GainCheck {
                windows: Vec::new(),
            });
        }
        let ctx = (n - gap) / 2;
        let truths = starts
            .iter()
            .map(|&s| model.slice(s..s + n))
            .collect::<mib_core::Result<Vec<_>>>()?;
        let mask = KnownFrames::from_gaps(n, &[ctx..ctx + gap])?;
        let masks = vec![mask; truths.len()];
        let poses = truths
            .iter()
            .map(|t| forward_kinematics(self.skeleton(), t))
            .collect::<mib_core::Result<Vec<_>>>()?;
        let mut windows: Vec<TestWindow> = starts
            .iter()
            .map(|&s| TestWindow {
                seconds: s as f64 * dm..(s + n - 1) as f64 * dm,
                error: [0.0; GAIN_CANDIDATES.len()],
            })
            .collect();
        for (c, &gain) in GAIN_CANDIDATES.iter().enumerate() {
            let fill = FillOptions {
                residual_gain: gain,
                cleanup: None,
                ..opts.clone()
            };
            let filled = self.fill_many(&truths, &masks, &fill, &mut |_| {})?;
            for (i, (f, t)) in filled.iter().zip(&truths).enumerate() {
                // The clip's trajectory, the generated rotations.
                let posed = Motion::new(
                    f.joints(),
                    dm,
                    f.rotations().to_vec(),
                    t.translations().to_vec(),
                )?;
                let got = forward_kinematics(self.skeleton(), &posed)?;
                let want = &poses[i];
                let mut sum = 0.0;
                for frame in ctx..ctx + gap {
                    let (a, b) = (got.frame_positions(frame), want.frame_positions(frame));
                    sum +=
                        a.iter().zip(b).map(|(a, b)| a.distance(*b)).sum::<f64>() / a.len() as f64;
                }
                windows[i].error[c] = sum / gap as f64;
            }
        }
        Ok(GainCheck { windows })
    }
}

fn check_input(motion: &Motion, known: &KnownFrames, gap_seconds: f64) -> Result<()> {
    if known.len() != motion.frames() || motion.frames() == 0 {
        return Err(Error::Fill(format!(
            "the mask has {} frames, the motion {}",
            known.len(),
            motion.frames()
        )));
    }
    if !(gap_seconds.is_finite() && gap_seconds > 0.0) {
        return Err(Error::Fill(format!(
            "a gain check needs a gap of more than 0 s, not {gap_seconds}"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::bundle::tests::{small_bundle_bytes, small_meta};
    use crate::sampling::sampler::SamplerKind;
    use glam::{DQuat, DVec3};
    use mib_core::baseline;

    fn residual_model() -> Inbetweener {
        let mut meta = small_meta(false);
        meta["unet"]["residual"] = true.into();
        meta["unet"]["residual_scale"] = 32.0.into();
        Inbetweener::from_bytes(small_bundle_bytes(&meta)).expect("valid bundle")
    }

    fn clip(frames: usize) -> Motion {
        let mut rot = Vec::new();
        let mut pos = Vec::new();
        for f in 0..frames {
            let a = 0.05 * f as f64;
            rot.extend([
                DQuat::from_rotation_y(a),
                DQuat::from_rotation_x(0.6 * (2.0 * a).sin()),
                DQuat::from_rotation_z(0.4 * (3.0 * a).cos()),
            ]);
            pos.extend([DVec3::new(10.0 * a, 90.0, 0.0), DVec3::Y, DVec3::Y]);
        }
        Motion::new(3, 1.0 / 30.0, rot, pos).expect("valid")
    }

    #[test]
    fn test_windows_avoid_the_real_gaps_and_the_base_scores_as_itself() {
        let m = residual_model();
        let motion = clip(240);
        let known = KnownFrames::from_gaps(240, &[100..112]).expect("valid");
        let opts = FillOptions {
            sampler: SamplerKind::Ddim { steps: 3 },
            ..FillOptions::default()
        };
        let check = m
            .check_gain_on_model(&motion, &known, 10.0 / 30.0, &opts)
            .expect("checks");
        // [0, 50) and [50, 100) before the gap, [112, 162) and [162, 212) after it
        assert_eq!(check.windows(), 4);
        let dt = 1.0 / 30.0;
        for w in &check.windows {
            assert!(
                w.seconds.end < 100.0 * dt || w.seconds.start > 111.0 * dt,
                "{w:?}"
            );
        }
        assert!(GAIN_CANDIDATES.contains(&check.gain()));
        // the real gap's frames are never read
        let mut other = motion.clone();
        for f in 100..112 {
            other.rotations_mut()[3 * f + 1] = DQuat::from_rotation_z(2.0);
        }
        let again = m.check_gain_on_model(&other, &known, 10.0 / 30.0, &opts);
        assert_eq!(again.expect("checks"), check);
        // gain 0 is the base (SLERP for this model): its error on the first test window by hand
        let win = motion.slice(0..50).expect("slice");
        let mask = KnownFrames::from_gaps(50, &[20..30]).expect("valid");
        let base = baseline::interpolate(&win, &mask).expect("base");
        let posed = Motion::new(
            3,
            dt,
            base.rotations().to_vec(),
            win.translations().to_vec(),
        )
        .expect("valid");
        let (got, want) = (
            forward_kinematics(m.skeleton(), &posed).expect("fk"),
            forward_kinematics(m.skeleton(), &win).expect("fk"),
        );
        let by_hand = (20..30)
            .map(|f| {
                let (a, b) = (got.frame_positions(f), want.frame_positions(f));
                a.iter().zip(b).map(|(a, b)| a.distance(*b)).sum::<f64>() / 3.0
            })
            .sum::<f64>()
            / 10.0;
        assert!(by_hand > 1e-3);
        assert!(
            (check.windows[0].error[0] - by_hand).abs() < 1e-6 * by_hand,
            "{check:?}"
        );
    }

    #[test]
    fn no_room_or_no_base_leaves_the_model_as_trained() {
        let m = residual_model();
        let opts = FillOptions::default();
        // known runs of 40 frames hold no 50-frame window
        let known = KnownFrames::from_gaps(130, &[40..45, 85..90]).expect("valid");
        let c = m
            .check_gain_on_model(&clip(130), &known, 0.2, &opts)
            .expect("checks");
        assert_eq!((c.windows(), c.gain()), (0, 1.0));
        let plain = Inbetweener::from_bytes(small_bundle_bytes(&small_meta(false))).expect("valid");
        let all = KnownFrames::all(200);
        let c = plain
            .check_gain_on_model(&clip(200), &all, 0.2, &opts)
            .expect("checks");
        assert_eq!((c.windows(), c.gain()), (0, 1.0));
        assert!(m.check_gain_on_model(&clip(200), &all, 0.0, &opts).is_err());
        assert!(
            m.check_gain_on_model(&clip(200), &KnownFrames::all(10), 0.2, &opts)
                .is_err()
        );
    }

    fn check(errors: &[(Range<f64>, [f64; 3])]) -> GainCheck {
        GainCheck {
            windows: errors
                .iter()
                .map(|(s, e)| TestWindow {
                    seconds: s.clone(),
                    error: *e,
                })
                .collect(),
        }
    }

    #[test]
    fn the_lowest_summed_error_wins_and_ties_keep_the_larger_gain() {
        assert_eq!(check(&[]).gain(), 1.0);
        assert_eq!(check(&[]).mean_errors(), None);
        let c = check(&[(0.0..1.0, [1.0, 2.0, 3.0]), (2.0..3.0, [5.0, 1.0, 1.0])]);
        // sums 6, 3, 4
        assert_eq!(c.gain(), 0.5);
        assert_eq!(c.mean_errors(), Some([3.0, 1.5, 2.0]));
        assert_eq!(check(&[(0.0..1.0, [2.0, 2.0, 2.0])]).gain(), 1.0);
        assert_eq!(check(&[(0.0..1.0, [1.0, 1.0, 2.0])]).gain(), 0.5);
    }

    #[test]
    fn windows_overlapping_the_gap_are_left_out() {
        let c = check(&[(0.0..1.0, [1.0, 2.0, 3.0]), (2.0..3.0, [9.0, 9.0, 1.0])]);
        assert_eq!(c.gain(), 1.0);
        assert_eq!(c.gain_away_from(2.5..2.6), 0.0);
        assert_eq!(c.gain_away_from(0.5..0.6), 1.0);
        // touching is not overlapping
        assert_eq!(c.gain_away_from(1.0..2.0), 1.0);
        // every window overlaps: the model as trained
        assert_eq!(c.gain_away_from(0.0..3.0), 1.0);
    }
}
