//! Criterion benchmarks of mib-core: loading (parsing) a real BVH capture, the LaFAN1 metrics
//! (L2Q, L2P, NPSS) over a set of 50-frame windows with a 15-frame gap, and the feet clean-up
//! of one window with a 1 s gap at 30 fps and at 120 fps (the capture resampled), on the model's
//! skeleton rules and on a retargeted rig's. Kept quick (a few seconds per benchmark); run with
//! `cargo bench -p mib-core`.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use glam::{DQuat, DVec3};
use mib_core::{
    BvhClip, FeetCleanup, Ground, HumanoidMap, KnownFrames, MetricsAccumulator, Motion,
    PosStatsBuilder, Rig, clean_feet, metrics,
};

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/test_mocapbank.bvh");

fn load(c: &mut Criterion) {
    let bytes = std::fs::read(FIXTURE).expect("the committed fixture exists");
    c.bench_function("bvh/parse test_mocapbank (455 frames)", |b| {
        b.iter(|| BvhClip::parse(black_box(&bytes), Path::new(FIXTURE)).expect("valid BVH"))
    });
}

fn metrics_windows(c: &mut Criterion) {
    let clip = BvhClip::load(Path::new(FIXTURE)).expect("valid BVH");
    let (sk, m) = (&clip.skeleton, &clip.motion);
    let n = 50;
    let windows: Vec<Motion> = (0..m.frames() - n)
        .step_by(10)
        .map(|s| m.slice(s..s + n).expect("in range"))
        .collect();
    // Predictions: the truth with every rotation turned a little (a nonzero error everywhere).
    let preds: Vec<Motion> = windows
        .iter()
        .map(|w| {
            let mut p = w.clone();
            for q in p.rotations_mut() {
                *q = (*q * DQuat::from_rotation_y(0.05)).normalize();
            }
            p
        })
        .collect();
    let mut stats = PosStatsBuilder::new(sk.len());
    for w in &windows {
        stats.add_window(sk, w).expect("matching joints");
    }
    let stats = stats.finish();
    let known = KnownFrames::from_gaps(n, &[17..32]).expect("valid gap");
    let frames = metrics::evaluated_frames(&known);
    c.bench_function(
        &format!("metrics/{} windows of 50 frames, gap 15", windows.len()),
        |b| {
            b.iter(|| {
                let mut acc = MetricsAccumulator::new();
                for (w, p) in windows.iter().zip(&preds) {
                    acc.add(sk, w, p, &frames, &stats).expect("same shapes");
                }
                black_box(acc.finish())
            })
        },
    );
}

/// `m` at `k` times its frame rate: rotations by spherical, translations by linear interpolation.
fn upsampled(m: &Motion, k: usize) -> Motion {
    let (nj, frames) = (m.joints(), (m.frames() - 1) * k + 1);
    let (mut rot, mut pos) = (Vec::new(), Vec::new());
    for f in 0..frames {
        let (f0, t) = (f / k, (f % k) as f64 / k as f64);
        let f1 = (f0 + 1).min(m.frames() - 1);
        for j in 0..nj {
            let (q0, q1) = (m.frame_rotations(f0)[j], m.frame_rotations(f1)[j]);
            rot.push(q0.slerp(q1, t));
            pos.push(m.frame_translations(f0)[j].lerp(m.frame_translations(f1)[j], t));
        }
    }
    Motion::new(nj, m.frame_time() / k as f64, rot, pos).expect("same joints")
}

fn cleanup(c: &mut Criterion) {
    let clip = BvhClip::load(Path::new(FIXTURE)).expect("valid BVH");
    let sk = &clip.skeleton;
    let map = HumanoidMap::detect(sk, Some((&clip.motion, 0))).expect("a humanoid");
    for k in [1, 4] {
        let m = upsampled(&clip.motion, k);
        // mib eval's humanoid window (5/3 s) with a 1 s gap in the middle; the "fill" is the
        // capture turned and shifted smoothly across the gap (a mismatch at both keys).
        let (win, gap) = (50 * k, 30 * k);
        let ctx = (win - gap) / 2;
        let mut fill = m.slice(100 * k..100 * k + win).expect("in range");
        let nj = fill.joints();
        for f in ctx..ctx + gap {
            let a = 0.2 * (std::f64::consts::PI * (f - ctx) as f64 / gap as f64).sin();
            let turn = DQuat::from_axis_angle(DVec3::new(1.0, 0.5, 0.2).normalize(), a);
            for q in &mut fill.rotations_mut()[f * nj..(f + 1) * nj] {
                *q = (turn * *q).normalize();
            }
            fill.translations_mut()[f * nj] += DVec3::splat(3.0 * a);
        }
        let known = KnownFrames::from_gaps(win, &[ctx..ctx + gap]).expect("valid gap");
        for rig in [Rig::Model, Rig::Retargeted] {
            let opts = FeetCleanup {
                rig,
                ..FeetCleanup::default()
            };
            let name = format!("cleanup/{} fps, {win} frames, gap {gap}, {rig:?}", 30 * k);
            c.bench_function(&name, |b| {
                b.iter_batched_ref(
                    || fill.clone(),
                    |motion| {
                        clean_feet(sk, &map, &Ground::default(), motion, &known, &opts)
                            .expect("cleans")
                    },
                    criterion::BatchSize::SmallInput,
                )
            });
        }
    }
}

fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .sample_size(20)
}

criterion_group! {
    name = benches;
    config = config();
    targets = load, metrics_windows, cleanup
}
criterion_main!(benches);
