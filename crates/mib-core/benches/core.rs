//! Criterion benchmarks of mib-core: loading (parsing) a real BVH capture, and the LaFAN1
//! metrics (L2Q, L2P, NPSS) over a set of 50-frame windows with a 15-frame gap. Kept quick
//! (a few seconds per benchmark); run with `cargo bench -p mib-core`.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use glam::DQuat;
use mib_core::{BvhClip, KnownFrames, MetricsAccumulator, Motion, PosStatsBuilder, metrics};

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

fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .sample_size(20)
}

criterion_group! {
    name = benches;
    config = config();
    targets = load, metrics_windows
}
criterion_main!(benches);
