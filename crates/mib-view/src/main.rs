//! `mib-view`: the command line of the skeleton player. With `--png`, `--gif` or
//! `--contact-sheet` it renders without a window and exits; otherwise it opens the player.
//! Exit codes, the same as `mib`'s: 0 success; 2 refused input (a bad file or argument, a gap
//! the model does not accept) or no graphics adapter; 1 any other failure.

use anyhow::Context as _;
use clap::Parser;
use mib_core::FrameRange;
use mib_model::{FillOptions, Inbetweener, SamplerKind};
use mib_view::fill::{FillMethod, ModelFill};
use mib_view::headless::{Headless, HeadlessOptions, save_png};
use mib_view::scene::{CompareMode, SceneOptions};
use mib_view::{Error, Track};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

/// Play BVH clips and mib's in-betweens; render them to PNG/GIF without a window.
#[derive(Debug, Parser)]
#[command(name = "mib-view", version)]
struct Args {
    /// BVH files to open. A `FILE.mask.json` sidecar beside a file marks its generated frames.
    files: Vec<PathBuf>,
    /// Mask sidecar for the first file (instead of `FILE.mask.json`).
    #[arg(long, value_name = "MASK.json")]
    mask: Option<PathBuf>,
    /// Reference clip to compare against: ghost overlay and per-frame position error.
    #[arg(long, value_name = "REF.bvh")]
    compare: Option<PathBuf>,
    /// Show the reference beside the clips instead of overlaid.
    #[arg(long)]
    side_by_side: bool,
    /// Draw several files on top of each other instead of side by side.
    #[arg(long)]
    overlay: bool,
    /// Camera follows the first clip's root.
    #[arg(long)]
    follow: bool,
    /// No ground grid.
    #[arg(long)]
    no_grid: bool,
    /// Camera yaw in degrees (rotation about the vertical axis).
    #[arg(long, default_value_t = 35.0, allow_negative_numbers = true)]
    yaw: f32,
    /// Camera elevation in degrees.
    #[arg(long, default_value_t = 18.0, allow_negative_numbers = true)]
    pitch: f32,
    /// MSAA samples: 1 or 4.
    #[arg(long, default_value_t = 4, value_parser = parse_msaa)]
    msaa: u32,

    /// Headless: write frame `--frame` as PNG.
    #[arg(long, value_name = "OUT.png")]
    png: Option<PathBuf>,
    /// Headless: write an animated GIF (frames `--from`..`--to`, every `--step`-th).
    #[arg(long, value_name = "OUT.gif")]
    gif: Option<PathBuf>,
    /// Headless: write a grid of `--tiles` evenly spaced frames.
    #[arg(long, value_name = "OUT.png")]
    contact_sheet: Option<PathBuf>,
    /// Frame for `--png`; the window starts at it.
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// First GIF frame.
    #[arg(long, default_value_t = 0)]
    from: usize,
    /// End of the GIF (exclusive); default: the last frame.
    #[arg(long)]
    to: Option<usize>,
    /// GIF frame step.
    #[arg(long, default_value_t = 1)]
    step: usize,
    /// Contact sheet tiles.
    #[arg(long, default_value_t = 12)]
    tiles: usize,
    /// Contact sheet columns.
    #[arg(long, default_value_t = 4)]
    cols: usize,
    /// Picture size for headless output (per tile for contact sheets), or window size.
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    size: Option<(u32, u32)>,

