//! `cargo xtask bench-vs-torch`: mib against PyTorch and ONNX Runtime on the same weights, inputs
//! and step counts, in one run. Builds mib's timing binary
//! (`crates/mib-model/examples/bench_fill.rs`, release; `--bench-fill PATH` uses a prebuilt one),
//! checks that every side computes the same networks, then for several rounds runs, alternating
//! (the order flips every round so that a load change on a busy machine hits every side alike):
//!
//! - the Python runtimes of `--runtimes` (`weights_convert/bench_torch.py`): `torch` = PyTorch
//!   CPU eager, `torch.set_num_threads(N)`; `ort` = the same modules exported to ONNX and run by
//!   ONNX Runtime's CPU execution provider (`intra_op_num_threads=N`), with every non-network
//!   step (input assembly, sampler, interpolation) the same torch code;
//! - mib on each of `--sides`, a burn backend and the UNet's kernels (`flex:mib` = mib's fused
//!   kernels on flex, `flex:burn` = burn's own ops);
//! - each `--baseline NAME=PATH`: another, prebuilt `bench_fill` (e.g. a build of an older commit)
//!   as one more mib side labelled `NAME`, so a before/after table comes from one run (timed
//!   only, with the arguments every bench_fill has had: `--bundle`, `--backend`, `--kernels`
//!   unless `--baseline-side` omits it, `--reps`, `--cases`; not in the agreement check);
//!
//! all with `RAYON_NUM_THREADS=N` (the rayon pool of flex, ndarray and mib's kernels),
//! `MATMUL_NUM_THREADS=N` (ndarray's matrixmultiply) and `OMP_NUM_THREADS=N`.
//!
//! The agreement check, before timing (skipped by `--no-check`; needs `ort` among the runtimes):
//! `bench_torch.py --dump` writes seeded inputs (UNet at batch 1 and 16, t = 500; the LSTM) with
//! the torch and ORT outputs to `target/bench-vs-torch/`, then `bench_fill --check` runs every mib
//! side on them; the table gives the largest absolute difference of each pair (ORT vs torch, mib
//! vs torch, mib vs ORT) and of the final DDIM-50 sample, ORT vs torch.
//!
//! Prints the median of every case per side, the ratios mib / PyTorch and mib / ORT, and the
//! achieved GFLOP/s of the UNet's convolutions and linear layers (counted analytically from the
//! bundle's config) against the machine's fp32 peak (from `/proc/cpuinfo`; see [`fp32_peak`]).

use anyhow::{Context, Result, bail};
use clap::Args;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Options of `cargo xtask bench-vs-torch`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Threads of every side (torch.set_num_threads, ORT's intra_op_num_threads,
    /// RAYON_NUM_THREADS, MATMUL_NUM_THREADS, OMP_NUM_THREADS).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Alternating rounds.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// Timed repetitions of each case per round (after one warm-up).
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// Python runtimes to time: `torch` (PyTorch eager), `ort` (ONNX Runtime CPU; needs
    /// weights_convert/requirements-bench.txt).
    #[arg(long, default_value = "torch,ort")]
    runtimes: String,
    /// mib sides to time, each `BACKEND:KERNELS` (backends flex, ndarray; kernels mib, burn).
    #[arg(long, default_value = "flex:mib,flex:burn,ndarray:mib")]
    sides: String,
    /// Extra mib sides from prebuilt bench_fill binaries, `NAME=PATH` (repeatable or
    /// comma-separated), e.g. `before=/tmp/old/target/release/examples/bench_fill`.
    #[arg(long, value_delimiter = ',')]
    baseline: Vec<String>,
    /// What the baselines run on: `BACKEND:KERNELS`, or `BACKEND` alone for a bench_fill from
    /// before `--kernels` existed (it then runs its default kernels).
    #[arg(long, default_value = "flex:mib")]
    baseline_side: String,
    /// Time this bench_fill binary instead of building the current one.
    #[arg(long)]
    bench_fill: Option<PathBuf>,
    /// Skip the output-agreement check before timing.
    #[arg(long)]
    no_check: bool,
    /// Cases (see bench_fill / bench_torch.py).
    #[arg(long, default_value = "forward_b1,forward_b16,ddim50,fill_ddim50")]
    cases: String,
    /// The report-size bundle (256/512/1024); skipped with a note when absent. Make it with
    /// `weights_convert/parity_full.py --out target/parity-full`.
    #[arg(long, default_value = "target/parity-full/full.mib.safetensors")]
    full_bundle: PathBuf,
    /// Cases run on the report-size bundle.
    #[arg(long, default_value = "forward_b1,forward_b16")]
    full_cases: String,
}

