//! `cargo xtask train`: a model from the BVH data to a bundle, in one command. Steps: unpack
//! the archive and lay out the CMU pool (`xtask data`), `mib export` the splits (v3: the pool's
//! clips retargeted onto the model's skeleton too), train the position LSTM and the rotation
//! UNet with `weights_convert/train.py` (the recipes of MODEL_CARD.md), measure the humanoid
//! calibration (`mib calibrate`) and with `--install` copy the bundle to
//! `crates/mib-model/assets/default.mib.safetensors`. `--leave-out` drops the clips of some
//! actions from training, for the leave-actions-out evaluation.
//!
//! # Runs that last hours
//! A run lives in `~/.cache/mib/train/NAME` (`MIB_TRAIN_DIR` instead of `~/.cache/mib/train`),
//! outside the repository: checkpoints (weights, EMA, optimiser, sampler state, step) at least
//! every 10 minutes, logs, the bundle, and `xtask-train.json`, the options it was started with.
//! One invocation trains for at most `--session-minutes` (120) and stops with a checkpoint;
//! `cargo xtask train --resume NAME` continues with the run's own options. v3 schedules its
//! learning rate over steps, so a resumed run ends with exactly the weights of an uninterrupted
//! one (`weights_convert/tests/test_golden_train.py`); v1 and v2 over training minutes.

use anyhow::{Context, Result, bail};
use clap::Parser;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// The training recipes of MODEL_CARD.md.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Recipe {
    /// The embedded default model: 50-frame windows, gaps 1–30, UNet 96/192/384.
    V1,
    /// Long gaps: 128-frame windows (short clips padded), gaps 1–90, UNet 64/128/256/256 (its
    /// receptive field covers the window), mirroring, time warping and holds.
    V2,
    /// v1's network on the Bandai train split and the CMU pool's train subjects (retargeted,
    /// windows every 5 frames, a quarter of the samples), schedules over steps.
    V3,
}

impl Recipe {
    fn name(self) -> &'static str {
        match self {
            Recipe::V1 => "v1",
            Recipe::V2 => "v2",
            Recipe::V3 => "v3",
        }
    }
}

/// Options of the training task.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Name of the run: it lives in ~/.cache/mib/train/NAME [default: the recipe's name].
    #[arg(long, value_name = "NAME")]
    pub run: Option<String>,
    /// Continue the run NAME where it stopped, with the options it was started with (only
    /// --session-minutes may be given beside it).
    #[arg(long, value_name = "NAME", conflicts_with = "run")]
    pub resume: Option<String>,
    /// The run's directory instead of ~/.cache/mib/train/NAME.
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// Recipe.
    #[arg(long, value_enum, default_value_t = Recipe::V1)]
    pub recipe: Recipe,
    /// Minutes of UNet training, v1 and v2 [default: v1 44, v2 90].
    #[arg(long)]
    pub unet_minutes: Option<f64>,
    /// Minutes of LSTM training, v1 and v2 [default: v1 6, v2 25].
    #[arg(long)]
    pub lstm_minutes: Option<f64>,
    /// UNet steps, v3 [default: 6000].
    #[arg(long)]
    pub unet_steps: Option<u64>,
    /// LSTM steps, v3 [default: 2000].
    #[arg(long)]
    pub lstm_steps: Option<u64>,
    /// v3: the share of training samples drawn from the CMU pool.
    #[arg(long, default_value_t = 0.25)]
    pub pool_share: f64,
    /// Leave the clips whose names contain one of these words (comma-separated, e.g.
    /// `wave-,raise-up-both-hands`) out of training, to evaluate on actions never seen.
    #[arg(long, value_name = "WORDS")]
    pub leave_out: Option<String>,
    /// Torch device (cpu, cuda).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Torch threads of each network's run (the shipped models used 1).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Train the LSTM and the UNet at the same time (one process each; with --threads 1 one
    /// core each) instead of one after the other.
    #[arg(long)]
    pub parallel: bool,
    /// Stop this invocation after this many minutes (at most 120) with a checkpoint; `--resume
    /// NAME` continues.
    #[arg(long, default_value_t = 120.0)]
    pub session_minutes: f64,
    /// Train only the UNet; the bundle takes its position LSTM from this bundle (e.g. the
    /// embedded default, `crates/mib-model/assets/default.mib.safetensors`). Frees a core for a
    /// second run beside this one.
    #[arg(long, value_name = "BUNDLE", conflicts_with = "parallel")]
    pub lstm_from: Option<PathBuf>,
    /// A new run starts from this bundle's weights (both networks, or the UNet with
    /// --lstm-from): a warm start from an earlier session's committed candidate when its run
    /// directory is gone. Optimiser, EMA and schedule start afresh.
    #[arg(long, value_name = "BUNDLE")]
    pub init_from: Option<PathBuf>,
    /// Copy the resulting bundle over the embedded default model.
    #[arg(long)]
    pub install: bool,
}

