//! The feet clean-up on clips of any rig and frame rate: samples the default model (or
//! `--model`) once per window of `mib eval`'s humanoid protocol (5/3 s windows every 2/3 s, the
//! gap centred), then runs each clean-up variant on the same samples and prints, per clip family
//! and gap, the measures issue 27 holds the clean-up to: the boundary pop and the foot skate
//! against the capture's, the share of frames more than 1 cm below the floor, and MPJPE/height
//! against the raw output's. The skate of each variant is split by where it comes from:
//! (joint, frame) pairs held in contact by the clean-up at both ends of the step, at one end, or
//! at none. The `ms` column is the mean time per window of the raw fill (sampling, retargeting
//! and resampling; the `raw` row) and of each clean-up variant.
//!
//! ```text
//! cargo run --release -p mib-model --example cleanup_rigs -- CLIPS_OR_DIRS... \
//!     [--seconds 0.5,1.0] [--model BUNDLE] [--gain-check] [--per-window] [--variant NAME:key=value,...]...
//! ```
//! With `--gain-check` each window's residual gain is chosen as `mib eval` chooses it on a clip
//! of another rig: [`Inbetweener::check_gain`] on the whole clip, the test windows away from the
//! window's gap. `--per-window` also prints each window's gain and foot skate (capture, raw, each
//! variant).
//! A variant starts from the default clean-up; its keys are the [`FeetCleanup`] fields
//! (`examples/common/variant.rs`).
//! A clip's family is its file name, or `pool SUBJECT` for the CMU pool's `SUBJECT_TAKE.bvh`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use mib_core::physics::{CONTACT_HEIGHT_CM, floor_height, foot_joints};
use mib_core::{
    BvhClip, FeetCleanup, HumanoidMap, KnownFrames, Motion, PhysicsAccumulator, Role,
    forward_kinematics,
};
use mib_model::{Character, FillOptions, Inbetweener, Target};

type Res<T> = Result<T, Box<dyn std::error::Error>>;

#[path = "common/variant.rs"]
mod variant;
use variant::variant;

struct Args {
    paths: Vec<PathBuf>,
    seconds: Vec<f64>,
    model: Option<PathBuf>,
    gain_check: bool,
    per_window: bool,
    variants: Vec<(String, FeetCleanup)>,
}

fn parse_args() -> Res<Args> {
    let mut a = Args {
        paths: Vec::new(),
        seconds: vec![0.5, 1.0],
        model: None,
        gain_check: false,
        per_window: false,
        variants: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{arg} needs a value"));
        match arg.as_str() {
            "--seconds" => {
                a.seconds = value()?
                    .split(',')
                    .map(|s| s.trim().parse())
                    .collect::<Result<_, _>>()?
            }
            "--model" => a.model = Some(value()?.into()),
            "--variant" => a.variants.push(variant(&value()?)?),
            "--gain-check" => a.gain_check = true,
            "--per-window" => a.per_window = true,
            "-h" | "--help" => {
                println!(
                    "cleanup_rigs CLIPS_OR_DIRS... [--seconds 0.5,1.0] [--model BUNDLE] [--gain-check] [--per-window] [--variant NAME:key=value,...]"
                );
                std::process::exit(0);
            }
            p => a.paths.push(p.into()),
        }
    }
    if a.paths.is_empty() {
        return Err("give clips or directories of clips".into());
    }
    if a.variants.is_empty() {
        a.variants.push(("default".into(), FeetCleanup::default()));
    }
    Ok(a)
}

fn bvh_files(p: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    if p.is_file() {
        out.push(p.into());
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(p)?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    entries.sort();
    for e in entries {
        if e.is_dir() {
            bvh_files(&e, out)?;
        } else if e.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")) {
            out.push(e);
        }
    }
    Ok(())
}

fn family(p: &Path) -> String {
    let name = p.file_stem().map(|s| s.to_string_lossy().into_owned());
    let name = name.unwrap_or_default();
    if p.components().any(|c| c.as_os_str() == "pool") {
        format!("pool {}", name.split('_').next().unwrap_or(""))
    } else {
        name
    }
}

/// One method's measures on one family and gap, summed over windows.
#[derive(Default)]
struct Acc {
    physics: PhysicsAccumulator,
    mpjpe: f64,
    frames: f64,
    /// Skate speed sums and counts: held at both ends, at one, at none.
    split: [(f64, f64); 3],
    ms: f64,
    windows: f64,
    /// Pairs held at neither end, by time to the nearest frame the foot joint is held or known:
    /// under 0.05 s, under 0.1 s, more.
    far: [f64; 3],
}

struct Window<'a> {
    truth: &'a Motion,
    known: &'a KnownFrames,
    map: &'a HumanoidMap,
    joints: &'a [usize],
    height: f64,
    ground: &'a mib_core::Ground,
}

