//! Filling any humanoid: a [`Character`] is a clip's skeleton with its humanoid map and
//! calibration (`mib_core::humanoid`, `mib_core::retarget`); [`Inbetweener::fill`] on a
//! [`Target::Character`](crate::Target::Character) retargets its known frames onto the model's skeleton, resamples them to the model's frame
//! rate, fills each gap there and brings the generated frames back onto the clip's skeleton at
//! the clip's own rate.
//!
//! # How a gap is filled
//! 1. The known frames around the gap (the known run before it and after it, at most one model
//!    window of each) are retargeted to the model skeleton, frame by frame.
//! 2. They are resampled on the model's time grid, anchored at the last known frame before the
//!    gap, so that a clip at the model's rate is not resampled at all and the frames strictly
//!    inside the gap become the model's gap.
//! 3. The model fills that gap ([`Inbetweener::fill_with_progress`]).
//! 4. Each generated clip frame takes the model pose at its time (slerp between the two nearest
//!    model frames) retargeted back; joints without a role (fingers, twist bones, face) and
//!    roles the model does not drive take the interpolation of the clip's known frames, extra
//!    spine and neck joints share the bend of their chain, and the hips' trajectory goes on the
//!    nearest joint with position channels.
//!
//! Known frames come back bit for bit; the output keeps the clip's joints and channels.

use glam::{DQuat, DVec3};
use mib_core::humanoid::{HumanoidMap, Role};
use mib_core::retarget::{
    Body, Calibration, RetargetedPose, place_hips, pose_globals, retarget_pose,
};
use mib_core::rotation::align_to_previous_frame;
use mib_core::{
    Contacts, FeetCleanup, FrameRange, GlobalPoses, Ground, KnownFrames, Motion, Rig, Skeleton,
    baseline, clean_feet, forward_kinematics,
};

use crate::error::{Error, Result};
use crate::fill::inbetweener::{Inbetweener, Progress};
use crate::fill::options::{FillOptions, GapPolicy, check_gap_ends};

/// Times closer than this fraction of a frame are the same instant.
const SAME_INSTANT: f64 = 1e-6;

/// A clip's skeleton prepared for filling: its humanoid map and calibration.
#[derive(Debug, Clone)]
pub struct Character {
    skeleton: Skeleton,
    map: HumanoidMap,
    calibration: Calibration,
}

impl Character {
    /// Finds the humanoid in `skeleton` ([`HumanoidMap::detect`], judged on the first known
    /// frame) and measures its calibration on the known frames of `motion`.
    pub fn detect(skeleton: &Skeleton, motion: &Motion, known: &KnownFrames) -> Result<Self> {
        let first = known_frames(known)?[0];
        let map = HumanoidMap::detect(skeleton, Some((motion, first)))?;
        Self::with_map(skeleton, map, motion, known)
    }

    /// A character with a given map (for example one edited with a joint-map file), calibrated
    /// on the known frames of `motion`.
    pub fn with_map(
        skeleton: &Skeleton,
        map: HumanoidMap,
        motion: &Motion,
        known: &KnownFrames,
    ) -> Result<Self> {
        map.validate()?;
        check_motion(skeleton, motion, known)?;
        let frames = known_frames(known)?;
        let poses = forward_kinematics(skeleton, motion)?;
        let calibration =
            Calibration::measure(skeleton, &map, &poses, motion.rotations(), &frames)?;
        Ok(Character {
            skeleton: skeleton.clone(),
            map,
            calibration,
        })
    }

    /// The clip's skeleton.
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// The humanoid map in use.
    pub fn map(&self) -> &HumanoidMap {
        &self.map
    }

    /// The measured calibration.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    fn body(&self) -> Body<'_> {
        Body {
            skeleton: &self.skeleton,
            map: &self.map,
            calibration: &self.calibration,
        }
    }
}