    /// Window: start playing.
    #[arg(long)]
    play: bool,
    /// Window: preselect a fill range A..B, first and last frame included (as in `mib fill`).
    #[arg(long, value_name = "A..B")]
    select: Option<FrameRange>,
    /// Window: fill the `--select` range with this method as soon as it opens.
    #[arg(long, value_name = "METHOD")]
    fill: Option<FillMethod>,
    /// Window: model bundle for the "model" fill method [default: the embedded default model].
    #[arg(long, value_name = "PATH")]
    model: Option<PathBuf>,
    /// Window: sampler of the "model" method: ddim (ddimN for N steps) or ddpm.
    #[arg(long, value_name = "SAMPLER", default_value_t = FillOptions::default().sampler)]
    sampler: SamplerKind,
    /// Window: DDIM steps of the "model" method, instead of the sampler's.
    #[arg(long, value_name = "N")]
    steps: Option<usize>,
    /// Window: seed of the "model" method.
    #[arg(long, default_value_t = FillOptions::default().seed)]
    seed: u64,
    /// Window: show the root-trajectory plots.
    #[arg(long)]
    plots: bool,
    /// Window: print the frame rate to stderr once a second.
    #[arg(long)]
    fps_log: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or("expected WxH, e.g. 640x480")?;
    let w: u32 = w.trim().parse().map_err(|e| format!("width: {e}"))?;
    let h: u32 = h.trim().parse().map_err(|e| format!("height: {e}"))?;
    if w == 0 || h == 0 || w > 8192 || h > 8192 {
        return Err(format!("{w}x{h} outside 1..=8192"));
    }
    Ok((w, h))
}

fn parse_msaa(s: &str) -> Result<u32, String> {
    match s.trim() {
        "1" => Ok(1),
        "4" => Ok(4),
        _ => Err(format!("'{s}': MSAA samples must be 1 or 4")),
    }
}

/// Loads `--model PATH` (an error if it fails) or the embedded default model (a warning if it
/// fails: the baselines still work).
fn load_model(args: &Args) -> anyhow::Result<Option<ModelFill>> {
    let (model, name) = match &args.model {
        Some(p) => {
            let bytes = std::fs::read(p).map_err(|error| Error::Io {
                path: p.clone(),
                error,
            })?;
            let model = Inbetweener::from_bytes(bytes)
                .map_err(Error::from)
                .with_context(|| format!("loading model {}", p.display()))?;
            let name = p.file_name().map_or_else(
                || p.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            (model, name)
        }
        None => match Inbetweener::default_model() {
            Ok(m) => (m, "default".to_string()),
            Err(e) => {
                eprintln!(
                    "mib-view: warning: the embedded model did not load ({e}); only the baselines are offered"
                );
                return Ok(None);
            }
        },
    };
    let sampler = match args.steps {
        Some(steps) => args.sampler.with_steps(steps),
        None => args.sampler,
    };
    Ok(Some(ModelFill {
        model: Arc::new(model),
        name,
        sampler,
        seed: args.seed,
    }))
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(ToString::to_string).collect();
            eprintln!("mib-view: error: {}", chain.join(": "));
            let bad_input = e.chain().any(|c| {
                c.downcast_ref::<Error>()
                    .is_some_and(|e| e.is_bad_input() || matches!(e, Error::NoAdapter(_)))
            });
            ExitCode::from(if bad_input { 2 } else { 1 })
        }
    }
}

fn load(args: &Args) -> anyhow::Result<(Vec<Track>, Option<Track>)> {
    let mut tracks = Vec::new();
    for (i, f) in args.files.iter().enumerate() {
        let mask = if i == 0 { args.mask.as_deref() } else { None };
        // mib-core's errors name the file (and line) already.
        tracks.push(Track::load(f, mask)?);
    }
    if args.mask.is_some() && args.files.is_empty() {
        anyhow::bail!(Error::InvalidArgument("--mask needs a BVH file".into()));
    }
    let reference = match &args.compare {
        Some(r) => Some(
            Track::load(r, None).with_context(|| format!("loading reference {}", r.display()))?,
        ),
        None => None,
    };
    Ok((tracks, reference))
}