fn main() -> Res<()> {
    let args = parse_args()?;
    let model = match &args.model {
        Some(p) => Inbetweener::from_bytes(std::fs::read(p)?)?,
        None => Inbetweener::default_model()?,
    };
    let mut paths = Vec::new();
    for p in &args.paths {
        bvh_files(p, &mut paths)?;
    }
    let opts = FillOptions {
        cleanup: None,
        ..FillOptions::default()
    };
    let mut acc: BTreeMap<(String, u64, String), Acc> = BTreeMap::new();
    for path in &paths {
        one_clip(&model, &args, &opts, path, &mut acc)?;
    }
    print_report(&acc, &args);
    Ok(())
}

/// Every window of one clip at every gap of `args`, measured into `acc`.
fn one_clip(
    model: &Inbetweener,
    args: &Args,
    opts: &FillOptions,
    path: &Path,
    acc: &mut BTreeMap<(String, u64, String), Acc>,
) -> Res<()> {
    let clip = BvhClip::load(path)?;
    let (skeleton, motion) = (&clip.skeleton, &clip.motion);
    let all = KnownFrames::all(motion.frames());
    let map = HumanoidMap::detect(skeleton, Some((motion, 0)))?;
    let whole = Target::from(Character::with_map(skeleton, map.clone(), motion, &all)?);
    let ground = model.ground(&whole);
    let height = mib_core::retarget::body_height(skeleton, &map).ok_or("no body height")?;
    let joints: Vec<usize> = Role::ALL.iter().filter_map(|r| map.joint(*r)).collect();
    let dt = motion.frame_time();
    let win = (50.0 / 30.0 / dt).round() as usize;
    let stride = (20.0 / 30.0 / dt).round().max(1.0) as usize;
    if win > motion.frames() {
        println!("{}: skipped, shorter than one window", path.display());
        return Ok(());
    }
    let fam = family(path);
    for &gs in &args.seconds {
        let gap = (gs / dt).round().max(1.0) as usize;
        let ctx = (win - gap) / 2;
        let key = |m: &str| (fam.clone(), (gs * 1000.0).round() as u64, m.to_string());
        let check = match args.gain_check {
            true => Some(model.check_gain(&whole, motion, &all, gs, opts)?),
            false => None,
        };
        for s in (0..=motion.frames() - win).step_by(stride) {
            let window = motion.slice(s..s + win)?;
            let known = KnownFrames::from_gaps(win, &[ctx..ctx + gap])?;
            let clip_known = KnownFrames::from_gaps(motion.frames(), &[s + ctx..s + ctx + gap])?;
            let ch = model.target_with_map(skeleton, map.clone(), motion, &clip_known)?;
            let sampled = FillOptions {
                residual_gain: match &check {
                    Some(c) => c.gain_away_from((s + ctx) as f64 * dt..(s + ctx + gap) as f64 * dt),
                    None => opts.residual_gain,
                },
                ..opts.clone()
            };
            if args.per_window {
                println!(
                    "{} {gs} s window {s}: gain {}",
                    path.display(),
                    sampled.residual_gain
                );
            }
            let t = Instant::now();
            let raw = model.fill(&ch, &window, &known, &sampled)?;
            let fill_ms = t.elapsed().as_secs_f64() * 1e3;
            let w = Window {
                truth: &window,
                known: &known,
                map: &map,
                joints: &joints,
                height,
                ground: &ground,
            };
            measure(
                acc.entry(key("capture")).or_default(),
                &w,
                skeleton,
                &window,
                None,
                0.0,
            )?;
            measure(
                acc.entry(key("raw")).or_default(),
                &w,
                skeleton,
                &raw,
                None,
                fill_ms,
            )?;
            for (name, cleanup) in &args.variants {
                let key = key(name);
                let c = clean_up_variant(model, &ch, &w, skeleton, &raw, cleanup, args.per_window)?;
                measure(
                    acc.entry(key).or_default(),
                    &w,
                    skeleton,
                    &c.0,
                    Some(&c.1),
                    c.2,
                )?;
                if args.per_window {
                    println!("  {name}: {}", c.3);
                }
            }
        }
    }
    Ok(())
}

/// One clean-up variant on a raw fill: the cleaned motion, its contacts, its milliseconds, and
/// (with `per_window`) its skate against the capture's and the raw fill's.
fn clean_up_variant(
    model: &Inbetweener,
    target: &Target,
    w: &Window,
    skeleton: &mib_core::Skeleton,
    raw: &Motion,
    cleanup: &FeetCleanup,
    per_window: bool,
) -> Res<(Motion, mib_core::Contacts, f64, String)> {
    let mut c = raw.clone();
    let t = Instant::now();
    let contacts = model
        .clean_up(target, &mut c, w.known, cleanup)?
        .ok_or("a character always has feet to clean up")?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let mut note = String::new();
    if per_window {
        let skate = |m: &Motion| -> Res<f64> {
            let mut p = PhysicsAccumulator::new();
            p.add(skeleton, w.map, w.ground, w.truth, m, w.known)?;
            Ok(p.finish().foot_skate)
        };
        note = format!(
            "skate {:.1} (capture {:.1}, raw {:.1})",
            skate(&c)?,
            skate(w.truth)?,
            skate(raw)?
        );
    }
    Ok((c, contacts, ms, note))
}

