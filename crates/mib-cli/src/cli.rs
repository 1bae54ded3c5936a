//! Command-line definitions (clap); no logic lives here.

use clap::{Args, Parser, Subcommand};
use mib_core::ProtocolKind;
use mib_model::{Backend, FillOptions, Kernels, Method, RootSource, SamplerKind};
use std::path::PathBuf;

/// mib fills the missing frames between an animator's keyframes with a diffusion model.
#[derive(Debug, Parser)]
#[command(name = "mib", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate the missing frames of a BVH clip (no arguments: a demo on the bundled sample clip).
    Fill(FillArgs),
    /// Describe BVH files: joints, frames, frame rate, channel layout, root trajectory extent.
    Info(InfoArgs),
    /// Turn BVH clips into training tensors (.safetensors) for weights_convert/train.py.
    Export(ExportArgs),
    /// Evaluate methods with L2Q, L2P and NPSS on a set of clips (seed or LaFAN1 protocol).
    Eval(EvalArgs),
    /// Measure a model bundle's humanoid calibration on clips of its own skeleton (its training
    /// split) and write the bundle with it; a bundle needs one to fill other skeletons.
    Calibrate(CalibrateArgs),
}

/// `mib calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// BVH files, or directories searched recursively for *.bvh, on the model's skeleton.
    #[arg(required = true, value_name = "PATH")]
    pub inputs: Vec<PathBuf>,
    /// Model bundle to calibrate [default: the embedded default model].
    #[arg(long, value_name = "BUNDLE")]
    pub model: Option<PathBuf>,
    /// Output bundle (.mib.safetensors): the same tensors, metadata with `humanoid`.
    #[arg(short, long, value_name = "OUT")]
    pub output: PathBuf,
    /// Overwrite the output file if it exists.
    #[arg(long)]
    pub force: bool,
}

/// How a clip's skeleton is mapped onto the model's (shared by fill, eval and info).
#[derive(Debug, Args, Clone, Default)]
pub struct HumanoidArgs {
    /// JSON file overriding the detected humanoid map: role names to joint names, e.g.
    /// {"left_upper_leg": "thigh_l", "spine": null}. `mib info --humanoid` prints the roles.
    #[arg(long, value_name = "FILE")]
    pub joint_map: Option<PathBuf>,
}

/// `mib fill`.
#[derive(Debug, Args)]
#[command(
    after_help = "Frame numbers are 0-based, and a range A..B means frames A to B, both included \
(the same in every mib file and message). A gap must keep the clip's first and last frames \
(--any-gap lifts the rule). A gap longer than the model's (1 s for the default model) is filled in \
overlapping pieces of its window, the trajectory planned between the keys, with a note. Without \
INPUT, mib fills a 15-frame gap in the middle of the bundled sample clip (Bandai-Namco-2, CC BY-NC \
4.0)."
)]
pub struct FillArgs {
    /// The BVH clip to fill [default: the bundled sample clip].
    #[arg(value_name = "IN.bvh")]
    pub input: Option<PathBuf>,
    /// Output BVH; a sidecar OUT.bvh.mask.json records which frames were generated.
    #[arg(short, long, value_name = "OUT.bvh", default_value = "filled.bvh")]
    pub output: PathBuf,
    /// Frames to generate, A..B with both ends included (repeatable).
    #[arg(long = "gap", value_name = "A..B", conflicts_with = "keyframes")]
    pub gaps: Vec<String>,
    /// Keep only these frames and generate the rest: comma-separated frames or A..B ranges.
    #[arg(long, value_name = "LIST")]
    pub keyframes: Option<String>,
    /// How the model runs.
    #[command(flatten)]
    pub model: ModelArgs,
    /// How the clip's skeleton maps onto the model's.
    #[command(flatten)]
    pub map: HumanoidArgs,
    /// Print a machine-readable JSON summary on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    /// Overwrite OUT.bvh if it exists.
    #[arg(long)]
    pub force: bool,
}

/// `mib info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// BVH files to describe.
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Print JSON (an array, one object per file) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also print the humanoid map: which joint plays which role (hips, spine, arms, legs...),
    /// and the longest gap the default model was trained for at the clip's frame rate.
    #[arg(long)]
    pub humanoid: bool,
    /// Joint map for --humanoid.
    #[command(flatten)]
    pub map: HumanoidArgs,
}

