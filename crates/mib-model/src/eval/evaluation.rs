//! Evaluating in-betweening methods with L2Q, L2P and NPSS (the LaFAN1 metrics of mib-core) and
//! the physical measures of `mib_core::physics` (foot skate, floor penetration, boundary pop) on
//! a set of windows under an evaluation [`Protocol`]: the captured motion itself (the reference
//! of the physical measures), the interpolation and zero-velocity baselines, and the model —
//! raw and cleaned up, from the same samples. `mib eval` is this module plus file discovery and
//! printing.

use mib_core::metrics::evaluated_frames;
use mib_core::{
    Ground, HumanoidMap, KnownFrames, Metrics, MetricsAccumulator, Motion, Physics,
    PhysicsAccumulator, PosStats, PosStatsBuilder, Protocol, Skeleton, baseline,
    frame_l2p_distance, frame_l2q,
};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::fill::gain_check::GainCheck;
use crate::fill::inbetweener::Inbetweener;
use crate::fill::options::FillOptions;
use crate::fill::target::Target;

/// A method under evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Method {
    /// The captured motion itself: zero error, the reference of the physical measures.
    Capture,
    /// Linear interpolation of translations, slerp of rotations ([`baseline::interpolate`]).
    Interpolation,
    /// The last known frame held ([`baseline::zero_velocity`]).
    ZeroVelocity,
    /// The velocity-aware Hermite base ([`baseline::hermite`]): interpolation whose rotations
    /// carry the keys' angular velocity on.
    Hermite,
    /// The model, with the evaluation's [`FillOptions`]: its raw output, and when
    /// [`FillOptions::cleanup`] is set also the cleaned output of the same samples.
    Model,
}

mib_core::named_enum! {
    Method, "method", Error, |message| Error::Config { what: "evaluation", message };
    Capture => "capture",
    Interpolation => "interp" | "interpolation",
    ZeroVelocity => "zerovel" | "zero-velocity",
    Hermite => "hermite",
    Model => "model",
}

impl Method {
    /// The baseline that fills for this method, `None` for `capture` and `model`.
    fn baseline(self) -> Option<fn(&Motion, &KnownFrames) -> mib_core::Result<Motion>> {
        match self {
            Method::Interpolation => Some(baseline::interpolate),
            Method::ZeroVelocity => Some(baseline::zero_velocity),
            Method::Hermite => Some(baseline::hermite),
            Method::Capture | Method::Model => None,
        }
    }
}

/// The metrics of one method at one gap length.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalResult {
    /// The method's label: its name, and for the model its sampler and steps (`model-ddim50`).
    pub method: String,
    /// The gap (transition) length.
    pub gap: usize,
    /// L2Q, L2P and NPSS.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// Foot skate, floor penetration and boundary pop (absent for a skeleton that is not a
    /// humanoid).
    #[serde(flatten)]
    pub physics: Option<Physics>,
}

/// A method's label in results: its name, and for the model its sampler and steps
/// (`model-ddim50`), its residual gain when not 1 (`model-ddim50-g0.8`), its samples per window
/// when more than 1 (`model-ddim50-s4`), with `-raw` for the output before the clean-up
/// (`model-ddim50-raw`).
fn method_label(method: Method, model: Option<(&Inbetweener, &FillOptions)>, raw: bool) -> String {
    method_label_checked(method, model, raw, false)
}

/// [`method_label`], with `-gauto` in place of the gain where each window's gain came from the
/// gain check.
fn method_label_checked(
    method: Method,
    model: Option<(&Inbetweener, &FillOptions)>,
    raw: bool,
    gain_check: bool,
) -> String {
    match (method, model) {
        (Method::Model, Some((m, opts))) => {
            format!(
                "model-{}{}{}{}{}",
                opts.sampler.name(),
                m.sampler_steps(opts.sampler),
                if gain_check {
                    "-gauto".to_string()
                } else if opts.residual_gain == 1.0 {
                    String::new()
                } else {
                    format!("-g{}", opts.residual_gain)
                },
                if opts.samples == 1 {
                    String::new()
                } else {
                    format!("-s{}", opts.samples)
                },
                if raw { "-raw" } else { "" }
            )
        }
        _ => method.name().to_string(),
    }
}