/// The options a run was started with, as given (`xtask-train.json`).
#[derive(Debug, Parser)]
#[command(name = "train")]
struct Saved {
    #[command(flatten)]
    args: TrainArgs,
}

/// Exit code of `train.py` stopped by its session limit before the end of training.
const PAUSED: i32 = 75;

/// Whether a network's run finished or paused at the session limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Done,
    Paused,
}

fn run(cmd: &mut Command) -> Result<()> {
    eprintln!("+ {cmd:?}");
    let status = cmd.status().with_context(|| format!("running {cmd:?}"))?;
    if !status.success() {
        bail!("{cmd:?} failed ({status})");
    }
    Ok(())
}

/// What a `train.py` exit status says: done, paused at its session limit, or failed.
fn outcome(cmd: &Command, status: std::process::ExitStatus) -> Result<Outcome> {
    match status.code() {
        Some(0) => Ok(Outcome::Done),
        Some(PAUSED) => Ok(Outcome::Paused),
        _ => bail!("{cmd:?} failed ({status})"),
    }
}

/// Runs `train.py` commands (at once or one after the other) and says whether all finished.
fn run_nets(mut cmds: Vec<Command>, parallel: bool) -> Result<Outcome> {
    let mut all = Outcome::Done;
    if parallel {
        let mut children = Vec::new();
        for cmd in &mut cmds {
            eprintln!("+ {cmd:?} &");
            children.push(cmd.spawn().with_context(|| format!("running {cmd:?}"))?);
        }
        // Every child is waited for before a failure is reported.
        let statuses: Vec<_> = children.iter_mut().map(|c| c.wait()).collect();
        for (cmd, status) in cmds.iter().zip(statuses) {
            if outcome(cmd, status?)? == Outcome::Paused {
                all = Outcome::Paused;
            }
        }
    } else {
        for cmd in &mut cmds {
            eprintln!("+ {cmd:?}");
            let status = cmd.status().with_context(|| format!("running {cmd:?}"))?;
            if outcome(cmd, status)? == Outcome::Paused {
                return Ok(Outcome::Paused);
            }
        }
    }
    Ok(all)
}

/// `~/.cache/mib/train` (or `MIB_TRAIN_DIR`).
fn runs_root() -> Result<PathBuf> {
    if let Some(d) = std::env::var_os("MIB_TRAIN_DIR") {
        return Ok(PathBuf::from(d));
    }
    let home = std::env::var_os("HOME").context("HOME is not set: pass --run-dir")?;
    Ok(PathBuf::from(home).join(".cache/mib/train"))
}