/// One bundle to time: its name in the table, path, cases.
struct Target {
    name: &'static str,
    path: PathBuf,
    cases: String,
}

/// One timed side; its label is its column name and the key of its times.
enum Side {
    /// `bench_torch.py --runtime RUNTIME` (`torch` or `ort`).
    Python(&'static str),
    /// The current bench_fill on `BACKEND:KERNELS`.
    Mib(String),
    /// A prebuilt bench_fill labelled `name`, run on `--baseline-side`.
    Baseline { name: String, bin: PathBuf },
}

impl Side {
    fn label(&self) -> &str {
        match self {
            Side::Python(r) => r,
            Side::Mib(s) => s,
            Side::Baseline { name, .. } => name,
        }
    }
}

const PYTHON: &str = "weights_convert/.venv/bin/python";
const BENCH_TORCH: &str = "weights_convert/bench_torch.py";

/// Runs the check and the benchmark and prints the tables.
pub fn run(a: &BenchArgs) -> Result<()> {
    let python = Path::new(PYTHON);
    if !python.exists() {
        bail!(
            "{} not found (torch is needed; see weights_convert/README.md)",
            python.display()
        );
    }
    let plan = Sides::new(a, python)?;
    let bin = bench_fill_binary(a)?;
    let targets = bench_targets(a);
    let threads = a.threads.to_string();
    let with_env = |cmd: &mut Command| {
        cmd.env("RAYON_NUM_THREADS", &threads)
            .env("MATMUL_NUM_THREADS", &threads)
            .env("OMP_NUM_THREADS", &threads);
    };

    if a.no_check {
        println!("note: --no-check: the output-agreement check is skipped");
    } else if !plan.ort {
        println!("note: the output-agreement check needs ort among --runtimes; skipped");
    } else {
        check(&targets, &plan.mib_sides, &bin, &threads, &with_env)?;
    }
    let times = time_rounds(a, &plan, &targets, &bin, &with_env)?;
    print_table(a, &plan, &targets, &times)
}

/// The sides of one run: the Python runtimes, the current bench_fill's backend:kernels sides,
/// and the baselines.
struct Sides {
    runtimes: Vec<&'static str>,
    ort: bool,
    mib_sides: Vec<String>,
    baseline_args: Vec<String>,
    sides: Vec<Side>,
}

/// (bundle, case, side label) -> every timed repetition.
type Times = BTreeMap<(String, String, String), Vec<f64>>;

impl Sides {
    fn new(a: &BenchArgs, python: &Path) -> Result<Sides> {
        let mut runtimes: Vec<&'static str> = Vec::new();
        for r in a.runtimes.split(',').filter(|r| !r.is_empty()) {
            match r {
                "torch" => runtimes.push("torch"),
                "ort" => runtimes.push("ort"),
                _ => bail!("--runtimes: {r:?} is neither torch nor ort"),
            }
        }
        let ort = runtimes.contains(&"ort");
        if ort {
            let ok = Command::new(python)
                .args(["-c", "import onnx, onnxruntime"])
                .output()
                .context("running the venv's python")?;
            if !ok.status.success() {
                bail!(
                    "--runtimes has ort but the venv lacks onnx/onnxruntime: install them with \
                     `{PYTHON} -m pip install -r weights_convert/requirements-bench.txt`, \
                     or pass --runtimes torch"
                );
            }
        }
        let mib_sides: Vec<String> = a.sides.split(',').map(String::from).collect();
        for side in &mib_sides {
            backend_kernels(side).with_context(|| format!("--sides: {side:?}"))?;
        }
        let baseline_args = backend_kernels(&a.baseline_side).context("--baseline-side")?;
        let mut sides: Vec<Side> = runtimes.iter().map(|&r| Side::Python(r)).collect();
        sides.extend(mib_sides.iter().cloned().map(Side::Mib));
        for b in &a.baseline {
            let Some((name, bin)) = b.split_once('=') else {
                bail!("--baseline: {b:?} is not NAME=PATH");
            };
            if name.is_empty() || sides.iter().any(|s| s.label() == name) {
                bail!("--baseline: the name {name:?} is empty or taken by another side");
            }
            let bin = PathBuf::from(bin);
            if !bin.is_file() {
                bail!("--baseline {name}: {} is not a file", bin.display());
            }
            sides.push(Side::Baseline {
                name: name.to_string(),
                bin,
            });
        }

        Ok(Sides {
            runtimes,
            ort,
            mib_sides,
            baseline_args,
            sides,
        })
    }
}

/// The bench_fill to time: `--bench-fill`, or the example built now.
fn bench_fill_binary(a: &BenchArgs) -> Result<PathBuf> {
    Ok(match &a.bench_fill {
        Some(p) => p.clone(),
        None => {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let status = Command::new(&cargo)
                .args([
                    "build",
                    "--release",
                    "-p",
                    "mib-model",
                    "--example",
                    "bench_fill",
                ])
                .status()
                .context("building bench_fill")?;
            if !status.success() {
                bail!("building bench_fill failed");
            }
            PathBuf::from("target/release/examples/bench_fill")
        }
    })
}

/// The bundles to time: the default model, and the report-size one when it was made.
fn bench_targets(a: &BenchArgs) -> Vec<Target> {
    let mut targets = vec![Target {
        name: "default",
        path: "crates/mib-model/assets/default.mib.safetensors".into(),
        cases: a.cases.clone(),
    }];
    if a.full_bundle.exists() {
        targets.push(Target {
            name: "report-size",
            path: a.full_bundle.clone(),
            cases: a.full_cases.clone(),
        });
    } else {
        println!(
            "note: {} is absent; the report-size rows are skipped (make it with \
             `weights_convert/.venv/bin/python weights_convert/parity_full.py --out target/parity-full`)",
            a.full_bundle.display()
        );
    }
    targets
}

/// Every side on every target, `--rounds` times, the order reversed every other round.
fn time_rounds(
    a: &BenchArgs,
    plan: &Sides,
    targets: &[Target],
    bin: &Path,
    with_env: &dyn Fn(&mut Command),
) -> Result<Times> {
    let python = Path::new(PYTHON);
    let threads = a.threads.to_string();
    let mut times = Times::new();
    for round in 0..a.rounds {
        for t in targets {
            let mut order: Vec<&Side> = plan.sides.iter().collect();
            if round % 2 == 1 {
                order.reverse();
            }
            for side in order {
                let mut cmd = match side {
                    Side::Python(runtime) => {
                        let mut c = Command::new(python);
                        c.arg(BENCH_TORCH).arg(&t.path).args([
                            "--runtime",
                            runtime,
                            "--threads",
                            &threads,
                            "--name",
                            t.name,
                        ]);
                        c
                    }
                    Side::Mib(s) => bench_fill(bin, &t.path, &backend_kernels(s)?),
                    Side::Baseline { bin, .. } => bench_fill(bin, &t.path, &plan.baseline_args),
                };
                cmd.args(["--reps", &a.reps.to_string(), "--cases", &t.cases]);
                with_env(&mut cmd);
                for v in json_lines(&mut cmd)? {
                    let case = v["case"].as_str().unwrap_or("?").to_string();
                    let entry = times
                        .entry((t.name.into(), case, side.label().to_string()))
                        .or_default();
                    entry.extend(
                        v["times_ms"]
                            .as_array()
                            .into_iter()
                            .flatten()
                            .filter_map(Value::as_f64),
                    );
                }
            }
            eprintln!("round {}/{} {} done", round + 1, a.rounds, t.name);
        }
    }

    Ok(times)
}

/// The medians, ratios and throughputs as one Markdown table.
fn print_table(a: &BenchArgs, plan: &Sides, targets: &[Target], times: &Times) -> Result<()> {
    let (runtimes, ort, sides) = (&plan.runtimes, plan.ort, &plan.sides);
    let peak = fp32_peak(a.threads);
    println!(
        "\nthreads {}; {} rounds x {} reps; medians in ms; ratio = side / torch or side / ORT \
         (< 1: side faster)",
        a.threads, a.rounds, a.reps
    );
    match &peak {
        Some((gf, how)) => println!(
            "fp32 peak for {} thread(s): {gf:.1} GFLOP/s ({how})",
            a.threads
        ),
        None => println!("fp32 peak: unknown (/proc/cpuinfo gave no clock or no AVX2/FMA flags)"),
    }
    let (has_torch, has_ort) = (runtimes.contains(&"torch"), ort);
    let mib_labels: Vec<&str> = sides
        .iter()
        .filter(|s| !matches!(s, Side::Python(_)))
        .map(Side::label)
        .collect();
    let mut header = "| bundle | case | GFLOP |".to_string();
    if has_torch {
        header += " torch ms |";
    }
    if has_ort {
        header += " ort ms |";
        if has_torch {
            header += " ort/torch |";
        }
    }
    for s in &mib_labels {
        header += &format!(" {s} ms |");
        if has_torch {
            header += &format!(" {s}/torch |");
        }
        if has_ort {
            header += &format!(" {s}/ORT |");
        }
    }
    for s in sides {
        header += &format!(" GFLOP/s {} |", s.label());
    }
    println!("\n{header}");
    println!("{}", "|---".repeat(header.matches('|').count() - 1) + "|");
    for t in targets {
        let flops = unet_flops(&t.path)?;
        for case in t.cases.split(',') {
            let med = |side: &str| {
                times
                    .get(&(t.name.to_string(), case.to_string(), side.to_string()))
                    .map(|v| median(v))
            };
            let ratio = |a: Option<f64>, b: Option<f64>| fmt_ratio(a.zip(b).map(|(a, b)| a / b));
            let gflop = flops * case_forwards(case) * 1e-9;
            let (torch, ort_ms) = (med("torch"), med("ort"));
            let mut row = format!("| {} | {case} | {gflop:.2} |", t.name);
            if has_torch {
                row += &format!(" {} |", fmt(torch));
            }
            if has_ort {
                row += &format!(" {} |", fmt(ort_ms));
                if has_torch {
                    row += &format!(" {} |", ratio(ort_ms, torch));
                }
            }
            for s in &mib_labels {
                let m = med(s);
                row += &format!(" {} |", fmt(m));
                if has_torch {
                    row += &format!(" {} |", ratio(m, torch));
                }
                if has_ort {
                    row += &format!(" {} |", ratio(m, ort_ms));
                }
            }
            for s in sides {
                let g = med(s.label()).map(|ms| gflop / (ms * 1e-3));
                row += &format!(" {} |", g.map_or("-".into(), |g| format!("{g:.1}")));
            }
            println!("{row}");
        }
    }
    Ok(())
}

/// `BACKEND:KERNELS` or `BACKEND` as bench_fill arguments (`--backend B [--kernels K]`).
fn backend_kernels(side: &str) -> Result<Vec<String>> {
    let (backend, kernels) = match side.split_once(':') {
        Some((b, k)) => (b, Some(k)),
        None => (side, None),
    };
    if !matches!(backend, "flex" | "ndarray") || !matches!(kernels, None | Some("mib" | "burn")) {
        bail!("{side:?} is not BACKEND[:KERNELS] (flex|ndarray [: mib|burn])");
    }
    let mut args = vec!["--backend".to_string(), backend.to_string()];
    if let Some(k) = kernels {
        args.extend(["--kernels".to_string(), k.to_string()]);
    }
    Ok(args)
}

/// A bench_fill command on `bundle` with the side's arguments.
fn bench_fill(bin: &Path, bundle: &Path, side_args: &[String]) -> Command {
    let mut c = Command::new(bin);
    c.arg("--bundle").arg(bundle).args(side_args);
    c
}

/// Runs `cmd`, failing with its stderr when it fails, and parses every stdout line as JSON.
fn json_lines(cmd: &mut Command) -> Result<Vec<Value>> {
    let out = cmd.output().with_context(|| format!("running {cmd:?}"))?;
    if !out.status.success() {
        bail!(
            "{cmd:?} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|line| serde_json::from_str(line).with_context(|| format!("bad JSON line {line:?}")))
        .collect()
}

/// The output-agreement check: per bundle, `bench_torch.py --dump` (torch and ORT on seeded
/// inputs), then `bench_fill --check` on every mib side; prints one table of max abs differences.
fn check(
    targets: &[Target],
    sides: &[String],
    bin: &Path,
    threads: &str,
    with_env: &dyn Fn(&mut Command),
) -> Result<()> {
    let dir = Path::new("target/bench-vs-torch");
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut header = "| bundle | case | max abs torch | ORT vs torch |".to_string();
    for s in sides {
        header += &format!(" {s} vs torch | {s} vs ORT |");
    }
    let mut rows = Vec::new();
    for t in targets {
        let dump = dir.join(format!("check-{}.safetensors", t.name));
        let mut cmd = Command::new(PYTHON);
        cmd.arg(BENCH_TORCH)
            .arg(&t.path)
            .args(["--threads", threads, "--name", t.name, "--dump"])
            .arg(&dump);
        with_env(&mut cmd);
        // case -> (ORT vs torch, max |torch|); case order as printed.
        let mut cases: Vec<(String, f64, f64)> = Vec::new();
        for v in json_lines(&mut cmd)? {
            let num = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
            let case = v["case"].as_str().unwrap_or("?").to_string();
            cases.push((case, num("max_abs_diff"), num("max_abs")));
        }
        // (case, side) -> (mib vs torch, mib vs ORT).
        let mut mib: BTreeMap<(String, String), (Option<f64>, Option<f64>)> = BTreeMap::new();
        for s in sides {
            let mut cmd = bench_fill(bin, &t.path, &backend_kernels(s)?);
            cmd.arg("--check").arg(&dump);
            with_env(&mut cmd);
            for v in json_lines(&mut cmd)? {
                let case = v["case"].as_str().unwrap_or("?").to_string();
                mib.insert(
                    (case, s.clone()),
                    (v["vs_torch"].as_f64(), v["vs_ort"].as_f64()),
                );
            }
        }
        for (case, ort_torch, max_abs) in cases {
            let mut row = format!(
                "| {} | {case} | {max_abs:.3} | {} |",
                t.name,
                fmt_diff(Some(ort_torch))
            );
            for s in sides {
                let (vt, vo) = mib
                    .get(&(case.clone(), s.clone()))
                    .copied()
                    .unwrap_or((None, None));
                row += &format!(" {} | {} |", fmt_diff(vt), fmt_diff(vo));
            }
            rows.push(row);
        }
    }
    println!(
        "\nOutput agreement, max abs difference (inputs and torch/ORT outputs in \
         target/bench-vs-torch/check-*.safetensors; t = 500; ddim50 = the final sample of the \
         network part of a fill, ORT vs torch only, as mib draws its noise differently):\n"
    );
    println!("{header}");
    println!("{}", "|---".repeat(header.matches('|').count() - 1) + "|");
    for r in rows {
        println!("{r}");
    }
    Ok(())
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.1}"))
}

fn fmt_ratio(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.2}"))
}

fn fmt_diff(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.1e}"))
}

