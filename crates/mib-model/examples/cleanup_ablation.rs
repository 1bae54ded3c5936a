//! Which stage of the feet clean-up moves which number: samples the default model (or `--model`,
//! with the default model's L2P statistics) once per gap on
//! the seed protocol's windows of a directory of clips on the model's skeleton (the val split),
//! then runs the clean-up with each set of stages on the same samples and prints L2Q, L2P, NPSS
//! and the physical measures of each, with the capture and the raw output as reference rows.
//!
//! ```text
//! cargo run --release -p mib-model --example cleanup_ablation -- DIR \
//!     [--gaps 5,15,30] [--every 1] [--steps 5] [--seed 0] [--skate] [--model BUNDLE] \
//!     [--variant NAME:key=value,...]...
//! ```
//! `air` is the share of generated frames whose lowest foot joint is more than 3 cm above the
//! capture's floor (both feet off the ground: a flight phase, or a floating body).
//!
//! The rows are the capture, the raw output, each stage alone, the stages after the boundary
//! pass added one by one, the default clean-up (every stage), and each `--variant` (settings
//! from the default's, `examples/common/variant.rs`).
//!
//! `--skate` also splits the cleaned output's foot skate by where it comes from: (joint, frame)
//! pairs held in contact at both ends of the step, at one end (blending in or out), or at none.
//! The clean-up's time per window is printed for the full clean-up.

use std::path::{Path, PathBuf};
use std::time::Instant;

use mib_core::metrics::evaluated_frames;
use mib_core::physics::{CONTACT_HEIGHT_CM, floor_height, foot_joints};
use mib_core::window::canonical_windows;
use mib_core::{
    BvhClip, Canonical, FeetCleanup, HumanoidMap, KnownFrames, MetricsAccumulator, Motion,
    PhysicsAccumulator, Protocol, ProtocolKind, Skeleton, forward_kinematics,
};
use mib_model::{DEFAULT_DDIM_STEPS, FillOptions, Inbetweener, SamplerKind, Target};

#[path = "common/variant.rs"]
mod variant;
use variant::variant;

struct Args {
    dir: PathBuf,
    gaps: Vec<usize>,
    every: usize,
    steps: usize,
    seed: u64,
    skate: bool,
    model: Option<PathBuf>,
    variants: Vec<(String, FeetCleanup)>,
}

fn parse_args() -> Result<Args, String> {
    let mut dir = None;
    let mut a = Args {
        dir: PathBuf::new(),
        gaps: vec![5, 15, 30],
        every: 1,
        steps: DEFAULT_DDIM_STEPS,
        seed: 0,
        skate: false,
        model: None,
        variants: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--gaps" => {
                a.gaps = value()?
                    .split(',')
                    .map(|s| s.trim().parse().map_err(|e| format!("--gaps {s:?}: {e}")))
                    .collect::<Result<_, _>>()?
            }
            "--every" => a.every = value()?.parse().map_err(|e| format!("--every: {e}"))?,
            "--steps" => a.steps = value()?.parse().map_err(|e| format!("--steps: {e}"))?,
            "--seed" => a.seed = value()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--model" => a.model = Some(value()?.into()),
            "--variant" => a
                .variants
                .push(variant(&value()?).map_err(|e| e.to_string())?),
            "--skate" => a.skate = true,
            "-h" | "--help" => {
                println!(
                    "cleanup_ablation DIR [--gaps 5,15,30] [--every N] [--steps N] [--seed N] [--skate] [--model BUNDLE] [--variant NAME:key=value,...]"
                );
                std::process::exit(0);
            }
            _ if !flag.starts_with('-') && dir.is_none() => dir = Some(PathBuf::from(flag)),
            _ => return Err(format!("unknown argument {flag:?}")),
        }
    }
    a.dir = dir.ok_or("give the directory of clips (for example data/bandai2/val)")?;
    if a.every == 0 {
        return Err("--every must be at least 1".into());
    }
    Ok(a)
}

fn bvh_files(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let p = entry?.path();
        if p.is_dir() {
            bvh_files(&p, out)?;
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")) {
            out.push(p);
        }
    }
    Ok(())
}