/// The outputs a method gives on a set of inputs, labelled: one for most methods, two for the
/// model with a clean-up (raw, then cleaned from the same samples).
type Outputs = Vec<(String, Vec<Motion>)>;

/// Splits the model's raw outputs into the rows it reports.
fn model_rows(
    m: &Inbetweener,
    opts: &FillOptions,
    raw: Vec<Motion>,
    clean: &mut dyn FnMut(&mut Motion, usize) -> Result<()>,
) -> Result<Outputs> {
    let mut rows = vec![(method_label(Method::Model, Some((m, opts)), true), raw)];
    if opts.cleanup.is_some() {
        let mut cleaned = rows[0].1.clone();
        for (i, c) in cleaned.iter_mut().enumerate() {
            clean(c, i)?;
        }
        rows.push((method_label(Method::Model, Some((m, opts)), false), cleaned));
    }
    Ok(rows)
}

/// What an evaluation compares on.
#[derive(Debug, Clone, Copy)]
pub struct Evaluation<'a> {
    /// The protocol: its cases (gaps, masks, cropped lengths).
    pub protocol: &'a Protocol,
    /// The windows' skeleton.
    pub skeleton: &'a Skeleton,
    /// L2P normalisation statistics for that skeleton.
    pub stats: &'a PosStats,
    /// The model and its options, for [`Method::Model`].
    pub model: Option<(&'a Inbetweener, &'a FillOptions)>,
    /// Up direction and units of the windows, for the physical measures.
    pub ground: Ground,
}

impl Evaluation<'_> {
    /// Units of work [`Evaluation::run`] reports: one per window, method and case.
    pub fn work(&self, methods: &[Method], windows: usize) -> usize {
        self.protocol.cases.len() * methods.len() * windows
    }

    /// The labels of a method's results (see [`EvalResult::method`]).
    pub fn labels(&self, method: Method) -> Vec<String> {
        match (method, self.model) {
            (Method::Model, Some((_, opts))) if opts.cleanup.is_some() => vec![
                method_label(method, self.model, true),
                method_label(method, self.model, false),
            ],
            (Method::Model, _) => vec![method_label(method, self.model, true)],
            _ => vec![method_label(method, self.model, false)],
        }
    }

    /// Evaluates every method on every case of the protocol over `windows` (canonical windows
    /// of the protocol's length), case by case in protocol order, methods in the order given.
    /// `progress` receives the units of work done so far (of [`Evaluation::work`]).
    pub fn run(
        &self,
        windows: &[Motion],
        methods: &[Method],
        progress: &mut dyn FnMut(usize),
    ) -> Result<Vec<EvalResult>> {
        if let Some((m, _)) = self.model {
            m.check_skeleton(self.skeleton)?;
        }
        let map = HumanoidMap::detect(self.skeleton, None).ok();
        let mut done = 0;
        let mut results = Vec::with_capacity(self.protocol.cases.len() * methods.len());
        for case in &self.protocol.cases {
            let frames = evaluated_frames(&case.known);
            let crops: Vec<Motion> = windows
                .iter()
                .map(|w| w.slice(0..case.frames))
                .collect::<mib_core::Result<_>>()?;
            for &method in methods {
                let outputs: Outputs = match (method, self.model) {
                    (Method::Capture, _) => vec![(method.name().into(), crops.clone())],
                    (Method::Interpolation | Method::ZeroVelocity | Method::Hermite, _) => {
                        let fill = method.baseline().expect("a baseline method");
                        vec![(
                            method.name().into(),
                            crops
                                .iter()
                                .map(|c| fill(c, &case.known))
                                .collect::<mib_core::Result<_>>()?,
                        )]
                    }
                    (Method::Model, Some((m, opts))) => {
                        let masks = vec![case.known.clone(); crops.len()];
                        let base = done;
                        let sampled = FillOptions {
                            cleanup: None,
                            ..opts.clone()
                        };
                        let raw =
                            m.fill_many(&crops, &masks, &sampled, &mut |n| progress(base + n))?;
                        let cleanup = opts.cleanup.unwrap_or_default();
                        model_rows(m, opts, raw, &mut |c, _| {
                            m.clean_up(&Target::Model, c, &case.known, &cleanup)
                                .map(|_| ())
                        })?
                    }
                    (Method::Model, None) => {
                        return Err(Error::Config {
                            what: "evaluation",
                            message: "the model method needs a model".into(),
                        });
                    }
                };
                progress(done);
                for (row, (label, preds)) in outputs.iter().enumerate() {
                    let mut acc = MetricsAccumulator::new();
                    let mut phys = PhysicsAccumulator::new();
                    for (c, p) in crops.iter().zip(preds) {
                        acc.add(self.skeleton, c, p, &frames, self.stats)?;
                        if let Some(map) = &map {
                            phys.add(self.skeleton, map, &self.ground, c, p, &case.known)?;
                        }
                        if row == 0 {
                            done += 1;
                            progress(done);
                        }
                    }
                    results.push(EvalResult {
                        method: label.clone(),
                        gap: case.gap,
                        metrics: acc.finish(),
                        physics: map.as_ref().map(|_| phys.finish()),
                    });
                }
            }
        }
        Ok(results)
    }
}

