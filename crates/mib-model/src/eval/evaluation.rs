//! Evaluating in-betweening methods with L2Q, L2P and NPSS (the LaFAN1 metrics of mib-core) and
//! the physical measures of `mib_core::physics` (foot skate, floor penetration, boundary pop) on
//! a set of windows under an evaluation [`Protocol`]: the captured motion itself (the reference
//! of the physical measures), the interpolation and zero-velocity baselines, and the model —
//! raw and cleaned up, from the same samples. `mib eval` is this module plus file discovery and
//! printing.

use std::fmt;
use std::str::FromStr;

use mib_core::metrics::evaluated_frames;
use mib_core::{
    Ground, HumanoidMap, Metrics, MetricsAccumulator, Motion, Physics, PhysicsAccumulator,
    PosStats, Protocol, Skeleton, baseline,
};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::fill::inbetweener::Inbetweener;
use crate::fill::options::FillOptions;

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

impl Method {
    /// The name used on command lines and in results: `capture`, `interp`, `zerovel`,
    /// `hermite`, `model`.
    pub fn name(self) -> &'static str {
        match self {
            Method::Capture => "capture",
            Method::Interpolation => "interp",
            Method::ZeroVelocity => "zerovel",
            Method::Hermite => "hermite",
            Method::Model => "model",
        }
    }
}

