//! `Inbetweener::fill` on a real motion-capture clip (the Bandai sample shipped with the CLI)
//! with the embedded default model: known frames come back bit for bit, generated frames have
//! finite unit-norm rotations, the result is deterministic per seed, and it stays near the
//! motion (a sanity bound against the interpolation baseline, not a quality claim).

use mib_core::{BvhClip, KnownFrames, Motion, baseline};
use mib_model::{Backend, FillOptions, GapPolicy, Inbetweener, RootSource, SamplerKind, Target};

fn sample_clip() -> BvhClip {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../crates/mib-cli/assets/sample.bvh");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    BvhClip::parse(&bytes, &path).expect("the sample clip parses")
}

fn assert_filled(input: &Motion, known: &KnownFrames, out: &Motion) {
    assert_eq!(out.frames(), input.frames());
    for f in 0..input.frames() {
        for j in 0..input.joints() {
            let (q, t) = (out.rotation(f, j), out.translation(f, j));
            if known.is_known(f) {
                assert_eq!(
                    q.to_array().map(f64::to_bits),
                    input.rotation(f, j).to_array().map(f64::to_bits),
                    "known frame {f} joint {j}: rotation changed"
                );
                assert_eq!(
                    t.to_array().map(f64::to_bits),
                    input.translation(f, j).to_array().map(f64::to_bits),
                    "known frame {f} joint {j}: translation changed"
                );
            } else {
                assert!(
                    q.is_finite() && t.is_finite(),
                    "frame {f} joint {j} not finite"
                );
                assert!(
                    (q.length() - 1.0).abs() < 1e-6,
                    "frame {f} joint {j}: |q| = {}",
                    q.length()
                );
            }
        }
    }
}