/// Metrics of one method at one gap length on clips of any humanoid skeleton, computed on the
/// clip's own skeleton over its mapped joints (see [`HumanoidEvaluation`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HumanoidResult {
    /// The method's label (as [`EvalResult::method`]).
    pub method: String,
    /// The gap, seconds.
    pub gap_seconds: f64,
    /// Windows evaluated.
    pub windows: usize,
    /// L2Q over the mapped joints' global quaternions.
    pub l2q: f64,
    /// L2P over the mapped joints' positions, normalised by the statistics of the evaluated
    /// windows' ground truth.
    pub l2p: f64,
    /// Mean joint position error over the mapped joints, as a fraction of body height.
    pub mpjpe: f64,
    /// Foot skate, floor penetration and boundary pop.
    #[serde(flatten)]
    pub physics: Physics,
}

/// Evaluation on clips of any humanoid skeleton at their own frame rate: windows as the seed
/// protocol but measured in seconds — `window` seconds (50 frames' worth at 30 fps) with the gap
/// centred, a new window every `stride` seconds (20 frames' worth) — and metrics on the clip's
/// skeleton:
/// - L2Q: the L2 norm of the difference of the mapped joints' global quaternions, per frame;
/// - L2P: the same over their positions, each dimension normalised by the mean and standard
///   deviation over every frame of the evaluated windows' ground truth (the evaluated set's
///   statistics, as LaFAN1's come from whole training windows), each standard deviation at
///   least 1 % of body height so that a dimension that hardly moves in the evaluated windows
///   (the hips of a clip standing still) does not weigh without bound;
/// - MPJPE: the mean distance between predicted and true joint positions over mapped joints,
///   divided by body height (legs plus hips-to-head along the bones).
///
/// Windows are canonicalised before the metrics: the hips at the last context frame moved to
/// the origin on the floor plane, and the body turned about the vertical to face +X there.
/// The model's character is calibrated on the clip's frames outside the window's gap, as a user's
/// clip with that one gap would be.
#[derive(Debug, Clone)]
pub struct HumanoidEvaluation {
    /// Window length, seconds.
    pub window: f64,
    /// Seconds between window starts.
    pub stride: f64,
    /// The clip's up direction and units, for the physical measures (see
    /// [`Inbetweener::ground`] of the clip's [`Target`]).
    pub ground: Ground,
    /// Choose the model's residual gain for each window with a gain check on the clip
    /// ([`Inbetweener::check_gain`]), from the test windows that do not overlap the window's gap
    /// ([`crate::GainCheck::gain_away_from`]), instead of [`FillOptions::residual_gain`]. The
    /// model's rows are labelled `-gauto`.
    pub gain_check: bool,
}

impl Default for HumanoidEvaluation {
    fn default() -> Self {
        Self {
            window: 50.0 / 30.0,
            stride: 20.0 / 30.0,
            ground: Ground::default(),
            gain_check: false,
        }
    }
}