/// The table: per family and gap, the capture, raw and every clean-up variant.
fn print_report(acc: &BTreeMap<(String, u64, String), Acc>, args: &Args) {
    println!(
        "{:<22} {:>4} {:<10} {:>6} {:>7} {:>6} {:>6} {:>8} {:>7}  skate split held 2/1/0: share% mean",
        "family", "gap", "method", "pop×", "skate", "×cap", "below", "MPJPE/h", "ms"
    );
    let keys: Vec<_> = acc.keys().cloned().collect();
    let mut last = None;
    for k in keys {
        let group = (k.0.clone(), k.1);
        if last.as_ref() == Some(&group) {
            continue;
        }
        last = Some(group.clone());
        let cap_skate = acc[&(k.0.clone(), k.1, "capture".into())]
            .physics
            .finish()
            .foot_skate;
        let raw_mpjpe = {
            let r = &acc[&(k.0.clone(), k.1, "raw".into())];
            r.mpjpe / r.frames.max(1.0)
        };
        let mut names = vec!["capture".to_string(), "raw".to_string()];
        names.extend(args.variants.iter().map(|v| v.0.clone()));
        for name in names {
            let a = &acc[&(k.0.clone(), k.1, name.clone())];
            let ph = a.physics.finish();
            let mpjpe = a.mpjpe / a.frames.max(1.0);
            let total: f64 = a.split.iter().map(|s| s.1).sum();
            let split: Vec<String> = a
                .split
                .iter()
                .map(|(sum, n)| {
                    format!("{:.0}% {:.0}", 100.0 * n / total.max(1.0), sum / n.max(1.0))
                })
                .collect();
            let flag = if name != "capture" && name != "raw" {
                let mut f = Vec::new();
                if ph.boundary_pop > 1.5 {
                    f.push("POP");
                }
                if ph.foot_skate > 1.5 * cap_skate {
                    f.push("SKATE");
                }
                if ph.penetrating_frames > 0.0 {
                    f.push("BELOW");
                }
                if mpjpe > raw_mpjpe * 1.01 {
                    f.push("MPJPE");
                }
                f.join(" ")
            } else {
                String::new()
            };
            println!(
                "{:<22} {:>4.2} {:<10} {:>6.2} {:>7.1} {:>6.2} {:>6.3} {:>8.5} {:>7.3}  {}  {flag}",
                k.0,
                k.1 as f64 / 1000.0,
                name,
                ph.boundary_pop,
                ph.foot_skate,
                ph.foot_skate / cap_skate.max(1e-9),
                ph.penetrating_frames,
                mpjpe,
                a.ms / a.windows.max(1.0),
                split.join(" | ")
            );
            if a.far.iter().sum::<f64>() > 0.0 {
                println!(
                    "{:<50} held none, from a hold: <0.05 s {:.0} | <0.1 s {:.0} | more {:.0}",
                    "", a.far[0], a.far[1], a.far[2]
                );
            }
        }
    }
}

/// Adds one window's prediction to `a`.
fn measure(
    a: &mut Acc,
    w: &Window,
    skeleton: &mib_core::Skeleton,
    pred: &Motion,
    contacts: Option<&mib_core::Contacts>,
    ms: f64,
) -> Res<()> {
    let tg = forward_kinematics(skeleton, w.truth)?;
    let pg = forward_kinematics(skeleton, pred)?;
    let dt = pred.frame_time();
    a.physics
        .add_poses(w.map, w.ground, &tg, &pg, w.known, dt)?;
    a.ms += ms;
    a.windows += 1.0;
    let feet = foot_joints(w.map);
    let floor = floor_height(&tg, &feet, w.ground, 0..tg.frames()).ok_or("no feet")?;
    let cm = w.ground.units_per_cm;
    for f in w.known.generated() {
        let (t, p) = (tg.frame_positions(f), pg.frame_positions(f));
        let e: f64 = w.joints.iter().map(|&j| t[j].distance(p[j])).sum();
        a.mpjpe += e / w.joints.len() as f64 / w.height;
        a.frames += 1.0;
        if f == 0 {
            continue;
        }
        let prev = pg.frame_positions(f - 1);
        for &j in &feet {
            if w.ground.height(p[j]) - floor >= CONTACT_HEIGHT_CM * cm {
                continue;
            }
            let speed = w.ground.horizontal(p[j] - prev[j]).length() / cm / dt;
            let held = contacts.map_or(0, |c| {
                usize::from(c.is_contact(f, j)) + usize::from(c.is_contact(f - 1, j))
            });
            let s = &mut a.split[2 - held];
            s.0 += speed;
            s.1 += 1.0;
            if let (Some(c), 0) = (contacts, held) {
                let d = (0..tg.frames())
                    .filter(|&g| w.known.is_known(g) || c.is_contact(g, j))
                    .map(|g| g.abs_diff(f))
                    .min()
                    .unwrap_or(usize::MAX) as f64
                    * dt;
                a.far[usize::from(d >= 0.05) + usize::from(d >= 0.1)] += 1.0;
            }
        }
    }
    Ok(())
}