/// The options of this invocation: the command line's, or with `--resume` the run's own.
fn resolve(args: &TrainArgs, argv: &[String]) -> Result<(TrainArgs, PathBuf)> {
    if !(args.session_minutes > 0.0 && args.session_minutes <= 120.0) {
        bail!("--session-minutes must be in (0, 120]: longer runs are resumed with --resume NAME");
    }
    if let Some(name) = &args.resume {
        let dir = match &args.run_dir {
            Some(d) => d.clone(),
            None => runs_root()?.join(name),
        };
        let manifest = dir.join("xtask-train.json");
        let text = std::fs::read_to_string(&manifest).with_context(|| {
            format!(
                "{}: no run to resume (start one with --run {name})",
                manifest.display()
            )
        })?;
        let doc: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not JSON", manifest.display()))?;
        let saved: Vec<String> = doc["args"]
            .as_array()
            .with_context(|| format!("{}: no \"args\" list", manifest.display()))?
            .iter()
            .map(|v| v.as_str().map(str::to_string))
            .collect::<Option<_>>()
            .with_context(|| format!("{}: \"args\" holds a non-string", manifest.display()))?;
        let mut resumed = Saved::try_parse_from(std::iter::once("train".to_string()).chain(saved))
            .with_context(|| format!("{}: options no longer valid", manifest.display()))?
            .args;
        resumed.session_minutes = args.session_minutes;
        return Ok((resumed, dir));
    }
    let name = args
        .run
        .clone()
        .unwrap_or_else(|| args.recipe.name().into());
    let dir = match &args.run_dir {
        Some(d) => d.clone(),
        None => runs_root()?.join(&name),
    };
    let manifest = dir.join("xtask-train.json");
    // What is saved is the run's options without the per-invocation ones.
    let saved: Vec<String> = strip_session(argv);
    if manifest.exists() {
        let text = std::fs::read_to_string(&manifest)?;
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
        if doc["args"] != serde_json::json!(saved) {
            bail!(
                "run {name} ({}) was started with other options ({}): `cargo xtask train --resume {name}` continues it, --run NAME starts another",
                dir.display(),
                doc["args"]
            );
        }
    } else {
        std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
        let doc = serde_json::json!({ "args": saved, "name": name });
        std::fs::write(&manifest, serde_json::to_string_pretty(&doc)?)
            .with_context(|| manifest.display().to_string())?;
    }
    Ok((args.clone(), dir))
}

/// `argv` (the task's options) without `--session-minutes` and its value.
fn strip_session(argv: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    let mut skip = false;
    for a in argv {
        if skip {
            skip = false;
        } else if a == "--session-minutes" {
            skip = true;
        } else if !a.starts_with("--session-minutes=") {
            out.push(a.clone());
        }
    }
    out
}

/// Runs the pipeline; `argv` is the task's own command line (for the run's manifest).
pub fn train(args: &TrainArgs, argv: &[String]) -> Result<()> {
    let started = Instant::now();
    let (args, run_dir) = resolve(args, argv)?;
    let args = &args;
    let python = Path::new("weights_convert/.venv/bin/python");
    if !python.exists() {
        bail!(
            "{} not found: python3 -m venv weights_convert/.venv && weights_convert/.venv/bin/pip install -r weights_convert/requirements.txt",
            python.display()
        );
    }
    for b in [&args.lstm_from, &args.init_from].into_iter().flatten() {
        if !b.is_file() {
            bail!("{}: no such bundle", b.display());
        }
    }
    crate::data::run(
        Path::new("../shared/data/bandai2-trainval.tar.xz"),
        Path::new("data/bandai2"),
    )?;
    run(Command::new("cargo").args(["build", "--release", "-p", "mib-cli"]))?;
    let exports = Exports::make(args)?;
    // What is left of this invocation's minutes when a network starts.
    let session_left = || (args.session_minutes - started.elapsed().as_secs_f64() / 60.0).max(0.5);
    let (mut lstm, mut unet) = commands(args, python, &exports, &run_dir);
    let outcome = if args.lstm_from.is_some() {
        unet.args(["--session-min", &session_left().to_string()]);
        run_nets(vec![unet], false)?
    } else if args.parallel {
        let minutes = session_left().to_string();
        for c in [&mut lstm, &mut unet] {
            c.args(["--session-min", &minutes]);
        }
        run_nets(vec![lstm, unet], true)?
    } else {
        lstm.args(["--session-min", &session_left().to_string()]);
        match run_nets(vec![lstm], false)? {
            Outcome::Paused => Outcome::Paused,
            Outcome::Done => {
                unet.args(["--session-min", &session_left().to_string()]);
                run_nets(vec![unet], false)?
            }
        }
    };
    finish(args, python, &run_dir, outcome, started)
}

/// The training tensors of a recipe: the Bandai train and val splits, and for v3 the pool's
/// train subjects; each exported once, kept in `target/train-data`.
struct Exports {
    train: PathBuf,
    val: PathBuf,
    pool: Option<PathBuf>,
}