/// One evaluated window: truth and prediction, canonicalised global poses over mapped joints.
struct WindowPoses {
    /// Mapped joints per frame.
    joints: usize,
    /// Canonicalised truth positions of every frame of the window (for the statistics).
    all_pos: Vec<glam::DVec3>,
    truth_rot: Vec<glam::DQuat>,
    truth_pos: Vec<glam::DVec3>,
    pred_rot: Vec<glam::DQuat>,
    pred_pos: Vec<glam::DVec3>,
}

/// A clip of a humanoid skeleton with the map of its roles: what [`HumanoidEvaluation::run`]
/// measures.
#[derive(Debug, Clone, Copy)]
pub struct MappedClip<'a> {
    /// The clip's skeleton.
    pub skeleton: &'a Skeleton,
    /// The clip's motion, at its own rate.
    pub motion: &'a Motion,
    /// Which joint plays which role.
    pub map: &'a HumanoidMap,
}

/// The windows of one gap length on one clip.
struct GapPlan {
    seconds: f64,
    gap: usize,
    window: usize,
    /// Known frames before the gap.
    ctx: usize,
    starts: Vec<usize>,
}

/// One window of a clip: its first frame, its motion, and its known frames.
struct WindowCase<'a> {
    start: usize,
    motion: &'a Motion,
    known: &'a KnownFrames,
}

/// One row of the results: a method's output (the model's raw and cleaned outputs are two).
struct Row {
    label: String,
    windows: Vec<WindowPoses>,
    physics: PhysicsAccumulator,
}

