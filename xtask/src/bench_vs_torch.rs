//! `cargo xtask bench-vs-torch`: mib against PyTorch on the same weights, inputs and step counts,
//! in one run. Builds mib's timing binary (`crates/mib-model/examples/bench_fill.rs`, release),
//! then for several rounds runs, alternating (the order flips every round so that a load change
//! on a busy machine hits every side alike), PyTorch CPU eager (`weights_convert/bench_torch.py`,
//! `torch.set_num_threads(N)`) and mib on each side — a burn backend and the UNet's kernels
//! (`flex:mib` = mib's fused kernels on flex, `flex:burn` = burn's own ops) — with
//! `RAYON_NUM_THREADS=N` (the rayon pool of flex, ndarray and mib's kernels) and
//! `MATMUL_NUM_THREADS=N` (ndarray's matrixmultiply).
//! Prints the median of every case per side, the ratio mib / PyTorch, and the achieved GFLOP/s of
//! the UNet's convolutions and linear layers (counted analytically from the bundle's config)
//! against the machine's fp32 peak (from `lscpu` and `/proc/cpuinfo`; see [`fp32_peak`]).

use anyhow::{Context, Result, bail};
use clap::Args;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Options of `cargo xtask bench-vs-torch`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Threads of every side (torch.set_num_threads, RAYON_NUM_THREADS, MATMUL_NUM_THREADS).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Alternating rounds.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// Timed repetitions of each case per round (after one warm-up).
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// mib sides to time, each `BACKEND:KERNELS` (backends flex, ndarray; kernels mib, burn).
    #[arg(long, default_value = "flex:mib,flex:burn,ndarray:mib")]
    sides: String,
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