impl Exports {
    fn make(args: &TrainArgs) -> Result<Exports> {
        let v2 = args.recipe == Recipe::V2;
        let v3 = args.recipe == Recipe::V3;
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
        // v3: the pool's train subjects on the model's skeleton at its rate, a window every 5
        // frames (the pool is small).
        let pool = exports.join("pool-train-o5.safetensors");
        if v3 && !pool.exists() {
            if !Path::new("data/pool/train").is_dir() {
                bail!(
                    "data/pool/train not found: v3 trains on ../shared/data/cmu-pool (cargo xtask data lays it out)"
                );
            }
            run(Command::new("target/release/mib")
                .args([
                    "export",
                    "--retarget",
                    "data/pool/train",
                    "--offset",
                    "5",
                    "-o",
                ])
                .arg(&pool))?;
        }
        if v3 && !(args.pool_share > 0.0 && args.pool_share < 1.0) {
            bail!("--pool-share must be between 0 and 1");
        }
        Ok(Exports {
            train: export("train"),
            val: export("val"),
            pool: v3.then_some(pool),
        })
    }
}

/// The `train.py` commands of the LSTM and the UNet for `args`' recipe.
fn commands(
    args: &TrainArgs,
    python: &Path,
    exports: &Exports,
    run_dir: &Path,
) -> (Command, Command) {
    let v2 = args.recipe == Recipe::V2;
    let v3 = args.recipe == Recipe::V3;
    let max_gap = if v2 { "90" } else { "30" };
    // Absolute, without resolving links: the venv's python is a link to the base interpreter.
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let common = |net: &str| -> Command {
        let mut c = Command::new(abs(python));
        c.current_dir("weights_convert")
            .arg("train.py")
            .args(["--net", net]);
        c.arg("--train").arg(abs(&exports.train));
        if let Some(pool) = &exports.pool {
            c.arg("--train").arg(abs(pool));
            c.arg("--train-weights")
                .arg(format!("{},{}", 1.0 - args.pool_share, args.pool_share));
        }
        c.arg("--val").arg(abs(&exports.val));
        c.arg("--run-dir").arg(abs(run_dir));
        c.args([
            "--residual",
            "--max-gap",
            max_gap,
            "--batch",
            "192",
            "--ckpt-every-min",
        ]);
        // v1 was trained with bf16 autocast on AMX; v2 and v3 in f32 (no bf16 units on the
        // AMD machine).
        c.args(match args.recipe {
            Recipe::V1 => ["4", "--bf16"].as_slice(),
            Recipe::V2 | Recipe::V3 => ["10"].as_slice(),
        });
        if let Some(words) = &args.leave_out {
            c.args(["--exclude", words]);
        }
        if let Some(b) = &args.init_from {
            c.arg("--init-from").arg(abs(b));
        }
        c.args([
            "--threads",
            &args.threads.to_string(),
            "--device",
            &args.device,
        ]);
        c
    };
    let mut lstm = common("lstm");
    lstm.args(["--lstm-hidden", "256", "--lstm-layers", "3", "--lr", "1e-3"]);
    let mut unet = common("unet");
    match args.recipe {
        Recipe::V1 => {
            unet.args(["--down-channels", "96,192,384"]);
        }
        Recipe::V2 => {
            // f32 on one core gives the LSTM a few hundred steps: a short warm-up
            lstm.args(["--warmup", "30"]);
            unet.args(["--down-channels", "64,128,256,256"])
                .args(["--mirror", "0.5", "--slow", "0.3", "--hold", "0.1"]);
        }
        Recipe::V3 => {
            unet.args(["--down-channels", "96,192,384"]);
        }
    }
    unet.args([
        "--variant",
        "angles",
        "--prediction",
        "x0",
        "--residual-scale",
        "32",
    ])
    .args(["--kernel-size", "5", "--time-emb-dim", "32"])
    .args(["--lr", "5e-4", "--ema", "0.999"]);
    if v3 {
        // Step schedules (exact resumes); the time budget only bounds a runaway run.
        let steps = |s: Option<u64>, d: u64| s.unwrap_or(d).to_string();
        lstm.args(["--max-steps", &steps(args.lstm_steps, 2000)]);
        unet.args(["--max-steps", &steps(args.unet_steps, 6000)]);
        for c in [&mut lstm, &mut unet] {
            c.args(["--time-budget-min", "100000"]);
        }
    } else {
        let lstm_minutes = args.lstm_minutes.unwrap_or(if v2 { 25.0 } else { 6.0 });
        let unet_minutes = args.unet_minutes.unwrap_or(if v2 { 90.0 } else { 44.0 });
        lstm.args(["--time-budget-min", &lstm_minutes.to_string()]);
        unet.args(["--time-budget-min", &unet_minutes.to_string()]);
    }
    (lstm, unet)
}