fn known_frames(known: &KnownFrames) -> Result<Vec<usize>> {
    let frames: Vec<usize> = (0..known.len()).filter(|&f| known.is_known(f)).collect();
    if frames.is_empty() {
        return Err(Error::Fill(
            "no known frame: at least one frame must be kept".into(),
        ));
    }
    Ok(frames)
}

fn check_motion(skeleton: &Skeleton, motion: &Motion, known: &KnownFrames) -> Result<()> {
    if motion.joints() != skeleton.len() {
        return Err(Error::SkeletonMismatch {
            message: format!(
                "the motion has {} joints, its skeleton {}",
                motion.joints(),
                skeleton.len()
            ),
        });
    }
    if known.len() != motion.frames() {
        return Err(Error::Fill(format!(
            "the known-frame mask covers {} frames, the motion has {}",
            known.len(),
            motion.frames()
        )));
    }
    if !motion.is_finite() {
        return Err(Error::Fill(
            "the motion holds NaN or infinite values".into(),
        ));
    }
    Ok(())
}

/// The longest gap a fill accepts, for a clip at a given frame rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapLimit {
    /// Longest time between the known frames around a gap, seconds.
    pub seconds: f64,
    /// Longest gap in the clip's frames.
    pub frames: usize,
}

/// The model's side of a foreign fill.
struct ModelSide<'a> {
    skeleton: &'a Skeleton,
    map: HumanoidMap,
    calibration: Calibration,
    /// Local rotations of model joints no clip role drives.
    base: Vec<DQuat>,
}

/// One gap on the model's time grid: model frame `k` is at clip time
/// `anchor + (k − before) · dt_model`.
struct Grid {
    anchor: f64,
    before: usize,
    frames: usize,
    dt: f64,
}

impl Grid {
    fn time(&self, k: usize) -> f64 {
        self.anchor + (k as f64 - self.before as f64) * self.dt
    }

    /// Fractional model frame of clip time `t`.
    fn position(&self, t: f64) -> f64 {
        (t - self.anchor) / self.dt + self.before as f64
    }
}

/// `floor` that treats values within [`SAME_INSTANT`] of an integer as that integer.
fn floor_snap(x: f64) -> f64 {
    let r = x.round();
    if (x - r).abs() < SAME_INSTANT {
        r
    } else {
        x.floor()
    }
}

fn ceil_snap(x: f64) -> f64 {
    let r = x.round();
    if (x - r).abs() < SAME_INSTANT {
        r
    } else {
        x.ceil()
    }
}

/// Number of model frames strictly between two clip times `span` seconds apart, on a grid
/// anchored at the first.
fn frames_inside(span: f64, dt_model: f64) -> usize {
    (ceil_snap(span / dt_model) as usize).saturating_sub(1)
}