/// `mib export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// BVH files, or directories searched recursively for *.bvh.
    #[arg(required = true, value_name = "DIR_OR_FILES")]
    pub inputs: Vec<PathBuf>,
    /// Output .safetensors file.
    #[arg(short, long, value_name = "OUT.safetensors")]
    pub output: PathBuf,
    /// Frames per window.
    #[arg(long, default_value_t = mib_model::export::DEFAULT_WINDOW)]
    pub window: usize,
    /// Frames between window starts.
    #[arg(long, default_value_t = mib_model::export::DEFAULT_OFFSET)]
    pub offset: usize,
    /// Give each clip too short for one window one window, padded by holding its first and last
    /// frames as `mib fill` pads a short clip [default: such clips are skipped].
    #[arg(long)]
    pub pad_short: bool,
    /// Frame of each window at which the character is turned to face +X.
    #[arg(long, default_value_t = 9)]
    pub facing_frame: usize,
    /// Joint (name) that carries the trajectory [default: first joint whose rotation varies].
    #[arg(long, value_name = "JOINT")]
    pub trajectory_joint: Option<String>,
    /// Local forward axis of the trajectory joint, "x,y,z" [default: +Y for joint 0, else +Z].
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3)]
    pub forward_axis: Option<[f64; 3]>,
    /// Retarget every clip onto a model's skeleton at the model's frame rate first, as `mib
    /// fill` does: clips of any humanoid rig and rate become training data for that model. The
    /// trajectory joint and forward axis are then the model's.
    #[arg(long)]
    pub retarget: bool,
    /// With --retarget: the model bundle whose skeleton and rate the clips take [default: the
    /// embedded default model].
    #[arg(long, value_name = "BUNDLE", requires = "retarget")]
    pub model: Option<PathBuf>,
    #[command(flatten)]
    pub map: HumanoidArgs,
    /// Overwrite the output file if it exists.
    #[arg(long)]
    pub force: bool,
}

/// `mib eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// BVH files, or directories searched recursively for *.bvh (for example the val split).
    #[arg(required = true, value_name = "DIR_OR_FILES")]
    pub inputs: Vec<PathBuf>,
    /// Evaluation protocol: seed (50/20, centred gaps), lafan1 (65/40, 10 context frames) or long
    /// (120/40, centred gaps up to 90 frames).
    #[arg(long, default_value_t = ProtocolKind::Seed)]
    pub protocol: ProtocolKind,
    /// Gap (transition) lengths, comma-separated [default: 5,10,15 for seed; 5,15,30,45 for lafan1;
    /// 30,45,60,90 for long].
    #[arg(long, value_delimiter = ',')]
    pub gaps: Option<Vec<usize>>,
    /// Methods, comma-separated: capture (the captured motion: the reference of the physical
    /// measures), interp, zerovel, hermite (interpolation whose rotations carry the keys'
    /// angular velocity on), model (the model runs with --sampler/--steps and gives two rows,
    /// -raw before the clean-up and cleaned, unless --cleanup none).
    #[arg(long, value_delimiter = ',', default_value = "capture,interp,zerovel")]
    pub methods: Vec<Method>,
    /// L2P statistics: an export .safetensors, a model bundle, or a JSON {"pos_mean", "pos_std"}
    /// [default: the model bundle's, from its training split].
    #[arg(long, value_name = "FILE", conflicts_with = "stats_from")]
    pub stats: Option<PathBuf>,
    /// Compute L2P statistics from these training clips (50-frame windows every 20 frames).
    #[arg(long, value_name = "DIR")]
    pub stats_from: Option<PathBuf>,
    /// How the "model" method runs.
    #[command(flatten)]
    pub model: ModelArgs,
    /// How clips on other skeletons map onto the model's.
    #[command(flatten)]
    pub map: HumanoidArgs,
    /// Evaluate at each clip's own skeleton and frame rate with gaps in seconds (comma-separated;
    /// the default, with 0.5,1.0, when the model runs on clips of another skeleton): windows of
    /// 5/3 s (50 frames at 30 fps) with the gap centred, one every 2/3 s, L2Q and L2P over the mapped joints (L2P
    /// normalised by the evaluated windows) and the mean joint position error per body height.
    #[arg(long, value_name = "SECONDS", value_delimiter = ',')]
    pub seconds: Option<Vec<f64>>,
    /// Evaluate only every K-th window (a spread-out subset for slow methods such as DDPM).
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub every: usize,
    /// Evaluate only the first N windows (after --every).
    #[arg(long)]
    pub limit: Option<usize>,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Joint (name) that carries the trajectory [default: first joint whose rotation varies].
    #[arg(long, value_name = "JOINT")]
    pub trajectory_joint: Option<String>,
    /// Local forward axis of the trajectory joint, "x,y,z" [default: +Y for joint 0, else +Z].
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3)]
    pub forward_axis: Option<[f64; 3]>,
}

