//! Evaluating in-betweening methods with L2Q, L2P and NPSS (the LaFAN1 metrics of mib-core) on a
//! set of windows under an evaluation [`Protocol`]: the interpolation and zero-velocity
//! baselines and the model. `mib eval` is this module plus file discovery and printing.

use std::fmt;
use std::str::FromStr;

use mib_core::metrics::evaluated_frames;
use mib_core::{Metrics, MetricsAccumulator, Motion, PosStats, Protocol, Skeleton, baseline};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::inbetweener::{FillOptions, Inbetweener};

/// A method under evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Method {
    /// Linear interpolation of translations, slerp of rotations ([`baseline::interpolate`]).
    Interpolation,
    /// The last known frame held ([`baseline::zero_velocity`]).
    ZeroVelocity,
    /// The model, with the evaluation's [`FillOptions`].
    Model,
}

impl Method {
    /// The name used on command lines and in results: `interp`, `zerovel`, `model`.
    pub fn name(self) -> &'static str {
        match self {
            Method::Interpolation => "interp",
            Method::ZeroVelocity => "zerovel",
            Method::Model => "model",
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

    /// `interp` (or `interpolation`), `zerovel` (or `zero-velocity`), `model`.
    fn from_str(s: &str) -> Result<Self> {
        match s.trim() {
            "interp" | "interpolation" => Ok(Method::Interpolation),
            "zerovel" | "zero-velocity" => Ok(Method::ZeroVelocity),
            "model" => Ok(Method::Model),
            other => Err(Error::Config {
                what: "evaluation",
                message: format!("unknown method {other:?} (expected interp, zerovel or model)"),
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
}

/// A method's label in results: its name, and for the model its sampler and steps
/// (`model-ddim50`).
fn method_label(method: Method, model: Option<(&Inbetweener, &FillOptions)>) -> String {
    match (method, model) {
        (Method::Model, Some((m, opts))) => {
            format!(
                "model-{}{}",
                opts.sampler.name(),
                m.sampler_steps(opts.sampler)
            )
        }
        _ => method.name().to_string(),
    }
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
}

impl Evaluation<'_> {
    /// Units of work [`Evaluation::run`] reports: one per window, method and case.
    pub fn work(&self, methods: &[Method], windows: usize) -> usize {
        self.protocol.cases.len() * methods.len() * windows
    }

    /// The label of a method's results (see [`EvalResult::method`]).
    pub fn label(&self, method: Method) -> String {
        method_label(method, self.model)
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
        let mut done = 0;
        let mut results = Vec::with_capacity(self.protocol.cases.len() * methods.len());
        for case in &self.protocol.cases {
            let frames = evaluated_frames(&case.known);
            let crops: Vec<Motion> = windows
                .iter()
                .map(|w| w.slice(0..case.frames))
                .collect::<mib_core::Result<_>>()?;
            for &method in methods {
                let preds: Vec<Motion> = match (method, self.model) {
                    (Method::Interpolation, _) => crops
                        .iter()
                        .map(|c| baseline::interpolate(c, &case.known))
                        .collect::<mib_core::Result<_>>()?,
                    (Method::ZeroVelocity, _) => crops
                        .iter()
                        .map(|c| baseline::zero_velocity(c, &case.known))
                        .collect::<mib_core::Result<_>>()?,
                    (Method::Model, Some((m, opts))) => {
                        let masks = vec![case.known.clone(); crops.len()];
                        let base = done;
                        m.fill_many(&crops, &masks, opts, &mut |n| progress(base + n))?
                    }
                    (Method::Model, None) => {
                        return Err(Error::Config {
                            what: "evaluation",
                            message: "the model method needs a model".into(),
                        });
                    }
                };
                progress(done);
                let mut acc = MetricsAccumulator::new();
                for (c, p) in crops.iter().zip(&preds) {
                    acc.add(self.skeleton, c, p, &frames, self.stats)?;
                    done += 1;
                    progress(done);
                }
                results.push(EvalResult {
                    method: self.label(method),
                    gap: case.gap,
                    metrics: acc.finish(),
                });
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
}

impl Default for HumanoidEvaluation {
    fn default() -> Self {
        Self {
            window: 50.0 / 30.0,
            stride: 20.0 / 30.0,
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
        map: &mib_core::HumanoidMap,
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
        for (gs, gap, w, ctx, starts) in plan {
            let mut per_method: Vec<Vec<WindowPoses>> =
                (0..methods.len()).map(|_| Vec::new()).collect();
            for &s in &starts {
                let window = motion.slice(s..s + w)?;
                let known = KnownFrames::from_gaps(w, &[ctx..ctx + gap])?;
                let truth_g = mib_core::forward_kinematics(skeleton, &window)?;
                for (mi, &method) in methods.iter().enumerate() {
                    let pred = match (method, model) {
                        (Method::Interpolation, _) => baseline::interpolate(&window, &known)?,
                        (Method::ZeroVelocity, _) => baseline::zero_velocity(&window, &known)?,
                        (Method::Model, Some((m, opts))) => {
                            // Calibrated on the clip without this gap.
                            let clip_known =
                                KnownFrames::from_gaps(frames, &[s + ctx..s + ctx + gap])?;
                            let ch = crate::Character::with_map(
                                skeleton,
                                map.clone(),
                                motion,
                                &clip_known,
                            )?;
                            m.fill_character(&ch, &window, &known, opts, &mut |_| {})?
                        }
                        (Method::Model, None) => {
                            return Err(Error::Config {
                                what: "evaluation",
                                message: "the model method needs a model".into(),
                            });
                        }
                    };
                    let pred_g = mib_core::forward_kinematics(skeleton, &pred)?;
                    per_method[mi].push(canonical_poses(
                        map,
                        &joints,
                        &truth_g,
                        &pred_g,
                        ctx - 1,
                        ctx..ctx + gap,
                    ));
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
            for (mi, &method) in methods.iter().enumerate() {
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
                    method: method_label(method, model),
                    gap_seconds: gs,
                    windows: per_method[mi].len(),
                    l2q: l2q / n,
                    l2p: l2p / n,
                    mpjpe: mpjpe / n,
                });
            }
        }
        Ok(results)
    }
}

/// Truth and prediction of the evaluated frames, canonicalised at frame `at` of the truth.
fn canonical_poses(
    map: &mib_core::HumanoidMap,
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