impl Inbetweener {
    fn model_side(&self) -> Result<ModelSide<'_>> {
        let json = self.meta().humanoid.as_ref().ok_or_else(|| {
            Error::Fill(
            "this model bundle has no humanoid calibration (`humanoid` in its metadata); it fills \
             only its own skeleton"
                .into(),
        )
        })?;
        let calibration = Calibration::try_from(json)?;
        let skeleton = self.skeleton();
        let map = HumanoidMap::detect(skeleton, None)?;
        let base = (0..skeleton.len())
            .map(|j| {
                Role::ALL
                    .into_iter()
                    .find(|r| map.joint(*r) == Some(j))
                    .and_then(|r| calibration.mean_locals[r.index()])
                    .unwrap_or(DQuat::IDENTITY)
            })
            .collect();
        Ok(ModelSide {
            skeleton,
            map,
            calibration,
            base,
        })
    }

    /// Whether `skeleton` is the model's own (same joints and parents): at the model's rate such
    /// clips need no retargeting ([`Inbetweener::target`]).
    pub fn is_model_skeleton(&self, skeleton: &Skeleton) -> bool {
        self.skeleton().same_topology(skeleton)
    }

    /// The model's frame time, seconds (the rate a foreign clip is resampled to).
    pub fn frame_time(&self) -> Option<f64> {
        self.meta().humanoid.as_ref().map(|h| h.frame_time)
    }

    /// Whether a clip with frame time `frame_time` is at the model's rate: within 0.1 %, which
    /// covers frame times written with six decimals (`0.033333` for 30 fps). Such clips are not
    /// resampled: the model's grid takes the clip's frames as they are.
    pub fn runs_at_rate(&self, frame_time: f64) -> bool {
        self.frame_time()
            .is_none_or(|t| (t - frame_time).abs() <= 1e-3 * t)
    }

    /// The frame time of the model's grid for a clip with frame time `frame_time`.
    fn grid_frame_time(&self, frame_time: f64) -> f64 {
        match self.frame_time() {
            Some(t) if !self.runs_at_rate(frame_time) => t,
            _ => frame_time,
        }
    }

    /// The longest gap [`GapPolicy::Trained`] accepts in a clip with frame time `frame_time`:
    /// at most [`Inbetweener::max_gap`] model frames strictly between the known frames around it.
    pub fn gap_limit(&self, frame_time: f64) -> GapLimit {
        let dt_model = self.grid_frame_time(frame_time);
        let seconds = (self.max_gap() + 1) as f64 * dt_model;
        // The longest gap g with frames_inside((g + 1)·dt) ≤ max_gap.
        let mut frames = floor_snap(seconds / frame_time) as usize;
        while frames > 0 && frames_inside(frames as f64 * frame_time, dt_model) > self.max_gap() {
            frames -= 1;
        }
        GapLimit {
            seconds,
            frames: frames.saturating_sub(1),
        }
    }

    /// [`Inbetweener::check`] on a character, in the clip's terms: the motion fits the
    /// character's skeleton and is finite, the mask covers it with a known frame, the model can
    /// fill other skeletons (it has a humanoid calibration), the options fit the model, every gap
    /// keeps the clip's first and last frames (unless [`GapPolicy::Any`]), and under
    /// [`GapPolicy::Trained`] every gap is within [`Inbetweener::gap_limit`] at the clip's rate.
    pub(crate) fn check_character(
        &self,
        character: &Character,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
    ) -> Result<()> {
        check_motion(&character.skeleton, motion, known)?;
        known_frames(known)?;
        self.model_side()?;
        opts.validate(self.meta())?;
        let frames = motion.frames();
        let dt = motion.frame_time();
        let gaps = known.ranges();
        if opts.gaps != GapPolicy::Any {
            check_gap_ends(&gaps, frames)?;
        }
        if opts.gaps == GapPolicy::Trained {
            let limit = self.gap_limit(dt);
            for g in &gaps {
                if g.len() > limit.frames {
                    return Err(Error::GapTooLong {
                        message: format!(
                            "gap {g} is {} frames ({:.3} s between its known frames); the model \
                             supports at most {:.3} s, {} frames at {:.4} fps",
                            g.len(),
                            (g.len() + 1) as f64 * dt,
                            limit.seconds,
                            limit.frames,
                            1.0 / dt
                        ),
                        max_frames: limit.frames,
                    });
                }
            }
        }
        Ok(())
    }

    /// [`Inbetweener::fill_with_progress`] on a character: the generated frames of `motion` (on
    /// `character`'s skeleton, at its own frame rate) filled through the model's skeleton; see
    /// the module documentation.
    pub(crate) fn fill_character(
        &self,
        character: &Character,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Motion> {
        self.check_character(character, motion, known, opts)?;
        let model = self.model_side()?;
        let frames = motion.frames();
        let dt = motion.frame_time();
        let gaps = known.ranges();
        let poses = forward_kinematics(&character.skeleton, motion)?;
        let base = baseline::interpolate(motion, known)?;
        let clip = character.body();
        let model_body = Body {
            skeleton: model.skeleton,
            map: &model.map,
            calibration: &model.calibration,
        };
        let mut out = motion.clone();
        let n = character.skeleton.len();
        // The model's windows stay raw: the clean-up runs once, on the clip's skeleton.
        let raw = FillOptions {
            cleanup: None,
            ..opts.clone()
        };
        for (done, gap) in gaps.iter().enumerate() {
            let grid = self.grid(known, *gap, dt, self.grid_frame_time(dt));
            // Model-skeleton poses of the clip frames around the gap, retargeted once each.
            let mut cache = PoseCache::new(&poses, &clip, &model_body, &model.base, frames);
            let mut clip_pose = |i: usize| cache.pose(i);
            let (model_motion, model_known) =
                self.model_window(&model, &grid, known, *gap, dt, &mut clip_pose)?;
            let filled = self.fill_model(&model_motion, &model_known, &raw, &mut |p| {
                progress(Progress {
                    batches_done: done,
                    ..p
                })
            })?;
            for f in gap.frames() {
                let u = grid.position(f as f64 * dt);
                let pose = sample_model(&filled, u, model.skeleton, &model.map)?;
                let (g_rot, g_pos) = pose_globals(
                    model.skeleton,
                    &pose.rotations,
                    filled.frame_translations(0),
                );
                let (g_rot, g_pos) = hips_at(g_rot, g_pos, &model.map, pose.hips);
                let back =
                    retarget_pose(&model_body, &clip, &g_rot, &g_pos, base.frame_rotations(f))?;
                let mut trans = base.frame_translations(f).to_vec();
                place_hips(
                    &character.skeleton,
                    &character.map,
                    &back.rotations,
                    &mut trans,
                    back.hips,
                );
                out.rotations_mut()[f * n..(f + 1) * n].copy_from_slice(&back.rotations);
                out.translations_mut()[f * n..(f + 1) * n].copy_from_slice(&trans);
                align_to_previous_frame(out.rotations_mut(), n, f);
            }
        }
        if let Some(cleanup) = &opts.cleanup {
            self.clean_up_character(character, &mut out, known, cleanup)?;
        }
        Ok(out)
    }

    /// The whole of `motion` (on `character`'s skeleton) retargeted onto the model's skeleton
    /// and resampled at the model's frame rate, as a fill sees a clip's known frames: the
    /// training data of a model from clips of any humanoid (`mib export --retarget`). Model
    /// frame `k` is at clip time `k · dt_model`; between clip frames the poses are slerped, the
    /// hips lerped. A clip at the model's rate is not resampled.
    pub fn retarget_motion(&self, character: &Character, motion: &Motion) -> Result<Motion> {
        if motion.frames() == 0 {
            return Err(Error::Fill("the motion has no frames".into()));
        }
        let all = KnownFrames::all(motion.frames());
        check_motion(&character.skeleton, motion, &all)?;
        let model = self.model_side()?;
        let dt = motion.frame_time();
        let dt_model = self.grid_frame_time(dt);
        let last = motion.frames() - 1;
        let frames = floor_snap(last as f64 * dt / dt_model) as usize + 1;
        let poses = forward_kinematics(&character.skeleton, motion)?;
        let clip = character.body();
        let model_body = Body {
            skeleton: model.skeleton,
            map: &model.map,
            calibration: &model.calibration,
        };
        // Each clip frame is retargeted once.
        let mut cache = PoseCache::new(&poses, &clip, &model_body, &model.base, motion.frames());
        let mut pose_at = |i: usize| cache.pose(i);
        let j = model.skeleton.len();
        let mut rot = Vec::with_capacity(frames * j);
        let mut pos = Vec::with_capacity(frames * j);
        for k in 0..frames {
            let x = (k as f64 * dt_model / dt).clamp(0.0, last as f64);
            push_model_pose(&model, x, last, &mut pose_at, &mut rot, &mut pos)?;
        }
        let mut out = Motion::new(j, dt_model, rot, pos)?;
        for f in 1..frames {
            align_to_previous_frame(out.rotations_mut(), j, f);
        }
        Ok(out)
    }

    /// [`Inbetweener::ground`] of a character.
    pub(crate) fn character_ground(&self, character: &Character) -> Ground {
        let up = character.calibration.world_up.inverse() * DVec3::Y;
        let scale = self
            .humanoid
            .as_ref()
            .and_then(|m| mib_core::retarget::body_height(self.skeleton(), m))
            .zip(mib_core::retarget::body_height(
                &character.skeleton,
                &character.map,
            ))
            .map(|(model, clip)| clip / model)
            .unwrap_or(1.0);
        Ground::new(up, self.model_ground().units_per_cm * scale).unwrap_or_default()
    }

    /// [`Inbetweener::clean_up`] on a character.
    pub(crate) fn clean_up_character(
        &self,
        character: &Character,
        motion: &mut Motion,
        known: &KnownFrames,
        cleanup: &FeetCleanup,
    ) -> Result<Contacts> {
        let ground = self.character_ground(character);
        // A rig of other proportions than the model's was retargeted to (`Rig::Auto`).
        let rig = match cleanup.rig {
            Rig::Auto if self.has_model_proportions(character) => Rig::Model,
            Rig::Auto => Rig::Retargeted,
            chosen => chosen,
        };
        let cleanup = FeetCleanup {
            rig,
            ..self.for_base(cleanup, rig)
        };
        Ok(clean_feet(
            &character.skeleton,
            &character.map,
            &ground,
            motion,
            known,
            &cleanup,
        )?)
    }

    /// Whether `character`'s legs and trunk have the model skeleton's proportions (each within
    /// [`SAME_PROPORTION`] of the body height): the model's own rig, renamed, re-rested or in
    /// other units.
    fn has_model_proportions(&self, character: &Character) -> bool {
        let model = self
            .humanoid
            .as_ref()
            .and_then(|m| mib_core::retarget::leg_proportions(self.skeleton(), m));
        let clip = mib_core::retarget::leg_proportions(&character.skeleton, &character.map);
        match (model, clip) {
            (Some(m), Some(c)) => m
                .iter()
                .zip(&c)
                .all(|(a, b)| (a - b).abs() <= SAME_PROPORTION),
            _ => false,
        }
    }

    /// The model time grid of one gap: anchored at the last known frame before it (the first
    /// after it when there is none), covering the known runs on both sides up to one model
    /// window each.
    fn grid(&self, known: &KnownFrames, gap: FrameRange, dt: f64, dt_model: f64) -> Grid {
        let frames = known.len();
        let reach = self.window() as f64 * dt_model;
        let before = gap.first.checked_sub(1);
        let after = (gap.last + 1 < frames).then_some(gap.last + 1);
        let run_start = before.map(|b| {
            let mut s = b;
            while s > 0 && known.is_known(s - 1) {
                s -= 1;
            }
            s
        });
        let run_end = after.map(|a| {
            let mut e = a;
            while e + 1 < frames && known.is_known(e + 1) {
                e += 1;
            }
            e
        });
        let t = |f: usize| f as f64 * dt;
        let anchor = t(before.or(after).unwrap_or(0));
        let lo = match (before, run_start) {
            (Some(b), Some(s)) => t(s).max(t(b) - reach),
            _ => 0.0,
        };
        let hi = match (after, run_end) {
            (Some(a), Some(e)) => t(e).min(t(a) + reach),
            _ => t(frames - 1),
        };
        let n_before = if before.is_some() {
            floor_snap((anchor - lo) / dt_model)
        } else {
            ceil_snap((anchor - lo) / dt_model)
        } as usize;
        let n_after = ceil_snap((hi - anchor) / dt_model).max(0.0) as usize;
        Grid {
            anchor,
            before: n_before,
            frames: n_before + n_after + 1,
            dt: dt_model,
        }
    }

    /// The model-skeleton motion and mask of one gap's grid.
    fn model_window(
        &self,
        model: &ModelSide<'_>,
        grid: &Grid,
        known: &KnownFrames,
        gap: FrameRange,
        dt: f64,
        clip_pose: &mut dyn FnMut(usize) -> Result<RetargetedPose>,
    ) -> Result<(Motion, KnownFrames)> {
        let j = model.skeleton.len();
        let t_gap_start = gap.first as f64 * dt - dt;
        let t_gap_end = (gap.last + 1) as f64 * dt;
        let eps = SAME_INSTANT * dt;
        let mut mask = Vec::with_capacity(grid.frames);
        let mut rot = Vec::with_capacity(grid.frames * j);
        let mut pos = Vec::with_capacity(grid.frames * j);
        let last = known.len() - 1;
        let mut first_known: Option<usize> = None;
        for k in 0..grid.frames {
            let t = grid.time(k);
            let is_known = (gap.first > 0 && t <= t_gap_start + eps)
                || (gap.last < last && t >= t_gap_end - eps);
            mask.push(is_known);
            if !is_known {
                rot.extend(std::iter::repeat_n(DQuat::IDENTITY, j));
                pos.extend_from_slice(model.skeleton.offsets());
                continue;
            }
            first_known.get_or_insert(k);
            // Clip frames around t, kept inside the known run on t's side of the gap.
            let x = t / dt;
            let (lo_f, hi_f) = if t <= t_gap_start + eps {
                (0.0, (gap.first - 1) as f64)
            } else {
                ((gap.last + 1) as f64, last as f64)
            };
            let x = x.clamp(lo_f, hi_f);
            push_model_pose(model, x, hi_f as usize, clip_pose, &mut rot, &mut pos)?;
        }
        // Gap frames hold the first known model pose (any finite values do; the fill replaces
        // them).
        if let Some(k0) = first_known {
            for k in 0..grid.frames {
                if !mask[k] {
                    for jj in 0..j {
                        rot[k * j + jj] = rot[k0 * j + jj];
                        pos[k * j + jj] = pos[k0 * j + jj];
                    }
                }
            }
        }
        let motion = Motion::new(j, grid.dt, rot, pos)?;
        Ok((motion, KnownFrames::from_mask(mask)))
    }
}

