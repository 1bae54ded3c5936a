//! Criterion benchmarks of mib-model on both backends and both kernel implementations (mib's
//! fused kernels, burn's ops; ndarray with burn's ops only for the default model — it is 10–80×
//! slower): one UNet forward (the default model, and
//! the report's 256/512/1024 size when `target/parity-full/full.mib.safetensors` exists — make it
//! with `weights_convert/.venv/bin/python weights_convert/parity_full.py --out target/parity-full`),
//! one LSTM forward, and one full fill of a 50-frame window with a 15-frame gap with DDIM-50 and
//! with DDPM-1000. Run with `cargo bench -p mib-model` (DDPM takes minutes; filter with e.g.
//! `cargo bench -p mib-model -- ddim`). `cargo xtask bench-vs-torch` compares with PyTorch.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use glam::{DQuat, DVec3};
use mib_core::{KnownFrames, Motion};
use mib_model::burn::tensor::{Tensor, TensorData};
use mib_model::rng::Rng;
use mib_model::weights::to_host;
use mib_model::{
    Backend, Bundle, BundleMeta, FillOptions, Inbetweener, Kernels, ResidualBase, SamplerKind,
    Target,
};

const WINDOW: usize = 50;
const GAP: std::ops::Range<usize> = 17..32;
const FULL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../target/parity-full/full.mib.safetensors"
);

fn random(c: usize, b: usize, backend: Backend) -> Tensor<3> {
    Tensor::from_data(
        TensorData::new(Rng::new(5).normals_f32(b * c * WINDOW), [b, c, WINDOW]),
        &backend.device(),
    )
}

/// The (backend, kernels) pairs timed: every pair but ndarray with burn's ops on big inputs.
fn sides(slow_ok: bool) -> Vec<(Backend, Kernels)> {
    let mut v = Vec::new();
    for backend in Backend::ALL {
        for kernels in Kernels::ALL {
            if slow_ok || !(backend == Backend::Ndarray && kernels == Kernels::Burn) {
                v.push((backend, kernels));
            }
        }
    }
    v
}

fn forward_bundle(c: &mut Criterion, label: &str, bytes: &[u8], slow_ok: bool) {
    for (backend, kernels) in sides(slow_ok) {
        let bundle = Bundle::from_bytes(bytes, &backend.device()).expect("the bundle loads");
        let x = random(bundle.unet().config().in_channels(), 1, backend);
        c.bench_function(
            &format!("unet forward b1/{label}/{backend}/{kernels}"),
            |b| {
                b.iter(|| {
                    let y = bundle.unet_forward(black_box(x.clone()), &[500.0], kernels);
                    to_host(y).expect("f32")
                })
            },
        );
    }
}

fn forwards(c: &mut Criterion) {
    forward_bundle(
        c,
        "default 96-192-384",
        mib_model::default_model::bytes(),
        true,
    );
    match std::fs::read(FULL) {
        Ok(bytes) => forward_bundle(c, "report 256-512-1024", &bytes, false),
        Err(e) => println!(
            "skipping the report-size forward: {FULL}: {e} (make it with \
             weights_convert/parity_full.py --out target/parity-full)"
        ),
    }
    for (backend, kernels) in sides(true) {
        let bundle = Bundle::from_bytes(mib_model::default_model::bytes(), &backend.device())
            .expect("the embedded bundle loads");
        let lstm = bundle.lstm().expect("the default model has an LSTM");
        let x = random(3 * lstm.config().n_joints, 1, backend).mul_scalar(20.0);
        c.bench_function(
            &format!("lstm forward b1/default 3x256/{backend}/{kernels}"),
            |b| {
                b.iter(|| {
                    let y = bundle
                        .lstm_forward(black_box(x.clone()), kernels)
                        .expect("the default model has an LSTM");
                    to_host(y).expect("f32")
                })
            },
        );
    }
}

/// A 50-frame motion of the model's skeleton with a centred 15-frame gap.
fn window(model: &Inbetweener) -> (Motion, KnownFrames) {
    let sk = model.skeleton();
    let j = sk.len();
    let mut rot = Vec::new();
    let mut tr = Vec::new();
    for f in 0..WINDOW {
        for k in 0..j {
            let a = 0.2 * ((f as f64) * 0.15 + k as f64).sin();
            rot.push(DQuat::from_rotation_y(a) * DQuat::from_rotation_x(0.5 * a));
            let walk = DVec3::new(2.0 * f as f64, 0.0, 0.0);
            tr.push(sk.offsets()[k] + if k <= 1 { walk } else { DVec3::ZERO });
        }
    }
    let motion = Motion::new(j, 1.0 / 30.0, rot, tr).expect("consistent arrays");
    let known = KnownFrames::from_gaps(WINDOW, &[GAP]).expect("valid gap");
    (motion, known)
}

fn fills(c: &mut Criterion) {
    let model = Inbetweener::default_model().expect("the embedded bundle loads");
    let (motion, known) = window(&model);
    let mut g = c.benchmark_group("fill 50 frames gap 15");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    for (backend, kernels) in sides(false) {
        for (name, sampler) in [
            ("ddim50", SamplerKind::Ddim { steps: 50 }),
            ("ddpm1000", SamplerKind::Ddpm),
        ] {
            let opts = FillOptions {
                sampler,
                seed: 7,
                backend,
                kernels,
                ..FillOptions::default()
            };
            g.bench_function(format!("{name}/{backend}/{kernels}"), |b| {
                b.iter(|| {
                    model
                        .fill(&Target::Model, &motion, &known, &opts)
                        .expect("fills")
                })
            });
        }
    }
    // Several samples per window (`FillOptions::samples`), at the default sampler and kernels:
    // the latency each costs against one.
    for samples in [1, 2, 4, 8] {
        let opts = FillOptions {
            seed: 7,
            samples,
            ..FillOptions::default()
        };
        g.bench_function(format!("ddim5/samples{samples}"), |b| {
            b.iter(|| {
                model
                    .fill(&Target::Model, &motion, &known, &opts)
                    .expect("fills")
            })
        });
    }
    // The Hermite residual base (models/mib-v3c's): the same network relabelled `base:
    // hermite`, so the difference from `ddim5/samples1` is the base's cost alone.
    let bytes = mib_model::default_model::bytes();
    let mut meta = BundleMeta::from_bundle_bytes(bytes).expect("meta");
    meta.unet.base = ResidualBase::Hermite;
    let hermite = Inbetweener::from_bytes(meta.rewrite_bundle(bytes).expect("rewritten"))
        .expect("the relabelled bundle loads");
    let opts = FillOptions {
        seed: 7,
        ..FillOptions::default()
    };
    g.bench_function("ddim5/base-hermite", |b| {
        b.iter(|| {
            hermite
                .fill(&Target::Model, &motion, &known, &opts)
                .expect("fills")
        })
    });
    g.finish();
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
    targets = forwards, fills
}
criterion_main!(benches);