impl Method {
    /// The baseline that fills for this method, `None` for `capture` and `model`.
    fn baseline(self) -> Option<fn(&Motion, &mib_core::KnownFrames) -> mib_core::Result<Motion>> {
        match self {
            Method::Interpolation => Some(baseline::interpolate),
            Method::ZeroVelocity => Some(baseline::zero_velocity),
            Method::Hermite => Some(baseline::hermite),
            Method::Capture | Method::Model => None,
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = Error;

    /// `capture`, `interp` (or `interpolation`), `zerovel` (or `zero-velocity`), `hermite`,
    /// `model`.
    fn from_str(s: &str) -> Result<Self> {
        match s.trim() {
            "capture" => Ok(Method::Capture),
            "interp" | "interpolation" => Ok(Method::Interpolation),
            "zerovel" | "zero-velocity" => Ok(Method::ZeroVelocity),
            "hermite" => Ok(Method::Hermite),
            "model" => Ok(Method::Model),
            other => Err(Error::Config {
                what: "evaluation",
                message: format!(
                    "unknown method {other:?} (expected capture, interp, zerovel, hermite or model)"
                ),
            }),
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
                            m.clean_up(c, &case.known, &cleanup).map(|_| ())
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
    /// [`Inbetweener::character_ground`]).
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
    /// Canonicalised truth positions of every frame of the window (for the statistics).
    all_pos: Vec<glam::DVec3>,
    truth_rot: Vec<glam::DQuat>,
    truth_pos: Vec<glam::DVec3>,
    pred_rot: Vec<glam::DQuat>,
    pred_pos: Vec<glam::DVec3>,
}

impl HumanoidEvaluation {
    /// Evaluates `methods` (interp, zerovel, model) at each gap of `gaps_seconds` on one clip
    /// (`skeleton`, `motion`) mapped by `map`. Fails if the clip is too short for one window.
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &self,
        skeleton: &Skeleton,
        motion: &Motion,
        map: &HumanoidMap,
        gaps_seconds: &[f64],
        methods: &[Method],
        model: Option<(&Inbetweener, &FillOptions)>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<HumanoidResult>> {
        use mib_core::KnownFrames;
        let dt = motion.frame_time();
        let frames = motion.frames();
        let win = (self.window / dt).round() as usize;
        let stride = (self.stride / dt).round().max(1.0) as usize;
        let height = mib_core::retarget::body_height(skeleton, map)
            .ok_or_else(|| Error::Fill("the skeleton has no body height".into()))?;
        let joints: Vec<usize> = mib_core::Role::ALL
            .iter()
            .filter_map(|r| map.joint(*r))
            .collect();
        let mut results = Vec::new();
        let mut plan = Vec::new();
        for &gs in gaps_seconds {
            let gap = (gs / dt).round().max(1.0) as usize;
            if gap + 2 > win {
                return Err(Error::Fill(format!(
                    "a {gs} s gap leaves no context in a {} s window",
                    self.window
                )));
            }
            if win > frames {
                return Err(Error::Fill(format!(
                    "the clip has {frames} frames, shorter than one {:.2} s window ({win} frames)",
                    self.window
                )));
            }
            let ctx = (win - gap) / 2;
            let starts: Vec<usize> = (0..=frames - win).step_by(stride).collect();
            plan.push((gs, gap, win, ctx, starts));
        }
        let total: usize = plan.iter().map(|p| p.4.len() * methods.len()).sum();
        let mut done = 0;
        // One row per label: the model's raw and cleaned outputs are two rows.
        let label =
            |method: Method, raw: bool| method_label_checked(method, model, raw, self.gain_check);
        let labels: Vec<(usize, String)> = methods
            .iter()
            .enumerate()
            .flat_map(|(mi, &method)| {
                let ev = match model {
                    Some((_, opts)) if opts.cleanup.is_some() && method == Method::Model => {
                        vec![label(method, true), label(method, false)]
                    }
                    _ => vec![label(method, method == Method::Model)],
                };
                ev.into_iter().map(move |l| (mi, l))
            })
            .collect();
        // The gain check's character, calibrated once on the whole clip.
        let check_character = match model {
            Some(_) if self.gain_check && methods.contains(&Method::Model) => {
                let all = KnownFrames::all(frames);
                let ch = crate::fill::character::Character::with_map(
                    skeleton,
                    map.clone(),
                    motion,
                    &all,
                )?;
                Some((ch, all))
            }
            _ => None,
        };
        for (gs, gap, w, ctx, starts) in plan {
            // The gain check sees the whole clip; each window takes its gain from the test
            // windows away from its own gap.
            let check = match (model, &check_character) {
                (Some((m, opts)), Some((ch, all))) => {
                    Some(m.check_gain(ch, motion, all, gs, opts)?)
                }
                _ => None,
            };
            let mut per_method: Vec<Vec<WindowPoses>> =
                (0..labels.len()).map(|_| Vec::new()).collect();
            let mut physics: Vec<PhysicsAccumulator> = (0..labels.len())
                .map(|_| PhysicsAccumulator::new())
                .collect();
            for &s in &starts {
                let window = motion.slice(s..s + w)?;
                let known = KnownFrames::from_gaps(w, &[ctx..ctx + gap])?;
                let truth_g = mib_core::forward_kinematics(skeleton, &window)?;
                let mut row = 0;
                for &method in methods {
                    let preds: Vec<Motion> = match (method, model) {
                        (Method::Capture, _) => vec![window.clone()],
                        (Method::Interpolation | Method::ZeroVelocity | Method::Hermite, _) => {
                            let fill = method.baseline().expect("a baseline method");
                            vec![fill(&window, &known)?]
                        }
                        (Method::Model, Some((m, opts))) => {
                            // Calibrated on the clip without this gap.
                            let clip_known =
                                KnownFrames::from_gaps(frames, &[s + ctx..s + ctx + gap])?;
                            let ch = crate::fill::character::Character::with_map(
                                skeleton,
                                map.clone(),
                                motion,
                                &clip_known,
                            )?;
                            let residual_gain = match &check {
                                Some(c) => c.gain_away_from(
                                    (s + ctx) as f64 * dt..(s + ctx + gap) as f64 * dt,
                                ),
                                None => opts.residual_gain,
                            };
                            let sampled = FillOptions {
                                cleanup: None,
                                residual_gain,
                                ..opts.clone()
                            };
                            let raw =
                                m.fill_character(&ch, &window, &known, &sampled, &mut |_| {})?;
                            model_rows(m, opts, vec![raw], &mut |c, _| {
                                let cleanup = opts.cleanup.unwrap_or_default();
                                m.clean_up_character(&ch, c, &known, &cleanup).map(|_| ())
                            })?
                            .into_iter()
                            .map(|(_, v)| v.into_iter().next().expect("one window"))
                            .collect()
                        }
                        (Method::Model, None) => {
                            return Err(Error::Config {
                                what: "evaluation",
                                message: "the model method needs a model".into(),
                            });
                        }
                    };
                    for pred in preds {
                        let pred_g = mib_core::forward_kinematics(skeleton, &pred)?;
                        physics[row].add_poses(map, &self.ground, &truth_g, &pred_g, &known, dt)?;
                        per_method[row].push(canonical_poses(
                            map,
                            &joints,
                            &truth_g,
                            &pred_g,
                            ctx - 1,
                            ctx..ctx + gap,
                        ));
                        row += 1;
                    }
                    done += 1;
                    progress(done, total);
                }
            }
            // Statistics of the evaluated set: the truth of every window (same for all methods).
            let dims = joints.len() * 3;
            let mut mean = vec![0.0; dims];
            let mut sq = vec![0.0; dims];
            let mut count: f64 = 0.0;
            if let Some(first) = per_method.first() {
                for wp in first {
                    for fr in wp.all_pos.chunks(joints.len()) {
                        for (k, p) in fr.iter().enumerate() {
                            for a in 0..3 {
                                mean[k * 3 + a] += p[a];
                                sq[k * 3 + a] += p[a] * p[a];
                            }
                        }
                        count += 1.0;
                    }
                }
            }
            let std: Vec<f64> = (0..dims)
                .map(|d| {
                    let m = mean[d] / count.max(1.0);
                    let v = (sq[d] / count.max(1.0) - m * m).max(0.0).sqrt();
                    v.max(0.01 * height)
                })
                .collect();
            for (mi, (_, label)) in labels.iter().enumerate() {
                let (mut l2q, mut l2p, mut mpjpe, mut n) = (0.0, 0.0, 0.0, 0.0);
                for wp in &per_method[mi] {
                    let nj = joints.len();
                    for f in 0..wp.truth_rot.len() / nj {
                        let r = f * nj..(f + 1) * nj;
                        let dq: f64 = wp.truth_rot[r.clone()]
                            .iter()
                            .zip(&wp.pred_rot[r.clone()])
                            .map(|(a, b)| (*a - *b).length_squared())
                            .sum();
                        l2q += dq.sqrt();
                        let mut dp = 0.0;
                        let mut e = 0.0;
                        for (k, (a, b)) in wp.truth_pos[r.clone()]
                            .iter()
                            .zip(&wp.pred_pos[r])
                            .enumerate()
                        {
                            for ax in 0..3 {
                                dp += ((a[ax] - b[ax]) / std[k * 3 + ax]).powi(2);
                            }
                            e += a.distance(*b);
                        }
                        l2p += dp.sqrt();
                        mpjpe += e / nj as f64 / height;
                        n += 1.0;
                    }
                }
                let n = f64::max(n, 1.0);
                results.push(HumanoidResult {
                    method: label.clone(),
                    gap_seconds: gs,
                    windows: per_method[mi].len(),
                    l2q: l2q / n,
                    l2p: l2p / n,
                    mpjpe: mpjpe / n,
                    physics: physics[mi].finish(),
                });
            }
        }
        Ok(results)
    }
}

/// Truth and prediction of the evaluated frames, canonicalised at frame `at` of the truth.
fn canonical_poses(
    map: &HumanoidMap,
    joints: &[usize],
    truth: &mib_core::GlobalPoses,
    pred: &mib_core::GlobalPoses,
    at: usize,
    frames: std::ops::Range<usize>,
) -> WindowPoses {
    use glam::{DQuat, DVec3};
    use mib_core::Role;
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
            for &j in joints {
                rot.push(turn * r[j]);
                pos.push(turn * (q[j] - origin));
            }
        }
    }
    out
}