/// Appends to `rot` and `pos` the model-skeleton pose at fractional clip frame `x` (at most
/// `hi`): the clip poses of the frames around it blended, the hips placed.
fn push_model_pose(
    model: &ModelSide<'_>,
    x: f64,
    hi: usize,
    clip_pose: &mut dyn FnMut(usize) -> Result<RetargetedPose>,
    rot: &mut Vec<DQuat>,
    pos: &mut Vec<DVec3>,
) -> Result<()> {
    let i0 = (floor_snap(x) as usize).min(hi);
    let w = x - i0 as f64;
    let p0 = clip_pose(i0)?;
    let pose = if w > SAME_INSTANT && i0 < hi {
        blend(&p0, &clip_pose(i0 + 1)?, w)
    } else {
        p0
    };
    let mut trans = model.skeleton.offsets().to_vec();
    place_hips(
        model.skeleton,
        &model.map,
        &pose.rotations,
        &mut trans,
        pose.hips,
    );
    rot.extend_from_slice(&pose.rotations);
    pos.extend_from_slice(&trans);
    Ok(())
}

/// How far a rig's leg and trunk segments may differ from the model skeleton's, as a share of
/// the body height, for the rig to count as the model's own (`has_model_proportions`).
const SAME_PROPORTION: f64 = 0.005;

