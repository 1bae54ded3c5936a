//! Developer tasks for the mib workspace: `cargo xtask <task>`. One file per task; see `--help`.

mod bench_vs_torch;
mod blender_addon;
mod data;
mod golden;
mod parity_full;
mod train;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about = "Developer tasks for mib")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Debug, Subcommand)]
enum Task {
    /// Unpack the Bandai-Namco archive from ../shared/data into data/bandai2 (git-ignored).
    Data {
        /// The archive.
        #[arg(long, default_value = "../shared/data/bandai2-trainval.tar.xz")]
        archive: PathBuf,
        /// Where to unpack (train/ and val/ appear inside).
        #[arg(long, default_value = "data/bandai2")]
        out: PathBuf,
    },
    /// Regenerate tests/golden with the PyTorch reference (needs weights_convert/.venv with torch).
    Golden,
    /// Full-size parity with PyTorch: make the report-size bundle + forward golden in
    /// target/parity-full (needs torch), then compare on both backends.
    ParityFull,
    /// Train the default model from the BVH archive to a bundle (about an hour on a CPU; see
    /// MODEL_CARD.md).
    Train(train::TrainArgs),
    /// Benchmark mib against PyTorch (same bundle, inputs, steps, threads), alternating rounds.
    BenchVsTorch(bench_vs_torch::BenchArgs),
    /// Pack the Blender add-on (integrations/blender/mib_blender) into an installable zip.
    BlenderAddon {
        /// Where to write the zip.
        #[arg(short, long, default_value = blender_addon::DEFAULT_OUT)]
        out: PathBuf,
    },
}

/// The workspace root (xtask lives one level below it).
pub fn workspace_root() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map(PathBuf::from).unwrap_or(manifest)
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    std::env::set_current_dir(workspace_root())?;
    match cli.task {
        Task::Data { archive, out } => data::run(&archive, &out),
        Task::Golden => golden::run(),
        Task::Train(a) => {
            // The task's own options, saved with a run so that `--resume` repeats them.
            let argv: Vec<String> = std::env::args()
                .skip_while(|x| x != "train")
                .skip(1)
                .collect();
            train::train(&a, &argv)
        }
        Task::ParityFull => parity_full::run(),
        Task::BenchVsTorch(a) => bench_vs_torch::run(&a),
        Task::BlenderAddon { out } => blender_addon::run(&out),
    }
}
