//! `cargo xtask train`: the default model from the BVH archive to the embedded bundle, in one
//! command. Steps: unpack the archive (`xtask data`), `mib export` the train and val splits,
//! train the position LSTM then the rotation UNet with `weights_convert/train.py` (the recipe of
//! the shipped model, MODEL_CARD.md), measure the humanoid calibration (`mib calibrate`) and with
//! `--install` copy the bundle to
//! `crates/mib-model/assets/default.mib.safetensors`. Re-running resumes from the checkpoints in
//! the run directory.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Options of the training task.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Run directory (checkpoints, logs, the bundle).
    #[arg(long, default_value = "runs/default")]
    pub run_dir: PathBuf,
    /// Minutes of UNet training (the shipped model: 44).
    #[arg(long, default_value_t = 44.0)]
    pub unet_minutes: f64,
    /// Minutes of LSTM training (the shipped model: 6).
    #[arg(long, default_value_t = 6.0)]
    pub lstm_minutes: f64,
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
    let exports = Path::new("target/train-data");
    std::fs::create_dir_all(exports)?;
    for split in ["train", "val"] {
        let out = exports.join(format!("{split}.safetensors"));
        if !out.exists() {
            run(Command::new("target/release/mib")
                .arg("export")
                .arg(format!("data/bandai2/{split}"))
                .arg("-o")
                .arg(&out))?;
        }
    }
    std::fs::create_dir_all(&args.run_dir)?;
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let common = |net: &str| -> Command {
        let mut c = Command::new(abs(python));
        c.current_dir("weights_convert")
            .arg("train.py")
            .args(["--net", net]);
        c.arg("--train")
            .arg(abs(&exports.join("train.safetensors")));
        c.arg("--val").arg(abs(&exports.join("val.safetensors")));
        c.arg("--run-dir").arg(abs(&args.run_dir));
        c.args([
            "--residual",
            "--max-gap",
            "30",
            "--batch",
            "192",
            "--bf16",
            "--ckpt-every-min",
            "4",
        ]);
        c.args([
            "--threads",
            &args.threads.to_string(),
            "--device",
            &args.device,
        ]);
        c
    };
    run(common("lstm")
        .args(["--lstm-hidden", "256", "--lstm-layers", "3", "--lr", "1e-3"])
        .args(["--time-budget-min", &args.lstm_minutes.to_string()]))?;
    run(common("unet")
        .args([
            "--variant",
            "angles",
            "--prediction",
            "x0",
            "--residual-scale",
            "32",
        ])
        .args([
            "--down-channels",
            "96,192,384",
            "--kernel-size",
            "5",
            "--time-emb-dim",
            "32",
        ])
        .args(["--lr", "5e-4", "--ema", "0.999"])
        .args(["--time-budget-min", &args.unet_minutes.to_string()]))?;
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
