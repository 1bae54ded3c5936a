//! `mib fill`: generates the missing frames of a BVH clip with a model and writes the result
//! (atomically) with a mask sidecar saying which frames were generated.

use crate::cli::FillArgs;
use crate::model;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use mib_core::{BvhClip, KnownFrames, write_atomic, write_bvh_string};
use serde_json::json;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The bundled sample clip (Bandai-Namco-2, CC BY-NC 4.0; see `assets/README.md`).
const SAMPLE: &str = include_str!("../../assets/sample.bvh");
const SAMPLE_NAME: &str = "sample clip (Bandai-Namco-2 walk-turn-left_active_009, CC BY-NC 4.0)";
/// Length of the demo gap.
const DEMO_GAP: usize = 15;

/// Parses `A..B` (both included) into a half-open range.
fn parse_range(s: &str) -> Result<Range<usize>> {
    let (a, b) = s
        .split_once("..")
        .with_context(|| format!("'{s}' is not a frame range; write A..B, for example 40..54"))?;
    let num = |t: &str| -> Result<usize> {
        t.trim()
            .parse()
            .with_context(|| format!("'{s}': '{t}' is not a frame number"))
    };
    let (a, b) = (num(a)?, num(b.trim_start_matches('='))?);
    if b < a {
        bail!("gap {s}: the end comes before the start");
    }
    Ok(a..b + 1)
}

fn show(r: &Range<usize>) -> String {
    format!("{}..{}", r.start, r.end - 1)
}

/// The known-frame mask from `--gap`/`--keyframes`, with every rule checked.
fn mask(args: &FillArgs, frames: usize, max_gap: usize, demo: bool) -> Result<KnownFrames> {
    let gaps: Vec<Range<usize>> = if demo && args.gaps.is_empty() && args.keyframes.is_none() {
        let start = (frames - DEMO_GAP) / 2;
        vec![start..start + DEMO_GAP]
    } else if let Some(list) = &args.keyframes {
        let mut keys = Vec::new();
        for item in list.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            if item.contains("..") {
                keys.extend(parse_range(item)?);
            } else {
                keys.push(
                    item.parse::<usize>()
                        .with_context(|| format!("--keyframes: '{item}' is not a frame number"))?,
                );
            }
        }
        if let Some(k) = keys.iter().find(|&&k| k >= frames) {
            bail!(
                "--keyframes: frame {k} is outside the clip's {frames} frames (0..{})",
                frames - 1
            );
        }
        KnownFrames::from_keyframes(frames, &keys)?.gaps()
    } else if args.gaps.is_empty() {
        bail!("say which frames to generate: --gap A..B (repeatable) or --keyframes LIST");
    } else {
        args.gaps
            .iter()
            .map(|g| parse_range(g))
            .collect::<Result<_>>()?
    };
    let mut sorted = gaps.clone();
    sorted.sort_by_key(|g| g.start);
    for g in &sorted {
        if g.end > frames {
            bail!(
                "gap {} is outside the clip's {frames} frames (0..{})",
                show(g),
                frames - 1
            );
        }
        if g.start == 0 {
            bail!(
                "gap {} touches the clip's first frame; frame 0 must be kept",
                show(g)
            );
        }
        if g.end == frames {
            bail!(
                "gap {} touches the clip's last frame; frame {} must be kept",
                show(g),
                frames - 1
            );
        }
        if g.len() > max_gap {
            bail!(
                "gap {} is {} frames long; the model supports gaps of at most {max_gap} frames",
                show(g),
                g.len()
            );
        }
    }
    for w in sorted.windows(2) {
        if w[1].start < w[0].end {
            bail!("gaps {} and {} overlap", show(&w[0]), show(&w[1]));
        }
    }
    Ok(KnownFrames::from_gaps(frames, &sorted)?)
}

/// Whether two paths name the same file (the output need not exist yet).
fn same_file(a: &Path, b: &Path) -> bool {
    let canon = |p: &Path| -> Option<PathBuf> {
        let parent = p
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Some(parent.canonicalize().ok()?.join(p.file_name()?))
    };
    match (canon(a), canon(b)) {
        (Some(x), Some(y)) => x == y,
        _ => false,
    }
}