/// The stages of each row: each stage alone where it makes sense alone, then added one by one.
fn variants() -> Vec<(String, FeetCleanup)> {
    let none = FeetCleanup {
        boundaries: false,
        lift: false,
        glide: false,
        pin: false,
        ..FeetCleanup::default()
    };
    let with = |boundaries, lift, glide, pin| FeetCleanup {
        boundaries,
        lift,
        glide,
        pin,
        ..none
    };
    [
        ("boundaries", with(true, false, false, false)),
        ("lift", with(false, true, false, false)),
        ("pin", with(false, false, false, true)),
        ("lift+pin", with(false, true, false, true)),
        ("lift+glide+pin", with(false, true, true, true)),
        ("all (default)", FeetCleanup::default()),
    ]
    .into_iter()
    .map(|(name, c)| (name.to_string(), c))
    .collect()
}

/// The skeleton of the clips under `paths` and their canonicalised windows under `protocol`.
fn seed_windows(
    model: &Inbetweener,
    protocol: &Protocol,
    paths: &[PathBuf],
) -> Result<(Skeleton, Vec<Motion>), Box<dyn std::error::Error>> {
    let mut windows = Vec::new();
    let mut skeleton = None;
    for p in paths {
        let clip = BvhClip::load(p)?;
        model.check_skeleton(&clip.skeleton)?;
        let resolved = Canonical {
            facing_frame: protocol.facing_frame,
            ..Canonical::default()
        }
        .resolve(&clip.skeleton, &clip.motion)?;
        let starts = protocol.window_starts(clip.motion.frames());
        windows.extend(canonical_windows(
            &clip.skeleton,
            &clip.motion,
            &starts,
            protocol.window,
            &resolved,
        )?);
        skeleton.get_or_insert(clip.skeleton);
    }
    let skeleton = skeleton.ok_or("no clip")?;
    Ok((skeleton, windows))
}

/// What a row of the table measures against: the windows' truth and the evaluation's setting.
struct Rows<'a> {
    windows: &'a [Motion],
    skeleton: &'a Skeleton,
    map: &'a HumanoidMap,
    ground: &'a mib_core::Ground,
    stats: &'a mib_core::PosStats,
}

impl Rows<'_> {
    /// One row: the metrics, the physics and the share of frames in the air of `preds`.
    fn print(
        &self,
        label: &str,
        case: &mib_core::protocol::Case,
        preds: &[Motion],
    ) -> Result<(), Box<dyn std::error::Error>> {
        let frames = evaluated_frames(&case.known);
        let mut acc = MetricsAccumulator::new();
        let mut phys = PhysicsAccumulator::new();
        // Frames with every foot joint more than CONTACT_HEIGHT_CM above the floor.
        let feet = foot_joints(self.map);
        let (mut air, mut n) = (0usize, 0usize);
        for (t, p) in self.windows.iter().zip(preds) {
            acc.add(self.skeleton, t, p, &frames, self.stats)?;
            phys.add(self.skeleton, self.map, self.ground, t, p, &case.known)?;
            let tg = forward_kinematics(self.skeleton, t)?;
            let pg = forward_kinematics(self.skeleton, p)?;
            let floor = floor_height(&tg, &feet, self.ground, 0..t.frames()).ok_or("no feet")?;
            for &f in &frames {
                let lowest = floor_height(&pg, &feet, self.ground, [f]).ok_or("no feet")?;
                air += usize::from(lowest - floor > CONTACT_HEIGHT_CM * self.ground.units_per_cm);
                n += 1;
            }
        }
        let (m, ph) = (acc.finish(), phys.finish());
        let air = air as f64 / n.max(1) as f64;
        println!(
            "{label:<14} {:>4} {:>9.5} {:>9.5} {:>9.6} {:>8.2} {:>8.3} {:>8.3} {:>7.3} {:>6.2} {air:>6.3}",
            case.gap,
            m.l2q,
            m.l2p,
            m.npss,
            ph.foot_skate,
            ph.skating_frames,
            ph.penetration,
            ph.penetrating_frames,
            ph.boundary_pop
        );
        Ok(())
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let model = match &args.model {
        Some(p) => Inbetweener::from_bytes(std::fs::read(p)?)?,
        None => Inbetweener::default_model()?,
    };
    let mut paths = Vec::new();
    bvh_files(&args.dir, &mut paths)?;
    paths.sort();
    if paths.is_empty() {
        return Err(format!("no .bvh file under {}", args.dir.display()).into());
    }
    let protocol = Protocol::new(ProtocolKind::Seed, Some(&args.gaps))?;
    let (skeleton, windows) = seed_windows(&model, &protocol, &paths)?;
    let windows: Vec<Motion> = windows.into_iter().step_by(args.every).collect();
    let map = HumanoidMap::detect(&skeleton, None)?;
    let ground = model.ground(&Target::Model);
    let stats = Inbetweener::default_model()?
        .meta()
        .stats
        .clone()
        .ok_or("the model has no L2P statistics")?;
    let opts = FillOptions {
        sampler: SamplerKind::Ddim { steps: args.steps },
        seed: args.seed,
        cleanup: None,
        ..FillOptions::default()
    };
    println!(
        "{} windows from {} clips, DDIM-{}, seed {}",
        windows.len(),
        paths.len(),
        args.steps,
        args.seed
    );
    println!(
        "{:<14} {:>4} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>7} {:>6} {:>6}",
        "stages", "gap", "L2Q", "L2P", "NPSS", "skate", "skating", "below", "below>1", "pop", "air"
    );
    let rows = Rows {
        windows: &windows,
        skeleton: &skeleton,
        map: &map,
        ground: &ground,
        stats: &stats,
    };
    for case in &protocol.cases {
        let masks = vec![case.known.clone(); windows.len()];
        let raw = model.fill_many(&windows, &masks, &opts, &mut |_| {})?;
        let row = |label: &str, preds: &[Motion]| rows.print(label, case, preds);
        row("capture", &windows)?;
        row("raw", &raw)?;
        for (label, cleanup) in variants().into_iter().chain(args.variants.iter().cloned()) {
            let mut cleaned = raw.clone();
            let mut contacts = Vec::with_capacity(cleaned.len());
            let start = Instant::now();
            for c in cleaned.iter_mut() {
                contacts.push(model.clean_up(&Target::Model, c, &case.known, &cleanup)?);
            }
            let ms = start.elapsed().as_secs_f64() * 1e3 / cleaned.len() as f64;
            row(&label, &cleaned)?;
            if cleanup == FeetCleanup::default() {
                println!("{:<14} {:>4} clean-up {ms:.3} ms per window", "", case.gap);
                if args.skate {
                    skate_sources(
                        &skeleton,
                        &map,
                        &ground,
                        &windows,
                        &cleaned,
                        &contacts,
                        &case.known,
                    )?;
                }
            }
        }
    }
    Ok(())
}