/// Runs the benchmark and prints the table.
pub fn run(a: &BenchArgs) -> Result<()> {
    let python = Path::new("weights_convert/.venv/bin/python");
    if !python.exists() {
        bail!(
            "{} not found (torch is needed; see weights_convert/README.md)",
            python.display()
        );
    }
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
    let bin = Path::new("target/release/examples/bench_fill");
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
    let backends: Vec<&str> = a.sides.split(',').collect();
    for side in &backends {
        match side.split_once(':') {
            Some(("flex" | "ndarray", "mib" | "burn")) => {}
            _ => bail!("--sides: {side:?} is not BACKEND:KERNELS (flex|ndarray : mib|burn)"),
        }
    }
    let threads = a.threads.to_string();
    // (bundle, case, side) -> every timed repetition.
    let mut times: BTreeMap<(String, String, String), Vec<f64>> = BTreeMap::new();
    for round in 0..a.rounds {
        for t in &targets {
            let mut sides: Vec<Option<&str>> = vec![None];
            sides.extend(backends.iter().map(|b| Some(*b)));
            if round % 2 == 1 {
                sides.reverse();
            }
            for side in sides {
                let mut cmd = match side {
                    None => {
                        let mut c = Command::new(python);
                        c.arg("weights_convert/bench_torch.py").arg(&t.path).args([
                            "--threads",
                            &threads,
                            "--name",
                            t.name,
                        ]);
                        c
                    }
                    Some(side) => {
                        let (backend, kernels) = side.split_once(':').unwrap_or((side, "mib"));
                        let mut c = Command::new(bin);
                        c.args(["--bundle"]).arg(&t.path).args([
                            "--backend",
                            backend,
                            "--kernels",
                            kernels,
                        ]);
                        c
                    }
                };
                cmd.args(["--reps", &a.reps.to_string(), "--cases", &t.cases])
                    .env("RAYON_NUM_THREADS", &threads)
                    .env("MATMUL_NUM_THREADS", &threads)
                    .env("OMP_NUM_THREADS", &threads);
                let out = cmd.output().with_context(|| format!("running {cmd:?}"))?;
                if !out.status.success() {
                    bail!(
                        "{cmd:?} failed: {}",
                        String::from_utf8_lossy(&out.stderr).trim()
                    );
                }
                for line in String::from_utf8_lossy(&out.stdout).lines() {
                    let v: Value = serde_json::from_str(line)
                        .with_context(|| format!("bad timing line {line:?}"))?;
                    let case = v["case"].as_str().unwrap_or("?").to_string();
                    let side = match v["kernels"].as_str() {
                        Some(k) => format!("{}:{k}", v["backend"].as_str().unwrap_or("?")),
                        None => v["backend"].as_str().unwrap_or("?").to_string(),
                    };
                    let entry = times.entry((t.name.into(), case, side)).or_default();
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
    let peak = fp32_peak(a.threads);
    println!(
        "\nthreads {}; {} rounds x {} reps; medians in ms; ratio = mib / PyTorch (< 1: mib faster)",
        a.threads, a.rounds, a.reps
    );
    match &peak {
        Some((gf, how)) => println!(
            "fp32 peak for {} thread(s): {gf:.1} GFLOP/s ({how})",
            a.threads
        ),
        None => println!("fp32 peak: unknown (lscpu gave no clock or no AVX flags)"),
    }
    let mut header = "| bundle | case | GFLOP | torch ms |".to_string();
    for b in &backends {
        header += &format!(" {b} ms | {b}/torch |");
    }
    header += " GFLOP/s torch |";
    for b in &backends {
        header += &format!(" GFLOP/s {b} |");
    }
    println!("\n{header}");
    println!("{}", "|---".repeat(header.matches('|').count() - 1) + "|");
    for t in &targets {
        let flops = unet_flops(&t.path)?;
        for case in t.cases.split(',') {
            let med = |side: &str| {
                times
                    .get(&(t.name.to_string(), case.to_string(), side.to_string()))
                    .map(|v| median(v))
            };
            let gflop = flops * case_forwards(case) * 1e-9;
            let torch = med("torch");
            let mut row = format!("| {} | {case} | {gflop:.2} | {} |", t.name, fmt(torch));
            for b in &backends {
                let m = med(b);
                let ratio = m.zip(torch).map(|(m, t)| m / t);
                row += &format!(" {} | {} |", fmt(m), fmt_ratio(ratio));
            }
            for side in std::iter::once("torch").chain(backends.iter().copied()) {
                let g = med(side).map(|ms| gflop / (ms * 1e-3));
                row += &format!(" {} |", g.map_or("-".into(), |g| format!("{g:.1}")));
            }
            println!("{row}");
        }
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

/// The fp32 peak of `threads` cores: FMA units × fp32 lanes × 2 flops × clock × cores. Lanes are
/// 16 with AVX-512F, 8 with AVX2; Xeons with AVX-512 have 2 FMA units per core (Skylake-SP Gold
/// and later; Sapphire Rapids). The clock is the `cpu MHz` of `/proc/cpuinfo` (the nominal
/// clock a VM reports; turbo can exceed it, so the peak is approximate).
pub fn fp32_peak(threads: usize) -> Option<(f64, String)> {
    let lscpu = Command::new("lscpu").output().ok()?;
    let lscpu = String::from_utf8_lossy(&lscpu.stdout).to_string();
    let lanes = if lscpu.contains("avx512f") {
        16.0
    } else if lscpu.contains("avx2") {
        8.0
    } else {
        return None;
    };
    let mhz = lscpu
        .lines()
        .find(|l| l.starts_with("CPU max MHz:"))
        .and_then(|l| l.split(':').nth(1)?.trim().parse::<f64>().ok())
        .or_else(|| {
            let c = std::fs::read_to_string("/proc/cpuinfo").ok()?;
            c.lines()
                .find(|l| l.starts_with("cpu MHz"))
                .and_then(|l| l.split(':').nth(1)?.trim().parse::<f64>().ok())
        })?;
    let ghz = mhz / 1000.0;
    let fma = 2.0;
    let peak = fma * lanes * 2.0 * ghz * threads as f64;
    Some((
        peak,
        format!(
            "{fma} FMA units x {lanes} fp32 lanes x 2 flops x {ghz:.2} GHz x {threads} core(s)"
        ),
    ))
}
