//! `mib fill`: generates the missing frames of a BVH clip with a model and writes the result
//! (atomically) with a mask sidecar saying which frames were generated.

use crate::cli::FillArgs;
use crate::model;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use mib_core::{
    BvhClip, KnownFrames, MaskSidecar, ModelProvenance, write_atomic, write_bvh_string,
};
use mib_model::{FillOptions, GainCheck, Inbetweener, Progress, RootSource, Target};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The bundled sample clip (Bandai-Namco-2, CC BY-NC 4.0; see `assets/README.md`).
const SAMPLE: &str = include_str!("../../assets/sample.bvh");
const SAMPLE_NAME: &str = "sample clip (Bandai-Namco-2 walk-turn-left_active_009, CC BY-NC 4.0)";
/// Length of the demo gap.
const DEMO_GAP: usize = 15;

/// The known-frame mask from `--gap`/`--keyframes` (or the demo gap), checked against the clip;
/// the model's own rules are checked by the model.
fn mask(args: &FillArgs, frames: usize, demo: bool) -> Result<KnownFrames> {
    if demo && args.gaps.is_empty() && args.keyframes.is_none() {
        let start = (frames - DEMO_GAP) / 2;
        return Ok(KnownFrames::from_gaps(frames, &[start..start + DEMO_GAP])?);
    }
    if let Some(list) = &args.keyframes {
        return KnownFrames::parse_keyframes(frames, list).context("--keyframes");
    }
    if args.gaps.is_empty() {
        bail!("say which frames to generate: --gap A..B (repeatable) or --keyframes LIST");
    }
    KnownFrames::parse_gaps(frames, &args.gaps).context("--gap")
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
    let (model, model_name) = model::load(args.model.model.as_deref())?;
    let frames = clip.motion.frames();
    if demo && frames < DEMO_GAP + 2 {
        bail!("the sample clip is too short");
    }
    let known = mask(&args, frames, demo)?;
    let mut opts = model::options(&args.model);
    let target =
        model::target(&model, &clip, &known, &args.map).with_context(|| input_name.clone())?;
    // Every rule of the model, before anything runs or is written.
    model.check(&target, &clip.motion, &known, &opts)?;
    note_long_gaps(&model, &clip, &known);
    let check = if args.model.checks_gain(!target.is_model()) {
        let check = gain_check(&model, &target, &clip, &known, &opts)?;
        opts.residual_gain = check.gain();
        Some(check)
    } else {
        None
    };

    let mut bar = SamplingBar::new();
    let filled =
        model.fill_with_progress(&target, &clip.motion, &known, &opts, &mut |p| bar.show(p))?;
    let fill_seconds = bar.finish();

    let text = write_bvh_string(&clip.skeleton, &filled, Some(&clip.source))?;
    let provenance = ModelProvenance {
        sampler: opts.sampler.name().to_string(),
        steps: model.sampler_steps(opts.sampler),
        seed: opts.seed,
        model: model_name.clone(),
    };
    // The sidecar travels with the output: it names the input by its file name, not by a path
    // of this machine's.
    let input_file = args
        .input
        .as_deref()
        .and_then(Path::file_name)
        .map_or_else(|| input_name.clone(), |n| n.to_string_lossy().into_owned());
    let sidecar = MaskSidecar::new(&known, input_file.as_str(), "model", Some(provenance))
        .write_beside(&args.output)?;
    write_atomic(&args.output, text.as_bytes())?;
    let report = Report {
        args: &args,
        model: &model,
        model_name: &model_name,
        clip: &clip,
        input_name: &input_name,
        known: &known,
        opts: &opts,
        target: &target,
        check: check.as_ref(),
        sidecar: &sidecar,
        fill_seconds,
        seconds: started.elapsed().as_secs_f64(),
    };
    if args.json {
        report.json()
    } else {
        report.text()
    }
}

/// Says so, on stderr, for each gap beyond the model's own length: filled in pieces.
fn note_long_gaps(model: &Inbetweener, clip: &BvhClip, known: &KnownFrames) {
    let limit = model.gap_limit(clip.motion.frame_time());
    for g in known.ranges().iter().filter(|g| g.len() > limit.frames) {
        eprintln!(
            "note: gap {g} ({} frames) is longer than the model's {} frames ({:.2} s): filled in \
             overlapping pieces, the trajectory planned between its keys ({LONG_GAPS})",
            g.len(),
            limit.frames,
            limit.seconds
        );
    }
}

/// The residual gain judged on the clip's own known frames, at its longest gap.
fn gain_check(
    model: &Inbetweener,
    target: &Target,
    clip: &BvhClip,
    known: &KnownFrames,
    opts: &FillOptions,
) -> Result<GainCheck> {
    let longest = known.ranges().iter().map(|g| g.len()).max().unwrap_or(1);
    let seconds = longest as f64 * clip.motion.frame_time();
    Ok(model.check_gain(target, &clip.motion, known, seconds, opts)?)
}

/// A progress bar for the sampling, shown only when the fill takes more than a moment.
struct SamplingBar {
    bar: Option<ProgressBar>,
    start: Instant,
}

impl SamplingBar {
    fn new() -> Self {
        SamplingBar {
            bar: None,
            start: Instant::now(),
        }
    }