/// `--png`, `--gif` and `--contact-sheet`: pictures without a window.
fn render_headless(
    args: &Args,
    tracks: &[Track],
    reference: Option<&Track>,
    scene: SceneOptions,
    camera: mib_view::scene::Camera,
) -> anyhow::Result<()> {
    let (width, height) = args.size.unwrap_or((640, 480));
    let opts = HeadlessOptions {
        width,
        height,
        samples: args.msaa,
        scene,
        follow: args.follow,
        camera,
    };
    let refs: Vec<&Track> = tracks.iter().collect();
    let mut h = Headless::new(refs, reference, opts)?;
    if let Some(p) = &args.png {
        h.write_png(args.frame, p)?;
        eprintln!(
            "wrote {} (frame {}, {})",
            p.display(),
            args.frame,
            h.adapter()
        );
    }
    if let Some(p) = &args.gif {
        let to = args.to.unwrap_or(h.frames());
        let n = h.write_gif(args.from..to, args.step, p)?;
        eprintln!("wrote {} ({n} frames, {})", p.display(), h.adapter());
    }
    if let Some(p) = &args.contact_sheet {
        let sheet = h.contact_sheet(args.tiles, args.cols)?;
        save_png(&sheet, p)?;
        eprintln!(
            "wrote {} ({} tiles, {})",
            p.display(),
            args.tiles.min(h.frames()),
            h.adapter()
        );
    }
    Ok(())
}

fn run(args: Args) -> anyhow::Result<()> {
    let (tracks, reference) = load(&args)?;
    let scene = SceneOptions {
        compare: if args.side_by_side {
            CompareMode::SideBySide
        } else {
            CompareMode::Ghost
        },
        spread: !args.overlay,
        grid: !args.no_grid,
        ..SceneOptions::default()
    };
    let camera = mib_view::scene::Camera {
        yaw: args.yaw.to_radians(),
        pitch: args.pitch.to_radians(),
        ..Default::default()
    };
    let headless = args.png.is_some() || args.gif.is_some() || args.contact_sheet.is_some();
    if headless {
        return render_headless(&args, &tracks, reference.as_ref(), scene, camera);
    }

    if args.fill.is_some() && args.select.is_none() {
        anyhow::bail!(Error::InvalidArgument("--fill needs --select A..B".into()));
    }
    let model = load_model(&args)?;
    if args.fill == Some(FillMethod::Model) && model.is_none() {
        anyhow::bail!(Error::InvalidArgument(
            "--fill model: no model is loaded (pass --model PATH)".into()
        ));
    }
    let opts = mib_view::app::ViewerOptions {
        play: args.play,
        frame: args.frame,
        follow: args.follow,
        side_by_side: args.side_by_side,
        select: args.select,
        fill_on_start: args.fill,
        model,
        fps_log: args.fps_log,
        plots: args.plots,
        samples: args.msaa,
        camera,
    };
    let (w, h) = args.size.unwrap_or((1024, 768));
    let native = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default()
            .with_title("mib-view")
            .with_inner_size([w as f32, h as f32])
            .with_drag_and_drop(true),
        ..Default::default()
    };
    let mut app = Some(mib_view::app::ViewerApp::new(tracks, reference, opts));
    eframe::run_native(
        "mib-view",
        native,
        Box::new(move |_cc| {
            let app = app.take().ok_or("the app was already created")?;
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("{e}"))
    .context(
        "opening the window (for pictures without a display use --png, --gif or --contact-sheet)",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn select_names_first_and_last_frame_like_mib_fill() {
        let args =
            Args::try_parse_from(["mib-view", "a.bvh", "--select", "40..54"]).expect("parses");
        assert_eq!(
            args.select,
            Some(FrameRange {
                first: 40,
                last: 54
            })
        );
        assert_eq!(args.select.map(|r| r.len()), Some(15));
        let e = Args::try_parse_from(["mib-view", "a.bvh", "--select", "40:55"])
            .expect_err("the old half-open syntax is refused");
        assert!(e.to_string().contains("both ends included"), "{e}");
        let d = Args::try_parse_from(["mib-view", "a.bvh"]).expect("parses");
        assert_eq!(d.sampler, FillOptions::default().sampler);
        assert_eq!(d.seed, FillOptions::default().seed);
    }
}