/// A clip's frames retargeted onto the model's skeleton, each at most once.
struct PoseCache<'a> {
    poses: &'a GlobalPoses,
    clip: &'a Body<'a>,
    model: &'a Body<'a>,
    base: &'a [DQuat],
    done: Vec<Option<RetargetedPose>>,
}

impl<'a> PoseCache<'a> {
    fn new(
        poses: &'a GlobalPoses,
        clip: &'a Body<'a>,
        model: &'a Body<'a>,
        base: &'a [DQuat],
        frames: usize,
    ) -> Self {
        PoseCache {
            poses,
            clip,
            model,
            base,
            done: vec![None; frames],
        }
    }

    /// The model-skeleton pose of clip frame `i`.
    fn pose(&mut self, i: usize) -> Result<RetargetedPose> {
        if let Some(p) = &self.done[i] {
            return Ok(p.clone());
        }
        let p = retarget_pose(
            self.clip,
            self.model,
            self.poses.frame_rotations(i),
            self.poses.frame_positions(i),
            self.base,
        )?;
        self.done[i] = Some(p.clone());
        Ok(p)
    }
}

/// Slerp of rotations and lerp of the hips between two poses.
fn blend(a: &RetargetedPose, b: &RetargetedPose, w: f64) -> RetargetedPose {
    RetargetedPose {
        rotations: a
            .rotations
            .iter()
            .zip(&b.rotations)
            .map(|(x, y)| x.slerp(*y, w).normalize())
            .collect(),
        hips: a.hips.lerp(b.hips, w),
    }
}