    fn show(&mut self, p: Progress) {
        if self.bar.is_none() && self.start.elapsed() > Duration::from_millis(400) {
            let pb = ProgressBar::new(p.steps as u64);
            if let Ok(style) =
                ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} steps {elapsed_precise}")
            {
                pb.set_style(style.progress_chars("=> "));
            }
            self.bar = Some(pb);
        }
        if let Some(pb) = &self.bar {
            pb.set_length(p.steps as u64);
            pb.set_position(p.step as u64);
            pb.set_message(format!("sampling (window batch {})", p.batches_done + 1));
        }
    }

    /// Clears the bar; the seconds since the fill started.
    fn finish(self) -> f64 {
        if let Some(pb) = self.bar {
            pb.finish_and_clear();
        }
        self.start.elapsed().as_secs_f64()
    }
}

/// What `mib fill` did, for its summary.
struct Report<'a> {
    args: &'a FillArgs,
    model: &'a Inbetweener,
    model_name: &'a str,
    clip: &'a BvhClip,
    input_name: &'a str,
    known: &'a KnownFrames,
    opts: &'a FillOptions,
    target: &'a Target,
    check: Option<&'a GainCheck>,
    sidecar: &'a Path,
    fill_seconds: f64,
    seconds: f64,
}

impl Report<'_> {
    /// Where the root trajectory came from.
    fn root(&self) -> &'static str {
        match self.opts.root {
            RootSource::Interpolation => "interp",
            _ if self.model.has_lstm() => "lstm",
            _ => "interp",
        }
    }

    /// The summary as one JSON object (`--json`).
    fn json(&self) -> Result<()> {
        let opts = self.opts;
        let summary = json!({
            "input": self.input_name,
            "output": self.args.output.display().to_string(),
            "mask": self.sidecar.display().to_string(),
            "frames": self.clip.motion.frames(),
            "generated_frames": self.known.generated_count(),
            "gaps": self.known.ranges(),
            "model": self.model_name,
            "sampler": opts.sampler.name(),
            "steps": self.model.sampler_steps(opts.sampler),
            "seed": opts.seed,
            "root": self.root(),
            "backend": opts.backend.name(),
            "kernels": opts.kernels.name(),
            "residual_gain": opts.residual_gain,
            "gain_check": self.check.map(|c| json!({
                "test_windows": c.windows(),
                "candidates": mib_model::GAIN_CANDIDATES,
                "mean_errors": c.mean_errors(),
            })),
            "retargeted": !self.target.is_model(),
            "fill_seconds": self.fill_seconds,
            "seconds": self.seconds,
        });
        outln!("{}", serde_json::to_string_pretty(&summary)?)?;
        Ok(())
    }

    /// The summary for a person.
    fn text(&self) -> Result<()> {
        let (opts, motion) = (self.opts, &self.clip.motion);
        let gap_list: Vec<String> = self
            .known
            .ranges()
            .iter()
            .map(ToString::to_string)
            .collect();
        outln!("mib fill")?;
        outln!(
            "  input:     {}, {} frames at {:.0} fps",
            self.input_name,
            motion.frames(),
            1.0 / motion.frame_time()
        )?;
        outln!(
            "  generated: {} frames (gaps {}, first and last frames included)",
            self.known.generated_count(),
            gap_list.join(", ")
        )?;
        outln!(
            "  model:     {} · sampler {}, {} steps · seed {} · root {} · backend {} ({} kernels)",
            self.model_name,
            opts.sampler.name(),
            self.model.sampler_steps(opts.sampler),
            opts.seed,
            self.root(),
            opts.backend.name(),
            opts.kernels.name()
        )?;
        if let Some(ch) = self.target.character() {
            let roles = mib_core::Role::ALL
                .iter()
                .filter(|r| ch.map().joint(**r).is_some())
                .count();
            let rate = match self.model.frame_time() {
                Some(t) if !self.model.runs_at_rate(motion.frame_time()) => format!(
                    "; {:.4} fps resampled to the model's {:.0} fps and back",
                    1.0 / motion.frame_time(),
                    1.0 / t
                ),
                _ => String::new(),
            };
            outln!(
                "  skeleton:  retargeted to the model's ({roles} roles mapped, {} other joints \
                 interpolated; `mib info --humanoid` shows the map){rate}",
                ch.map().unmapped().len()
            )?;
        }
        if let Some(c) = self.check {
            match c.mean_errors() {
                Some(e) => outln!(
                    "  gain:      {} (checked on {} test gaps hidden in the clip's known frames; \
                     mean joint error {:.2} / {:.2} / {:.2} for gains {:?})",
                    opts.residual_gain,
                    c.windows(),
                    e[0],
                    e[1],
                    e[2],
                    mib_model::GAIN_CANDIDATES
                )?,
                None => outln!(
                    "  gain:      {} (no known stretch of one model window to check on)",
                    opts.residual_gain
                )?,
            }
        }
        outln!(
            "  time:      {:.2} s sampling, {:.2} s in all",
            self.fill_seconds,
            self.seconds
        )?;
        let output = self.args.output.display();
        outln!("  output:    {output} (mask: {})", self.sidecar.display())?;
        outln!("  watch it:  cargo run --release -p mib-view -- {output}")?;
        Ok(())
    }
}

/// Where `mib fill`'s note on a long gap points: with the default model the pieces beat
/// interpolation at 45, 60 and 90 frames on L2Q, L2P, NPSS and world-space joint error.
const LONG_GAPS: &str = "measured to 90 frames at 30 fps in MODEL_CARD.md, \"Long gaps\"";
