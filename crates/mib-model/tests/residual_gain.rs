//! `FillOptions::residual_gain` on the default model (a residual model) and the bundled
//! Bandai-Namco sample: gain 0 gives the interpolation baseline exactly (up to the f32 storage of
//! the interpolated ortho6D), gain 1 is the model as trained, gains outside 0..=1 are refused.
//! A bundle whose UNet says `base: hermite` fills around `baseline::hermite` instead: gain 0 is
//! that base exactly, and its clean-up scales the boundary rotation offsets.

use std::path::Path;

use mib_core::{BvhClip, FeetCleanup, KnownFrames, baseline};
use mib_model::{BundleMeta, Error, FillOptions, Inbetweener, ResidualBase, RootSource, Target};

const SAMPLE: &str = include_str!("../../mib-cli/assets/sample.bvh");

#[test]
fn gain_zero_is_interpolation_and_one_is_the_model() {
    let model = Inbetweener::default_model().expect("default model");
    let clip = BvhClip::parse(SAMPLE.as_bytes(), Path::new("sample.bvh")).expect("sample");
    let frames = clip.motion.frames();
    let known = KnownFrames::from_gaps(frames, &[40..60]).expect("mask");
    let opts = FillOptions {
        cleanup: None,
        root: RootSource::Interpolation,
        ..FillOptions::default()
    };
    let interp = baseline::interpolate(&clip.motion, &known).expect("interpolation");
    let zero = FillOptions {
        residual_gain: 0.0,
        ..opts.clone()
    };
    let out = model
        .fill(&Target::Model, &clip.motion, &known, &zero)
        .expect("gain 0");
    let mut worst = 0f64;
    for f in 40..60 {
        for k in 0..clip.motion.joints() {
            let (a, b) = (out.rotation(f, k), interp.rotation(f, k));
            worst = worst.max(1.0 - a.dot(b).abs().min(1.0));
        }
    }
    // 1 − |cos(θ/2)| ≤ 1e-9 is an angle under 1e-4 rad.
    assert!(worst < 1e-9, "gain 0 departs from interpolation: {worst:e}");
    // The model itself does depart from it, and gain 1 is the default.
    let one = model
        .fill(&Target::Model, &clip.motion, &known, &opts)
        .expect("gain 1");
    let moved = (40..60)
        .flat_map(|f| (0..clip.motion.joints()).map(move |k| (f, k)))
        .map(|(f, k)| 1.0 - one.rotation(f, k).dot(interp.rotation(f, k)).abs())
        .fold(0f64, f64::max);
    assert!(moved > 1e-4, "the model equals interpolation: {moved:e}");
    let default = FillOptions {
        residual_gain: FillOptions::default().residual_gain,
        ..opts.clone()
    };
    assert_eq!(
        model
            .fill(&Target::Model, &clip.motion, &known, &default)
            .expect("default"),
        one
    );
}

/// Largest `1 − |cos(θ/2)|` between the rotations of `a` and `b` over frames `frames`.
fn worst(a: &mib_core::Motion, b: &mib_core::Motion, frames: std::ops::Range<usize>) -> f64 {
    frames
        .flat_map(|f| (0..a.joints()).map(move |k| (f, k)))
        .map(|(f, k)| 1.0 - a.rotation(f, k).dot(b.rotation(f, k)).abs().min(1.0))
        .fold(0f64, f64::max)
}

#[test]
fn a_hermite_base_bundle_fills_around_the_hermite_base() {
    let bytes = mib_model::default_model::bytes();
    let mut meta = BundleMeta::from_bundle_bytes(bytes).expect("meta");
    meta.unet.base = ResidualBase::Hermite;
    let model = Inbetweener::from_bytes(meta.rewrite_bundle(bytes).expect("rewritten"))
        .expect("hermite bundle");
    let clip = BvhClip::parse(SAMPLE.as_bytes(), Path::new("sample.bvh")).expect("sample");
    let known = KnownFrames::from_gaps(clip.motion.frames(), &[40..52]).expect("mask");
    let zero = FillOptions {
        cleanup: None,
        root: RootSource::Interpolation,
        residual_gain: 0.0,
        ..FillOptions::default()
    };
    let out = model
        .fill(&Target::Model, &clip.motion, &known, &zero)
        .expect("gain 0");
    let hermite = baseline::hermite(&clip.motion, &known).expect("hermite");
    let interp = baseline::interpolate(&clip.motion, &known).expect("interpolation");
    assert!(
        worst(&out, &hermite, 40..52) < 1e-9,
        "gain 0 departs from the Hermite base"
    );
    // the two bases differ on this gap, so the test tells them apart
    assert!(worst(&hermite, &interp, 40..52) > 1e-5);

    // Its clean-up takes HERMITE_ROTATION_SCALE of the boundary rotation offsets: the same as
    // the default model's clean-up told so, and not the same as the default model's own.
    let default = Inbetweener::default_model().expect("default model");
    let cleaned = |m: &Inbetweener, cleanup: &FeetCleanup| {
        let mut c = out.clone();
        m.clean_up(&Target::Model, &mut c, &known, cleanup)
            .expect("clean-up");
        c
    };
    let scaled = FeetCleanup {
        rotation_scale: mib_model::HERMITE_ROTATION_SCALE,
        ..FeetCleanup::default()
    };
    let hermite_cleaned = cleaned(&model, &FeetCleanup::default());
    assert_eq!(hermite_cleaned, cleaned(&default, &scaled));
    assert!(
        worst(
            &hermite_cleaned,
            &cleaned(&default, &FeetCleanup::default()),
            40..52
        ) > 1e-9
    );
}

#[test]
fn gains_outside_zero_to_one_are_refused() {
    let model = Inbetweener::default_model().expect("default model");
    let clip = BvhClip::parse(SAMPLE.as_bytes(), Path::new("sample.bvh")).expect("sample");
    let known = KnownFrames::from_gaps(clip.motion.frames(), &[40..50]).expect("mask");
    for gain in [-0.1, 1.5, f32::NAN] {
        let opts = FillOptions {
            residual_gain: gain,
            ..FillOptions::default()
        };
        let e = model
            .check(&Target::Model, &clip.motion, &known, &opts)
            .expect_err("refused");
        assert!(matches!(e, Error::Config { .. }), "{gain}: {e}");
        assert!(e.to_string().contains("residual gain"), "{e}");
    }
}