/// UNet forwards (windows × steps) of a case, for its FLOP count.
fn case_forwards(case: &str) -> f64 {
    match case {
        "forward_b1" => 1.0,
        "forward_b16" => 16.0,
        "ddim50" | "fill_ddim50" => 50.0,
        "fill_ddpm1000" => 1000.0,
        _ => 0.0,
    }
}

/// FLOPs (2 per multiply-add) of one UNet forward of one window: every Conv1d, ConvTranspose1d
/// and Linear, with the layer lengths of `SimpleUnet` (stride-2 down convolutions, skip
/// cropping, ×2 transposed convolutions). Elementwise ops (Mish, BatchNorm, adds) are left out.
pub fn unet_flops(bundle: &Path) -> Result<f64> {
    let meta = bundle_meta(bundle)?;
    let u = &meta["unet"];
    let get = |k: &str| u[k].as_u64().map(|v| v as f64).context(k.to_string());
    let (j, n, t, k) = (
        get("n_joints")?,
        get("window")?,
        get("time_emb_dim")?,
        get("kernel_size")?,
    );
    let down: Vec<f64> = u["down_channels"]
        .as_array()
        .context("down_channels")?
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    let residual = u["residual"].as_bool().unwrap_or(false);
    let cond = u["variant"].as_str() == Some("cond");
    let c_in =
        6.0 * j + if cond { 3.0 * j } else { 0.0 } + if residual { 6.0 * j + 1.0 } else { 0.0 };
    let conv = |ci: f64, co: f64, kk: f64, l_out: f64| 2.0 * ci * co * kk * l_out;
    let pad = (k / 2.0).floor();
    let mut f = 2.0 * t * t + conv(c_in, down[0], k, n);
    let mut len = n;
    let mut skips = Vec::new();
    for w in down.windows(2) {
        len = ((len + 2.0 * pad - k) / 2.0).floor() + 1.0;
        f += 2.0 * t * w[1] + conv(w[0], w[1], k, len) + conv(w[1], w[1], k, len);
        skips.push(len);
    }
    let up: Vec<f64> = down.iter().rev().copied().collect();
    for w in up.windows(2) {
        let l = len.min(skips.pop().unwrap_or(len));
        f += 2.0 * t * w[1] + conv(2.0 * w[0], w[1], k, l) + conv(w[1], w[1], k, l);
        f += 2.0 * w[1] * w[1] * 4.0 * l; // ConvTranspose1d, kernel 4: each input to 4 outputs
        len = 2.0 * l;
    }
    let j6 = 6.0 * j;
    f += conv(up[up.len() - 1], j6, 1.0, len) + 2.0 * j6 * j6 * len;
    Ok(f)
}