/// After the networks: the pause message, or the bundle merged, calibrated and (with
/// `--install`) installed as the default.
fn finish(
    args: &TrainArgs,
    python: &Path,
    run_dir: &Path,
    outcome: Outcome,
    started: Instant,
) -> Result<()> {
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let name = run_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if outcome == Outcome::Paused {
        println!(
            "paused after {:.0} min with a checkpoint in {}; continue with `cargo xtask train --resume {name}`{}",
            started.elapsed().as_secs_f64() / 60.0,
            run_dir.display(),
            if args.run_dir.is_some() {
                format!(" --run-dir {}", run_dir.display())
            } else {
                String::new()
            }
        );
        return Ok(());
    }
    let mut trained = run_dir.join("model.mib.safetensors");
    if let Some(from) = &args.lstm_from {
        let merged = run_dir.join("model.merged.mib.safetensors");
        run(Command::new(abs(python))
            .arg("weights_convert/convert.py")
            .arg("merge")
            .arg(&trained)
            .arg(from)
            .arg("-o")
            .arg(&merged))?;
        trained = merged;
    }
    // The humanoid calibration of the model's skeleton, measured on the train split, lets the
    // bundle fill other skeletons.
    let bundle = run_dir.join("model.calibrated.mib.safetensors");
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

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> TrainArgs {
        Saved::try_parse_from(std::iter::once("train").chain(args.iter().copied()))
            .expect("parses")
            .args
    }

    #[test]
    fn a_run_is_resumed_with_its_own_options() {
        let root = std::env::temp_dir().join(format!("mib-xtask-train-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let dir = root.join("r1");
        let argv: Vec<String> = [
            "--recipe",
            "v3",
            "--unet-steps",
            "7",
            "--session-minutes",
            "30",
            "--run-dir",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([dir.display().to_string()])
        .collect();
        let strs: Vec<&str> = argv.iter().map(String::as_str).collect();
        let (first, d) = resolve(&parse(&strs), &argv).expect("starts");
        assert_eq!(d, dir);
        assert_eq!(first.unet_steps, Some(7));
        // the same options again: the same run
        resolve(&parse(&strs), &argv).expect("same run");
        // other options under the same directory: refused
        let other: Vec<String> = argv
            .iter()
            .map(|a| if a == "7" { "8".into() } else { a.clone() })
            .collect();
        let strs2: Vec<&str> = other.iter().map(String::as_str).collect();
        let err = resolve(&parse(&strs2), &other).expect_err("refused");
        assert!(err.to_string().contains("--resume"), "{err}");
        // --resume takes the saved options, with this invocation's session limit
        let d_str = dir.display().to_string();
        let resume = [
            "--resume",
            "r1",
            "--run-dir",
            d_str.as_str(),
            "--session-minutes",
            "90",
        ];
        let resume_argv: Vec<String> = resume.iter().map(|s| s.to_string()).collect();
        let (resumed, d2) = resolve(&parse(&resume), &resume_argv).expect("resumes");
        assert_eq!(d2, dir);
        assert_eq!(resumed.recipe, Recipe::V3);
        assert_eq!(resumed.unet_steps, Some(7));
        assert_eq!(resumed.session_minutes, 90.0);
        // a session over two hours is refused
        let long = ["--session-minutes", "180"];
        let long_argv: Vec<String> = long.iter().map(|s| s.to_string()).collect();
        assert!(resolve(&parse(&long), &long_argv).is_err());
        let _ = std::fs::remove_dir_all(&root);
    }
}