impl HumanoidEvaluation {
    /// Evaluates `methods` (interp, zerovel, model) at each gap of `gaps_seconds` on `clip`.
    /// Fails if the clip is too short for one window.
    pub fn run(
        &self,
        clip: MappedClip<'_>,
        gaps_seconds: &[f64],
        methods: &[Method],
        model: Option<(&Inbetweener, &FillOptions)>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<HumanoidResult>> {
        let height = mib_core::retarget::body_height(clip.skeleton, clip.map)
            .ok_or_else(|| Error::Fill("the skeleton has no body height".into()))?;
        let plans = self.plan(clip.motion, gaps_seconds)?;
        let total: usize = plans.iter().map(|p| p.starts.len() * methods.len()).sum();
        let mut done = 0;
        // The gain check's character, calibrated once on the whole clip.
        let all = KnownFrames::all(clip.motion.frames());
        let check_target = match model {
            Some((m, _)) if self.gain_check && methods.contains(&Method::Model) => {
                Some(m.target_with_map(clip.skeleton, clip.map.clone(), clip.motion, &all)?)
            }
            _ => None,
        };
        let mut results = Vec::new();
        for plan in plans {
            // The gain check sees the whole clip; each window takes its gain from the test
            // windows away from its own gap.
            let check = match (model, &check_target) {
                (Some((m, opts)), Some(t)) => {
                    Some(m.check_gain(t, clip.motion, &all, plan.seconds, opts)?)
                }
                _ => None,
            };
            let mut rows = self.rows(methods, model);
            for &s in &plan.starts {
                let window = clip.motion.slice(s..s + plan.window)?;
                let known = KnownFrames::from_gaps(plan.window, &[plan.ctx..plan.ctx + plan.gap])?;
                let truth = mib_core::forward_kinematics(clip.skeleton, &window)?;
                let mut row = rows.iter_mut();
                for &method in methods {
                    let case = WindowCase {
                        start: s,
                        motion: &window,
                        known: &known,
                    };
                    let preds = predictions(method, model, clip, &plan, &case, &check)?;
                    for (pred, row) in preds.iter().zip(row.by_ref()) {
                        let pred = mib_core::forward_kinematics(clip.skeleton, pred)?;
                        let dt = clip.motion.frame_time();
                        row.physics
                            .add_poses(clip.map, &self.ground, &truth, &pred, &known, dt)?;
                        row.windows.push(canonical_poses(
                            clip.map,
                            &truth,
                            &pred,
                            plan.ctx - 1,
                            plan.ctx..plan.ctx + plan.gap,
                        ));
                    }
                    done += 1;
                    progress(done, total);
                }
            }
            results.extend(score(&rows, plan.seconds, height)?);
        }
        Ok(results)
    }

    /// The windows of every gap length in `gaps_seconds` on a clip of `motion`'s length and
    /// rate.
    fn plan(&self, motion: &Motion, gaps_seconds: &[f64]) -> Result<Vec<GapPlan>> {
        let dt = motion.frame_time();
        let frames = motion.frames();
        let window = (self.window / dt).round() as usize;
        let stride = (self.stride / dt).round().max(1.0) as usize;
        gaps_seconds
            .iter()
            .map(|&seconds| {
                let gap = (seconds / dt).round().max(1.0) as usize;
                if gap + 2 > window {
                    return Err(Error::Fill(format!(
                        "a {seconds} s gap leaves no context in a {} s window",
                        self.window
                    )));
                }
                if window > frames {
                    return Err(Error::Fill(format!(
                        "the clip has {frames} frames, shorter than one {:.2} s window \
                         ({window} frames)",
                        self.window
                    )));
                }
                Ok(GapPlan {
                    seconds,
                    gap,
                    window,
                    ctx: (window - gap) / 2,
                    starts: (0..=frames - window).step_by(stride).collect(),
                })
            })
            .collect()
    }

    /// The empty rows of `methods`, in order: the model's raw and cleaned outputs are two rows
    /// when the options clean up.
    fn rows(&self, methods: &[Method], model: Option<(&Inbetweener, &FillOptions)>) -> Vec<Row> {
        let label = |method, raw| method_label_checked(method, model, raw, self.gain_check);
        methods
            .iter()
            .flat_map(|&method| match model {
                Some((_, opts)) if opts.cleanup.is_some() && method == Method::Model => {
                    vec![label(method, true), label(method, false)]
                }
                _ => vec![label(method, method == Method::Model)],
            })
            .map(|label| Row {
                label,
                windows: Vec::new(),
                physics: PhysicsAccumulator::new(),
            })
            .collect()
    }
}

/// What `method` gives for the window `case` of `clip`: one motion, or the model's raw and
/// cleaned outputs of the same sample.
fn predictions(
    method: Method,
    model: Option<(&Inbetweener, &FillOptions)>,
    clip: MappedClip<'_>,
    plan: &GapPlan,
    case: &WindowCase<'_>,
    check: &Option<GainCheck>,
) -> Result<Vec<Motion>> {
    let (s, window, known) = (case.start, case.motion, case.known);
    match (method, model) {
        (Method::Capture, _) => Ok(vec![window.clone()]),
        (Method::Interpolation | Method::ZeroVelocity | Method::Hermite, _) => {
            let fill = method.baseline().ok_or_else(|| Error::Config {
                what: "evaluation",
                message: format!("{method} is not a baseline"),
            })?;
            Ok(vec![fill(window, known)?])
        }
        (Method::Model, Some((m, opts))) => {
            // Calibrated on the clip without this gap.
            let gap = s + plan.ctx..s + plan.ctx + plan.gap;
            let clip_known =
                KnownFrames::from_gaps(clip.motion.frames(), std::slice::from_ref(&gap))?;
            let target =
                m.target_with_map(clip.skeleton, clip.map.clone(), clip.motion, &clip_known)?;
            let dt = clip.motion.frame_time();
            let residual_gain = match check {
                Some(c) => c.gain_away_from(gap.start as f64 * dt..gap.end as f64 * dt),
                None => opts.residual_gain,
            };
            let sampled = FillOptions {
                cleanup: None,
                residual_gain,
                ..opts.clone()
            };
            let raw = m.fill(&target, window, known, &sampled)?;
            let rows = model_rows(m, opts, vec![raw], &mut |c, _| {
                let cleanup = opts.cleanup.unwrap_or_default();
                m.clean_up(&target, c, known, &cleanup).map(|_| ())
            })?;
            Ok(rows.into_iter().flat_map(|(_, v)| v).collect())
        }
        (Method::Model, None) => Err(Error::Config {
            what: "evaluation",
            message: "the model method needs a model".into(),
        }),
    }
}

/// The results of every row of one gap length: L2Q, L2P and MPJPE with mib-core's per-frame
/// metrics, L2P normalised by the statistics of the evaluated windows' truth (the same for
/// every row), each standard deviation at least 1 % of body `height`.
fn score(rows: &[Row], seconds: f64, height: f64) -> Result<Vec<HumanoidResult>> {
    let joints = rows
        .first()
        .and_then(|r| r.windows.first())
        .map_or(0, |w| w.joints);
    let mut stats = PosStatsBuilder::new(joints);
    if let Some(first) = rows.first() {
        for wp in &first.windows {
            for frame in wp.all_pos.chunks_exact(joints.max(1)) {
                stats.add_positions(frame)?;
            }
        }
    }
    let std: Vec<f64> = stats
        .finish()
        .std
        .iter()
        .map(|s| s.max(0.01 * height))
        .collect();
    Ok(rows
        .iter()
        .map(|row| {
            let (mut l2q, mut l2p, mut mpjpe, mut n) = (0.0, 0.0, 0.0, 0.0);
            for wp in &row.windows {
                let frames = wp.truth_rot.chunks_exact(joints.max(1)).zip(
                    wp.pred_rot.chunks_exact(joints.max(1)).zip(
                        wp.truth_pos
                            .chunks_exact(joints.max(1))
                            .zip(wp.pred_pos.chunks_exact(joints.max(1))),
                    ),
                );
                for (tr, (pr, (tp, pp))) in frames {
                    l2q += frame_l2q(tr, pr);
                    let (p, distance) = frame_l2p_distance(tp, pp, &std);
                    l2p += p;
                    mpjpe += distance / joints as f64 / height;
                    n += 1.0;
                }
            }
            let n = f64::max(n, 1.0);
            HumanoidResult {
                method: row.label.clone(),
                gap_seconds: seconds,
                windows: row.windows.len(),
                l2q: l2q / n,
                l2p: l2p / n,
                mpjpe: mpjpe / n,
                physics: row.physics.finish(),
            }
        })
        .collect())
}

/// Truth and prediction of the evaluated frames, canonicalised at frame `at` of the truth.
fn canonical_poses(
    map: &HumanoidMap,
    truth: &mib_core::GlobalPoses,
    pred: &mib_core::GlobalPoses,
    at: usize,
    frames: std::ops::Range<usize>,
) -> WindowPoses {
    use glam::{DQuat, DVec3};
    use mib_core::Role;
    let joints: Vec<usize> = Role::ALL.iter().filter_map(|r| map.joint(*r)).collect();
    let p = truth.frame_positions(at);
    let hips = map.joint(Role::Hips).map(|h| p[h]).unwrap_or(DVec3::ZERO);
    let lateral = match (
        map.joint(Role::LeftUpperLeg),
        map.joint(Role::RightUpperLeg),
    ) {
        (Some(l), Some(r)) => p[l] - p[r],
        _ => DVec3::Z,
    };
    let forward = lateral.cross(DVec3::Y);
    let yaw = forward.z.atan2(forward.x);
    // Turn about +Y by `yaw` so that forward points along +X.
    let turn = DQuat::from_rotation_y(yaw);
    let origin = DVec3::new(hips.x, 0.0, hips.z);
    let mut out = WindowPoses {
        joints: joints.len(),
        all_pos: Vec::new(),
        truth_rot: Vec::new(),
        truth_pos: Vec::new(),
        pred_rot: Vec::new(),
        pred_pos: Vec::new(),
    };
    for f in 0..truth.frames() {
        let q = truth.frame_positions(f);
        out.all_pos
            .extend(joints.iter().map(|&j| turn * (q[j] - origin)));
    }
    for f in frames {
        for (g, rot, pos) in [
            (truth, &mut out.truth_rot, &mut out.truth_pos),
            (pred, &mut out.pred_rot, &mut out.pred_pos),
        ] {
            let r = g.frame_rotations(f);
            let q = g.frame_positions(f);
            for &j in &joints {
                rot.push(turn * r[j]);
                pos.push(turn * (q[j] - origin));
            }
        }
    }
    out
}
