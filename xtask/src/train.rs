//! `cargo xtask train`: a model from the BVH archive to a bundle, in one command. Steps: unpack
//! the archive (`xtask data`), `mib export` the train and val splits, train the position LSTM then
//! the rotation UNet with `weights_convert/train.py` (the recipes of MODEL_CARD.md: `v1`, the
//! embedded default model, or `v2`, 128-frame windows for gaps up to 90 frames with mirroring,
//! time warping and holds), measure the humanoid calibration (`mib calibrate`) and with
//! `--install` copy the bundle to `crates/mib-model/assets/default.mib.safetensors`.
//! `--leave-out` drops the clips of some actions from training, for the leave-actions-out
//! evaluation. Re-running resumes from the checkpoints in the run directory.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The training recipes of MODEL_CARD.md.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Recipe {
    /// The embedded default model: 50-frame windows, gaps 1–30, UNet 96/192/384.
    V1,
    /// Long gaps: 128-frame windows (short clips padded), gaps 1–90, UNet 64/128/256/256 (its
    /// receptive field covers the window), mirroring, time warping and holds.
    V2,
}

/// Options of the training task.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Run directory (checkpoints, logs, the bundle).
    #[arg(long, default_value = "runs/default")]
    pub run_dir: PathBuf,
    /// Recipe.
    #[arg(long, value_enum, default_value_t = Recipe::V1)]
    pub recipe: Recipe,
    /// Minutes of UNet training [default: v1 44, v2 90].
    #[arg(long)]
    pub unet_minutes: Option<f64>,
    /// Minutes of LSTM training [default: v1 6, v2 25].
    #[arg(long)]
    pub lstm_minutes: Option<f64>,
    /// Leave the clips whose names contain one of these words (comma-separated, e.g.
    /// `wave-,raise-up-both-hands`) out of training, to evaluate on actions never seen.
    #[arg(long, value_name = "WORDS")]
    pub leave_out: Option<String>,
    /// Torch device (cpu, cuda).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Torch threads (the shipped model used 1, next to parallel builds).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Copy the resulting bundle over the embedded default model.
    #[arg(long)]
    pub install: bool,
}

fn run(cmd: &mut Command) -> Result<()> {
    eprintln!("+ {cmd:?}");
    let status = cmd.status().with_context(|| format!("running {cmd:?}"))?;
    if !status.success() {
        bail!("{cmd:?} failed ({status})");
    }
    Ok(())
}

/// Runs the pipeline.
pub fn train(args: &TrainArgs) -> Result<()> {
    let python = Path::new("weights_convert/.venv/bin/python");
    if !python.exists() {
        bail!(
            "{} not found: python3 -m venv weights_convert/.venv && weights_convert/.venv/bin/pip install -r weights_convert/requirements.txt",
            python.display()
        );
    }
    crate::data::run(
        Path::new("../shared/data/bandai2-trainval.tar.xz"),
        Path::new("data/bandai2"),
    )?;
    run(Command::new("cargo").args(["build", "--release", "-p", "mib-cli"]))?;
    let v2 = args.recipe == Recipe::V2;
    let exports = Path::new("target/train-data");
    std::fs::create_dir_all(exports)?;
    let suffix = if v2 { "-128" } else { "" };
    let export = |split: &str| exports.join(format!("{split}{suffix}.safetensors"));
    for split in ["train", "val"] {
        let out = export(split);
        if !out.exists() {
            let mut c = Command::new("target/release/mib");
            c.arg("export")
                .arg(format!("data/bandai2/{split}"))
                .arg("-o")
                .arg(&out);
            if v2 {
                c.args(["--window", "128", "--pad-short"]);
            }
            run(&mut c)?;
        }
    }
    let max_gap = if v2 { "90" } else { "30" };
    std::fs::create_dir_all(&args.run_dir)?;
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let common = |net: &str| -> Command {
        let mut c = Command::new(abs(python));
        c.current_dir("weights_convert")
            .arg("train.py")
            .args(["--net", net]);
        c.arg("--train").arg(abs(&export("train")));
        c.arg("--val").arg(abs(&export("val")));
        c.arg("--run-dir").arg(abs(&args.run_dir));
        c.args([
            "--residual",
            "--max-gap",
            max_gap,
            "--batch",
            "192",
            "--ckpt-every-min",
        ]);
        // v1 was trained with bf16 autocast on AMX; v2 in f32 (no bf16 units on its CPU).
        c.args(if v2 {
            ["10"].as_slice()
        } else {
            ["4", "--bf16"].as_slice()
        });
        if let Some(words) = &args.leave_out {
            c.args(["--exclude", words]);
        }
        c.args([
            "--threads",
            &args.threads.to_string(),
            "--device",
            &args.device,
        ]);
        c
    };
    let lstm_minutes = args.lstm_minutes.unwrap_or(if v2 { 25.0 } else { 6.0 });
    let unet_minutes = args.unet_minutes.unwrap_or(if v2 { 90.0 } else { 44.0 });
    let mut lstm = common("lstm");
    if v2 {
        // f32 on one core gives the LSTM a few hundred steps: a short warm-up
        lstm.args(["--warmup", "30"]);
    }
    run(lstm
        .args(["--lstm-hidden", "256", "--lstm-layers", "3", "--lr", "1e-3"])
        .args(["--time-budget-min", &lstm_minutes.to_string()]))?;
    let mut unet = common("unet");
    if v2 {
        unet.args(["--down-channels", "64,128,256,256"])
            .args(["--mirror", "0.5", "--slow", "0.3", "--hold", "0.1"]);
    } else {
        unet.args(["--down-channels", "96,192,384"]);
    }
    run(unet
        .args([
            "--variant",
            "angles",
            "--prediction",
            "x0",
            "--residual-scale",
            "32",
        ])
        .args(["--kernel-size", "5", "--time-emb-dim", "32"])
        .args(["--lr", "5e-4", "--ema", "0.999"])
        .args(["--time-budget-min", &unet_minutes.to_string()]))?;
    let trained = args.run_dir.join("model.mib.safetensors");
    // The humanoid calibration of the model's skeleton, measured on the train split, lets the
    // bundle fill other skeletons.
    let bundle = args.run_dir.join("model.calibrated.mib.safetensors");
    run(Command::new("target/release/mib")
        .args(["calibrate", "data/bandai2/train", "--force", "--model"])
        .arg(&trained)
        .arg("-o")
        .arg(&bundle))?;
    println!("bundle: {}", bundle.display());
    if args.install {
        let dst = Path::new("crates/mib-model/assets/default.mib.safetensors");
        std::fs::copy(&bundle, dst).with_context(|| format!("copying to {}", dst.display()))?;
        println!("installed as {}", dst.display());
    }
    Ok(())
}