/// Mean angle (radians) between the local rotations of two motions over the generated frames.
fn mean_angle(a: &Motion, b: &Motion, known: &KnownFrames) -> f64 {
    let mut sum = 0.0;
    let mut n = 0;
    for f in (0..a.frames()).filter(|&f| !known.is_known(f)) {
        for j in 0..a.joints() {
            let d = a.rotation(f, j).dot(b.rotation(f, j)).abs().min(1.0);
            sum += 2.0 * d.acos();
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn fill_a_real_clip_with_the_default_model() {
    let clip = sample_clip();
    let model = Inbetweener::default_model().expect("the embedded model loads");
    model
        .check_skeleton(&clip.skeleton)
        .expect("the sample clip has the model's skeleton");
    let m = &clip.motion;
    let mid = m.frames() / 2;
    let known = KnownFrames::from_gaps(m.frames(), &[mid - 7..mid + 8]).expect("valid gap");
    let interp = baseline::interpolate(m, &known).expect("interpolates");
    for backend in Backend::ALL {
        let opts = FillOptions {
            sampler: SamplerKind::Ddim { steps: 10 },
            seed: 1,
            backend,
            ..FillOptions::default()
        };
        let out = model.fill(&Target::Model, m, &known, &opts).expect("fills");
        assert_filled(m, &known, &out);
        let again = model.fill(&Target::Model, m, &known, &opts).expect("fills");
        assert_eq!(out, again, "{backend}: same seed, same bits");
        let drift = mean_angle(&out, &interp, &known);
        eprintln!("{backend}: mean local-rotation angle to interpolation {drift:.4} rad");
        assert!(
            drift < 0.5,
            "{backend}: generated rotations are far from the motion ({drift} rad)"
        );
    }
}

#[test]
fn several_gaps_keyframes_and_interpolated_root() {
    let clip = sample_clip();
    let model = Inbetweener::default_model().expect("the embedded model loads");
    let m = &clip.motion;
    let n = m.frames();
    let opts = FillOptions {
        sampler: SamplerKind::Ddim { steps: 5 },
        seed: 3,
        root: RootSource::Interpolation,
        // Keyframes every 12 frames leave the clip's last frames to extrapolate.
        gaps: GapPolicy::Any,
        ..FillOptions::default()
    };
    let gaps = KnownFrames::from_gaps(n, &[10..20, 50..55, 90..104]).expect("valid");
    assert_filled(
        m,
        &gaps,
        &model.fill(&Target::Model, m, &gaps, &opts).expect("fills"),
    );
    let keys =
        KnownFrames::from_keyframes(n, &(0..n).step_by(12).collect::<Vec<_>>()).expect("valid");
    assert_filled(
        m,
        &keys,
        &model.fill(&Target::Model, m, &keys, &opts).expect("fills"),
    );
    // A clip shorter than the model's window.
    let short = m.slice(0..30).expect("slice");
    let k = KnownFrames::from_gaps(30, &[12..18]).expect("valid");
    assert_filled(
        &short,
        &k,
        &model
            .fill(&Target::Model, &short, &k, &opts)
            .expect("fills"),
    );
}

/// A bundle of `models/`.
fn models_bundle(name: &str) -> Inbetweener {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Inbetweener::from_bytes(bytes).unwrap_or_else(|e| panic!("{name} loads: {e}"))
}

/// `model.fill`, checked with [`assert_filled`] and for the same bits on a second fill.
fn fill_checked(
    model: &Inbetweener,
    m: &Motion,
    known: &KnownFrames,
    opts: &FillOptions,
) -> Motion {
    let out = model.fill(&Target::Model, m, known, opts).expect("fills");
    assert_filled(m, known, &out);
    assert_eq!(
        out,
        model.fill(&Target::Model, m, known, opts).expect("fills"),
        "same bits"
    );
    out
}

/// Model v2 (`models/mib-v2.mib.safetensors`, the second bundle; MODEL_CARD.md "Model v2"):
/// gaps up to 90 frames in a 128-frame window, with the default model's guarantees (known frames
/// bit for bit, unit rotations, deterministic), and `GapPolicy::Trained`'s refusal past 90.
#[test]
fn model_v2_fills_a_90_frame_gap() {
    let model = models_bundle("mib-v2.mib.safetensors");
    assert_eq!((model.window(), model.max_gap()), (128, 90));
    let clip = sample_clip();
    let m = &clip.motion;
    // 115 frames: shorter than the window, so the fill pads it.
    let known = KnownFrames::from_gaps(m.frames(), &[12..102]).expect("valid gap");
    let opts = FillOptions {
        sampler: SamplerKind::Ddim { steps: 5 },
        ..FillOptions::default()
    };
    let out = fill_checked(&model, m, &known, &opts);
    let drift = mean_angle(
        &out,
        &baseline::interpolate(m, &known).expect("interp"),
        &known,
    );
    eprintln!("model v2, 90-frame gap: mean local-rotation angle to interpolation {drift:.4} rad");
    assert!(
        drift < 0.5,
        "generated rotations are far from the motion ({drift} rad)"
    );
    // Past 90 frames: refused as trained, filled by default (the trained-length rule is
    // GapPolicy::Trained's).
    let longer = KnownFrames::from_gaps(m.frames(), &[12..103]).expect("valid gap");
    let trained = FillOptions {
        gaps: GapPolicy::Trained,
        ..opts.clone()
    };
    assert!(matches!(
        model.fill(&Target::Model, m, &longer, &trained),
        Err(mib_model::Error::GapTooLong { max_frames: 90, .. })
    ));
    assert_filled(
        m,
        &longer,
        &model
            .fill(&Target::Model, m, &longer, &opts)
            .expect("fills"),
    );
}

/// The model v3 candidates (`models/mib-v3*.mib.safetensors`, v3 to v3f; MODEL_CARD.md "Model v3"): the
/// default model's shape and an LSTM, the default model's guarantees on a 20-frame gap, and the planned trajectory on a gap longer than the window (the sample clip walks: the
/// hips keep moving through the gap instead of holding at its start).
#[test]
fn model_v3_candidates_fill_with_the_default_models_guarantees() {
    for name in [
        "mib-v3.mib.safetensors",
        "mib-v3-leftout.mib.safetensors",
        "mib-v3b.mib.safetensors",
        "mib-v3c.mib.safetensors",
        "mib-v3c-leftout.mib.safetensors",
        "mib-v3d.mib.safetensors",
        "mib-v3d-leftout.mib.safetensors",
        "mib-v3e.mib.safetensors",
        "mib-v3e-leftout.mib.safetensors",
        "mib-v3f.mib.safetensors",
        "mib-v3f-leftout.mib.safetensors",
    ] {
        let model = models_bundle(name);
        assert_eq!((model.window(), model.max_gap()), (50, 30), "{name}");
        assert!(model.has_lstm(), "{name}");
        let clip = sample_clip();
        let m = &clip.motion;
        let opts = FillOptions {
            sampler: SamplerKind::Ddim { steps: 5 },
            ..FillOptions::default()
        };
        let known = KnownFrames::from_gaps(m.frames(), &[40..60]).expect("valid gap");
        fill_checked(&model, m, &known, &opts);
        let long = KnownFrames::from_gaps(m.frames(), &[10..100]).expect("valid gap");
        let out = model
            .fill(&Target::Model, m, &long, &opts)
            .expect("fills a 90-frame gap");
        assert_filled(m, &long, &out);
        // Hips (joint 1, the trajectory joint) at mid-gap: within a quarter of the gap's travel
        // of the capture's.
        let travel = (m.translation(100, 1) - m.translation(9, 1)).length();
        assert!(
            travel > 50.0,
            "the sample clip travels {travel} cm over the gap"
        );
        let off = (out.translation(55, 1) - m.translation(55, 1)).length();
        assert!(
            off < 0.25 * travel,
            "{name}: hips {off} from the capture (travel {travel})"
        );
    }
}