/// The `mib_bundle` metadata JSON of a bundle's safetensors header.
fn bundle_meta(path: &Path) -> Result<Value> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len)?;
    let len = usize::try_from(u64::from_le_bytes(len))?;
    let mut header = vec![0u8; len];
    f.read_exact(&mut header)?;
    let header: Value = serde_json::from_slice(&header)?;
    let meta = header["__metadata__"]["mib_bundle"]
        .as_str()
        .with_context(|| format!("{}: no mib_bundle metadata", path.display()))?;
    Ok(serde_json::from_str(meta)?)
}

/// The fp32 peak of `threads` cores and how it was counted, from `/proc/cpuinfo` (and lscpu's
/// `CPU max MHz` where it has one); see [`fp32_peak_from`].
pub fn fp32_peak(threads: usize) -> Option<(f64, String)> {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let max_mhz = Command::new("lscpu").output().ok().and_then(|o| {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .find(|l| l.starts_with("CPU max MHz:"))
            .and_then(|l| l.split(':').nth(1)?.trim().parse::<f64>().ok())
    });
    fp32_peak_from(&cpuinfo, max_mhz, threads)
}

/// FMA units × fp32 lanes × 2 flops × clock × `threads` cores, from the first processor of a
/// `/proc/cpuinfo` text. Lanes come from its `flags`: 16 with `avx512f`, 8 with `avx2` and `fma`
/// (none without: no peak) — except AMD family 25 with `avx512f` (Zen 4), whose 512-bit FMAs
/// run on 256-bit units, counted as 8. FMA units are assumed, not detected: 2 per core, true of
/// Zen 3 and Zen 4 (two 256-bit FMA pipes) and of Xeons with AVX-512 since Skylake-SP Gold
/// (two 512-bit). The clock is `max_mhz` (lscpu's `CPU max MHz`) when given, else `cpu MHz`
/// (the nominal clock a VM reports; turbo can exceed it, so the peak is approximate).
pub fn fp32_peak_from(
    cpuinfo: &str,
    max_mhz: Option<f64>,
    threads: usize,
) -> Option<(f64, String)> {
    let first = cpuinfo.split("\n\n").next().unwrap_or("");
    let field = |key: &str| {
        first.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            (k.trim() == key).then(|| v.trim())
        })
    };
    let flags: Vec<&str> = field("flags").unwrap_or("").split_whitespace().collect();
    let has = |f: &str| flags.contains(&f);
    let zen4 = field("vendor_id") == Some("AuthenticAMD") && field("cpu family") == Some("25");
    let (lanes, isa) = if has("avx512f") && zen4 {
        (8.0, "avx512f on 256-bit units (AMD family 25)")
    } else if has("avx512f") {
        (16.0, "avx512f")
    } else if has("avx2") && has("fma") {
        (8.0, "avx2+fma, no avx512f")
    } else {
        return None;
    };
    let (mhz, clock) = match max_mhz {
        Some(m) => (m, "lscpu CPU max MHz"),
        None => (
            field("cpu MHz")?.parse::<f64>().ok()?,
            "cpu MHz of /proc/cpuinfo",
        ),
    };
    let ghz = mhz / 1000.0;
    let fma = 2.0;
    let peak = fma * lanes * 2.0 * ghz * threads as f64;
    let cpu = format!(
        "{}, family {} model {}",
        field("model name").unwrap_or("?"),
        field("cpu family").unwrap_or("?"),
        field("model").unwrap_or("?")
    );
    Some((
        peak,
        format!(
            "{fma} FMA units per core (assumed) x {lanes} fp32 lanes ({isa}) x 2 flops x \
             {ghz:.2} GHz ({clock}) x {threads} core(s); {cpu}"
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const ZEN3: &str = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\n\
        model\t\t: 1\nmodel name\t: AMD EPYC\ncpu MHz\t\t: 2445.412\n\
        flags\t\t: fpu sse2 fma avx avx2 bmi2\n\nprocessor\t: 1\nflags\t\t: avx512f\n";
    const SPR: &str = "processor\t: 0\nvendor_id\t: GenuineIntel\ncpu family\t: 6\n\
        model\t\t: 143\nmodel name\t: Intel(R) Xeon(R) Processor\ncpu MHz\t\t: 2600.000\n\
        flags\t\t: fma avx2 avx512f avx512bw\n";

    #[test]
    fn peak_counts_lanes_from_the_first_processors_flags() {
        let (p, how) = fp32_peak_from(ZEN3, None, 1).expect("Zen 3 has AVX2 and FMA");
        assert!((p - 2.0 * 8.0 * 2.0 * 2.445412).abs() < 1e-9, "{p}");
        assert!(
            how.contains("8 fp32 lanes") && how.contains("family 25 model 1"),
            "{how}"
        );
        let (p, _) = fp32_peak_from(SPR, Some(3000.0), 2).expect("AVX-512");
        assert!((p - 2.0 * 16.0 * 2.0 * 3.0 * 2.0).abs() < 1e-9, "{p}");
        let zen4 = ZEN3.replace("avx2 bmi2", "avx2 avx512f");
        let (p, _) = fp32_peak_from(&zen4, None, 1).expect("Zen 4");
        assert!((p - 2.0 * 8.0 * 2.0 * 2.445412).abs() < 1e-9, "{p}");
        assert!(fp32_peak_from(&ZEN3.replace(" fma", ""), None, 1).is_none());
    }
}