/// The model options of `fill` and `eval`. Defaults are the library's ([`FillOptions`]).
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// Model bundle (.mib.safetensors) [default: the embedded default model].
    #[arg(long, value_name = "BUNDLE")]
    pub model: Option<PathBuf>,
    /// Sampler: ddim (deterministic, fast; ddimN for N steps) or ddpm (the report's sampler, every
    /// step of the schedule).
    #[arg(long, value_name = "SAMPLER", default_value_t = FillOptions::default().sampler)]
    pub sampler: SamplerKind,
    /// DDIM steps (network evaluations), instead of the sampler's; DDPM always runs every step.
    #[arg(long, value_name = "N")]
    pub steps: Option<usize>,
    /// Seed of the sampler's noise; the same seed gives the same output.
    #[arg(long, default_value_t = FillOptions::default().seed)]
    pub seed: u64,
    /// Source of the root trajectory on generated frames: lstm (the model's), interp, or auto
    /// (lstm when the model has one).
    #[arg(long, default_value_t = FillOptions::default().root)]
    pub root: RootSource,
    /// burn CPU backend: flex or ndarray.
    #[arg(long, default_value_t = FillOptions::default().backend)]
    pub backend: Backend,
    /// Implementation of the networks' layers: mib (fused CPU kernels, fast) or burn (burn's own
    /// tensor ops, the reference). Same results within float rounding.
    #[arg(long, default_value_t = FillOptions::default().kernels)]
    pub kernels: Kernels,
    /// Also accept gaps touching the clip's first or last frame (extrapolated from one side,
    /// outside what the model was trained for). Gaps longer than the model's are filled without
    /// it, in overlapping pieces.
    #[arg(long)]
    pub any_gap: bool,
    /// Share of the model's departure from its base (interpolation, or the Hermite base for a
    /// model trained on it) that is kept, 0 to 1 (1: the model as trained; lower guides the
    /// sampler toward the base, adding less motion than the model would where the keyframes do
    /// not call for it). Given, it is used as it is, with no gain check (default: 1, or what
    /// the gain check chooses).
    #[arg(long, value_name = "G")]
    pub residual_gain: Option<f32>,
    /// Choose the residual gain on the clip itself: test gaps hidden in its known frames are
    /// filled with the base alone, half the model's departure from it and the whole, and the
    /// one nearest the clip's own poses there fills the real gaps (`mib eval` takes each
    /// window's gain from the test windows away from its gap). auto: on a rig other than the
    /// model's own, where the network may know the motion less well than its base does.
    #[arg(long, value_enum, default_value_t = GainCheck::Auto)]
    pub gain_check: GainCheck,
    /// Samples drawn per window, each from its own noise, and averaged into one fill (1 to 64).
    /// More samples lie nearer the mean motion the keyframes call for; the network runs on that
    /// many times the windows.
    #[arg(long, value_name = "S", default_value_t = FillOptions::default().samples)]
    pub samples: usize,
    /// Clean-up after sampling: feet (pin feet in contact with leg IK, keep them above the
    /// floor, continue the keyframes' velocities) or none (the model's raw output).
    #[arg(long, value_enum, default_value_t = Cleanup::Feet)]
    pub cleanup: Cleanup,
}

/// `--gain-check` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GainCheck {
    /// On clips retargeted from another rig; off on the model's own skeleton.
    Auto,
    /// On every clip.
    On,
    /// Never: the residual gain is --residual-gain (default 1).
    Off,
}

impl ModelArgs {
    /// Whether a fill of a clip (`retargeted` from another rig, or on the model's skeleton)
    /// runs the gain check.
    pub fn checks_gain(&self, retargeted: bool) -> bool {
        self.residual_gain.is_none()
            && match self.gain_check {
                GainCheck::Auto => retargeted,
                GainCheck::On => true,
                GainCheck::Off => false,
            }
    }
}

/// `--cleanup` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Cleanup {
    /// The feet clean-up (mib_core::cleanup).
    Feet,
    /// The model's raw output.
    None,
}

fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .map_err(|_| format!("'{x}' is not a number"))
        })
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, z] if (x * x + y * y + z * z) > 0.0 => Ok([*x, *y, *z]),
        _ => Err("expected three numbers, not all zero, like 0,0,1".into()),
    }
}