/// The model pose at fractional model frame `u` of a filled model motion.
fn sample_model(
    filled: &Motion,
    u: f64,
    skeleton: &Skeleton,
    map: &HumanoidMap,
) -> Result<RetargetedPose> {
    let last = filled.frames() - 1;
    let u = u.clamp(0.0, last as f64);
    let k0 = floor_snap(u) as usize;
    let w = u - k0 as f64;
    let pose = |k: usize| -> RetargetedPose {
        let (_, g_pos) = pose_globals(
            skeleton,
            filled.frame_rotations(k),
            filled.frame_translations(k),
        );
        let hips = map
            .joint(Role::Hips)
            .map(|h| g_pos[h])
            .unwrap_or(DVec3::ZERO);
        RetargetedPose {
            rotations: filled.frame_rotations(k).to_vec(),
            hips,
        }
    };
    let p0 = pose(k0);
    if w > SAME_INSTANT && k0 < last {
        Ok(blend(&p0, &pose(k0 + 1), w))
    } else {
        Ok(p0)
    }
}

/// Global poses with the hips (and everything below) moved to `hips`.
fn hips_at(
    g_rot: Vec<DQuat>,
    mut g_pos: Vec<DVec3>,
    map: &HumanoidMap,
    hips: DVec3,
) -> (Vec<DQuat>, Vec<DVec3>) {
    if let Some(h) = map.joint(Role::Hips) {
        let d = hips - g_pos[h];
        for p in &mut g_pos {
            *p += d;
        }
    }
    (g_rot, g_pos)
}