/// Runs `mib fill`.
pub fn run(args: FillArgs) -> Result<()> {
    let started = Instant::now();
    let demo = args.input.is_none();
    let (clip, input_name) = match &args.input {
        Some(p) => (BvhClip::load(p)?, p.display().to_string()),
        None => (
            BvhClip::parse(SAMPLE.as_bytes(), Path::new("sample.bvh"))?,
            SAMPLE_NAME.to_string(),
        ),
    };
    if let Some(input) = &args.input
        && same_file(input, &args.output)
    {
        bail!(
            "{}: the output would overwrite the input; choose another -o",
            args.output.display()
        );
    }
    if args.output.exists() && !args.force {
        bail!(
            "{}: already exists (use --force to overwrite)",
            args.output.display()
        );
    }
    let (model, model_name) = model::load(args.model.as_deref())?;
    if let Err(e) = model.check_skeleton(&clip.skeleton) {
        bail!("{input_name}: the skeleton does not match the model ({e})");
    }
    let frames = clip.motion.frames();
    let max_gap = model.max_gap().unwrap_or(model.window() - 2);
    if demo && frames < DEMO_GAP + 2 {
        bail!("the sample clip is too short");
    }
    let known = mask(&args, frames, max_gap, demo)?;
    let opts = model::options(
        &args.sampler,
        args.steps,
        args.seed,
        args.root.as_deref(),
        &args.backend,
        &args.kernels,
        &model,
    )?;
    let (sampler, steps) = model::sampler_name(&opts, &model);

    // A progress bar, shown only when the fill takes more than a moment.
    let mut bar: Option<ProgressBar> = None;
    let fill_start = Instant::now();
    let filled = model.fill_with_progress(&clip.motion, &known, &opts, &mut |p| {
        if bar.is_none() && fill_start.elapsed() > Duration::from_millis(400) {
            let pb = ProgressBar::new(p.steps as u64);
            if let Ok(style) =
                ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} steps {elapsed_precise}")
            {
                pb.set_style(style.progress_chars("=> "));
            }
            bar = Some(pb);
        }
        if let Some(pb) = &bar {
            pb.set_length(p.steps as u64);
            pb.set_position(p.step as u64);
            pb.set_message(format!("sampling (window batch {})", p.batches_done + 1));
        }
    })?;
    if let Some(pb) = bar {
        pb.finish_and_clear();
    }
    let fill_seconds = fill_start.elapsed().as_secs_f64();

    let text = write_bvh_string(&clip.skeleton, &filled, Some(&clip.source))?;
    let gaps = known.gaps();
    let generated: Vec<usize> = (0..frames).filter(|&f| !known.is_known(f)).collect();
    let root = match opts.root {
        mib_model::RootSource::Interpolation => "interp",
        _ if model.has_lstm() => "lstm",
        _ => "interp",
    };
    let sidecar = PathBuf::from(format!("{}.mask.json", args.output.display()));
    let mask_doc = json!({
        "format_version": 1,
        "frames": frames,
        "generated": generated,
        "gaps": gaps.iter().map(|g| [g.start, g.end]).collect::<Vec<_>>(),
        "input": input_name,
        "method": "model",
        "sampler": sampler, "steps": steps, "seed": args.seed,
        "model": model_name,
    });
    write_atomic(
        &sidecar,
        serde_json::to_string_pretty(&mask_doc)?.as_bytes(),
    )?;
    write_atomic(&args.output, text.as_bytes())?;
    let seconds = started.elapsed().as_secs_f64();

    if args.json {
        let summary = json!({
            "input": input_name,
            "output": args.output.display().to_string(),
            "mask": sidecar.display().to_string(),
            "frames": frames,
            "generated_frames": generated.len(),
            "gaps": gaps.iter().map(|g| [g.start, g.end - 1]).collect::<Vec<_>>(),
            "model": model_name,
            "sampler": sampler, "steps": steps, "seed": args.seed, "root": root,
            "backend": opts.backend.name(),
            "kernels": opts.kernels.name(),
            "fill_seconds": fill_seconds,
            "seconds": seconds,
        });
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    let gap_list: Vec<String> = gaps.iter().map(show).collect();
    println!("mib fill");
    println!(
        "  input:     {input_name}, {frames} frames at {:.0} fps",
        1.0 / clip.motion.frame_time()
    );
    println!(
        "  generated: {} frames (gaps {}, ends included)",
        generated.len(),
        gap_list.join(", ")
    );
    println!(
        "  model:     {model_name} · sampler {sampler}, {steps} steps · seed {} · root {root} · backend {} ({} kernels)",
        args.seed,
        opts.backend.name(),
        opts.kernels.name()
    );
    println!("  time:      {fill_seconds:.2} s sampling, {seconds:.2} s in all");
    println!(
        "  output:    {} (mask: {})",
        args.output.display(),
        sidecar.display()
    );
    println!(
        "  watch it:  cargo run --release -p mib-view -- {}",
        args.output.display()
    );
    Ok(())
}
