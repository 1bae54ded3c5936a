//! Command-line definitions (clap); no logic lives here.

use clap::{Args, Parser, Subcommand};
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
    /// Describe BVH files: joints, frames, frame rate, channel layout, root trajectory extent.
    Info(InfoArgs),
    /// Turn BVH clips into training tensors (.safetensors) for weights_convert/train.py.
    Export(ExportArgs),
    /// Evaluate methods with L2Q, L2P and NPSS on a set of clips (seed or LaFAN1 protocol).
    Eval(EvalArgs),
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
    #[arg(long, default_value_t = 50)]
    pub window: usize,
    /// Frames between window starts.
    #[arg(long, default_value_t = 20)]
    pub offset: usize,
    /// Frame of each window at which the character is turned to face +X.
    #[arg(long, default_value_t = 9)]
    pub facing_frame: usize,
    /// Joint (name) that carries the trajectory [default: first joint whose rotation varies].
    #[arg(long, value_name = "JOINT")]
    pub trajectory_joint: Option<String>,
    /// Local forward axis of the trajectory joint, "x,y,z" [default: +Y for joint 0, else +Z].
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3)]
    pub forward_axis: Option<[f64; 3]>,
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
    /// Evaluation protocol: seed (50/20, centred gaps) or lafan1 (65/40, 10 context frames).
    #[arg(long, default_value = "seed")]
    pub protocol: String,
    /// Gap (transition) lengths, comma-separated [default: 5,10,15 for seed; 5,15,30,45 for lafan1].
    #[arg(long, value_delimiter = ',')]
    pub gaps: Option<Vec<usize>>,
    /// Methods, comma-separated: interp, zerovel, model.
    #[arg(long, value_delimiter = ',', default_value = "interp,zerovel")]
    pub methods: Vec<String>,
    /// L2P statistics: an export .safetensors, a model bundle, or a JSON {"pos_mean", "pos_std"}.
    #[arg(long, value_name = "FILE", conflicts_with = "stats_from")]
    pub stats: Option<PathBuf>,
    /// Compute L2P statistics from these training clips (50-frame windows every 20 frames).
    #[arg(long, value_name = "DIR")]
    pub stats_from: Option<PathBuf>,
    /// Evaluate only the first N windows.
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