/// Measures the humanoid calibration of a model's skeleton on motion of that skeleton (its
/// training clips), for [`crate::BundleMeta::humanoid`]. All motions must share one frame time.
pub fn measure_model_calibration<'a>(
    skeleton: &Skeleton,
    motions: impl IntoIterator<Item = &'a Motion>,
) -> Result<mib_core::retarget::CalibrationJson> {
    let map = HumanoidMap::detect(skeleton, None)?;
    let mut builder = mib_core::retarget::CalibrationBuilder::new(skeleton, &map)?;
    let mut frame_time: Option<f64> = None;
    for m in motions {
        let ft = *frame_time.get_or_insert(m.frame_time());
        if (m.frame_time() - ft).abs() > SAME_INSTANT * ft {
            return Err(Error::Fill(format!(
                "calibration clips have different frame times ({ft} s and {} s)",
                m.frame_time()
            )));
        }
        let poses = forward_kinematics(skeleton, m)?;
        let frames: Vec<usize> = (0..m.frames()).collect();
        builder.add(&poses, m.rotations(), &frames)?;
    }
    let frame_time =
        frame_time.ok_or_else(|| Error::Fill("calibration needs at least one clip".into()))?;
    Ok(mib_core::retarget::CalibrationJson::new(
        &builder.finish()?,
        frame_time,
    ))
}