/// Splits the foot skate of `preds` (cleaned, with their held contacts) by whether the foot
/// joint was held at both ends of the step, one, or none; each part is its share of the mean.
fn skate_sources(
    skeleton: &Skeleton,
    map: &HumanoidMap,
    ground: &mib_core::Ground,
    truths: &[Motion],
    preds: &[Motion],
    contacts: &[Option<mib_core::Contacts>],
    known: &KnownFrames,
) -> Result<(), Box<dyn std::error::Error>> {
    let feet = foot_joints(map);
    let mut sum = [0.0f64; 3];
    let mut n = [0usize; 3];
    let mut fast = 0usize;
    for ((t, p), c) in truths.iter().zip(preds).zip(contacts) {
        let Some(c) = c else { continue };
        let tg = forward_kinematics(skeleton, t)?;
        let pg = forward_kinematics(skeleton, p)?;
        let floor = floor_height(&tg, &feet, ground, 0..t.frames()).ok_or("no feet")?;
        for f in known.generated().filter(|&f| f > 0) {
            for &j in &feet {
                let pos = pg.frame_positions(f)[j];
                if ground.height(pos) - floor >= CONTACT_HEIGHT_CM * ground.units_per_cm {
                    continue;
                }
                let speed = ground
                    .horizontal(pos - pg.frame_positions(f - 1)[j])
                    .length()
                    / ground.units_per_cm
                    / p.frame_time();
                let held = usize::from(c.is_contact(f, j)) + usize::from(c.is_contact(f - 1, j));
                let k = 2 - held;
                sum[k] += speed;
                n[k] += 1;
                fast += usize::from(speed > 150.0);
            }
        }
    }
    let total: usize = n.iter().sum();
    for (k, label) in ["held both", "held one", "held none"].iter().enumerate() {
        println!(
            "{:<14} {:>4} {label}: {:.1} % of pairs, mean {:.1} cm/s, {:.2} cm/s of the skate",
            "",
            "",
            100.0 * n[k] as f64 / total.max(1) as f64,
            sum[k] / n[k].max(1) as f64,
            sum[k] / total.max(1) as f64
        );
    }
    println!(
        "{:<14} {:>4} faster than 150 cm/s: {:.1} % of pairs",
        "",
        "",
        100.0 * fast as f64 / total.max(1) as f64
    );
    Ok(())
}
