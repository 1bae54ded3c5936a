//! Real-time figures of the default model for BENCHMARKS.md: fills per second when 1, 2, …
//! threads fill at once through one shared [`Inbetweener`], and the latency of one transition
//! (the last frames of clip A, `--gap` generated frames, the first frames of clip B) per DDIM step
//! count. Both run on the bundled sample clip (`crates/mib-cli/assets/sample.bvh`, 30 fps).
//!
//! ```text
//! cargo run --release -p mib-model --example concurrent_fills -- \
//!     [--threads 1,2] [--fills 24] [--steps 50] [--latency 5,10,20,50] [--reps 21] [--gap 15]
//! ```
//! `--fills` is per thread; each fill is a 50-frame window with a centred gap, its own seed.
//! Latency is the median of `--reps` transitions after two warm-up calls, one thread. Set
//! `RAYON_NUM_THREADS=1` to keep burn-flex's pool from taking the second core.

use std::path::Path;
use std::time::Instant;

use mib_core::{BvhClip, KnownFrames};
use mib_model::{FillOptions, Inbetweener, SamplerKind, Target, TransitionOptions};

struct Args {
    threads: Vec<usize>,
    fills: usize,
    steps: usize,
    latency: Vec<usize>,
    reps: usize,
    gap: usize,
}

fn list(v: &str) -> Result<Vec<usize>, String> {
    v.split(',')
        .map(|s| s.trim().parse().map_err(|e| format!("{s:?}: {e}")))
        .collect()
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        threads: vec![1, 2],
        fills: 24,
        steps: 50,
        latency: vec![5, 10, 20, 50],
        reps: 21,
        gap: 15,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--threads" => a.threads = list(&value()?)?,
            "--fills" => a.fills = value()?.parse().map_err(|e| format!("--fills: {e}"))?,
            "--steps" => a.steps = value()?.parse().map_err(|e| format!("--steps: {e}"))?,
            "--latency" => a.latency = list(&value()?)?,
            "--reps" => a.reps = value()?.parse().map_err(|e| format!("--reps: {e}"))?,
            "--gap" => a.gap = value()?.parse().map_err(|e| format!("--gap: {e}"))?,
            "-h" | "--help" => {
                println!(
                    "concurrent_fills [--threads 1,2] [--fills N] [--steps N] \
                     [--latency 5,10,20,50] [--reps N] [--gap N]"
                );
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    if a.threads.contains(&0) || a.fills == 0 || a.reps == 0 {
        return Err("--threads, --fills and --reps must be at least 1".into());
    }
    Ok(a)
}

fn main() {
    match parse_args().and_then(|a| run(&a).map_err(|e| e.to_string())) {
        Ok(()) => {}
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("../mib-cli/assets/sample.bvh");
    let clip = BvhClip::load(&sample)?;
    let inb = Inbetweener::default_model()?;
    let n = inb.window();
    let window = clip.motion.slice(0..n)?;
    let start = (n - args.gap) / 2;
    let known = KnownFrames::from_gaps(n, &[start..start + args.gap])?;
    let opts = FillOptions {
        sampler: SamplerKind::Ddim { steps: args.steps },
        ..FillOptions::default()
    };
    // Warm up: scratch buffers, packed time terms.
    inb.fill(&Target::Model, &window, &known, &opts)?;

    println!(
        "fills of a {n}-frame window, {}-frame gap, DDIM-{} (per thread: {})",
        args.gap, args.steps, args.fills
    );
    println!("threads  fills/s  ms/fill (wall)");
    for &threads in &args.threads {
        let t0 = Instant::now();
        let results: Vec<Result<(), mib_model::Error>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads)
                .map(|t| {
                    let (inb, window, known, opts) = (&inb, &window, &known, &opts);
                    s.spawn(move || -> Result<(), mib_model::Error> {
                        for i in 0..args.fills {
                            let o = FillOptions {
                                seed: (t * args.fills + i) as u64,
                                ..opts.clone()
                            };
                            std::hint::black_box(inb.fill(&Target::Model, window, known, &o)?);
                        }
                        Ok(())
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| Err(mib_model::Error::Fill("panic".into())))
                })
                .collect()
        });
        for r in results {
            r?;
        }
        let secs = t0.elapsed().as_secs_f64();
        let total = (threads * args.fills) as f64;
        println!(
            "{threads:>7}  {:>7.1}  {:>8.2}",
            total / secs,
            1e3 * secs / total
        );
    }

    // One transition per step count: the sample's first 45 frames, then its frames 70..115.
    let frames = clip.motion.frames();
    if frames < 115 {
        return Err(format!("the sample has {frames} frames, 115 needed").into());
    }
    let a = clip.motion.slice(0..45)?;
    let b = clip.motion.slice(70..115)?;
    println!();
    println!(
        "one transition of {} frames (A: sample 0..45, B: sample 70..115), one thread",
        args.gap
    );
    println!("DDIM steps  median ms  min ms");
    for &steps in &args.latency {
        let opts = TransitionOptions {
            fill: FillOptions {
                sampler: SamplerKind::Ddim { steps },
                ..FillOptions::default()
            },
            ..TransitionOptions::default()
        };
        for _ in 0..2 {
            inb.transition(&Target::Model, &a, &b, args.gap, &opts)?;
        }
        let mut times = Vec::with_capacity(args.reps);
        for _ in 0..args.reps {
            let t0 = Instant::now();
            std::hint::black_box(inb.transition(&Target::Model, &a, &b, args.gap, &opts)?);
            times.push(1e3 * t0.elapsed().as_secs_f64());
        }
        let min = times.iter().copied().fold(f64::INFINITY, f64::min);
        println!("{steps:>10}  {:>9.2}  {min:>6.2}", median(times));
    }
    Ok(())
}
