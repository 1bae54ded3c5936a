//! The feet clean-up on the default model's fills of the bundled Bandai-Namco sample: known
//! frames stay bit for bit, the output is deterministic, and against the raw output of the same
//! samples no generated frame goes below the keyframes' floor and the feet in contact slide
//! less.

use std::path::Path;

use mib_core::{BvhClip, FeetCleanup, Ground, HumanoidMap, KnownFrames, PhysicsAccumulator};
use mib_model::{FillOptions, Inbetweener, Target};

const SAMPLE: &str = include_str!("../../mib-cli/assets/sample.bvh");

#[test]
fn the_clean_up_holds_the_feet_and_keeps_the_keyframes() {
    let model = Inbetweener::default_model().expect("default model");
    let clip = BvhClip::parse(SAMPLE.as_bytes(), Path::new("sample.bvh")).expect("sample");
    let frames = clip.motion.frames();
    let gaps: Vec<_> = (20..frames - 40).step_by(50).map(|s| s..s + 25).collect();
    let known = KnownFrames::from_gaps(frames, &gaps).expect("mask");
    let raw_opts = FillOptions {
        cleanup: None,
        sampler: mib_model::SamplerKind::default().with_steps(10),
        ..FillOptions::default()
    };
    let opts = FillOptions {
        cleanup: Some(FeetCleanup::default()),
        ..raw_opts.clone()
    };
    let raw = model
        .fill(&Target::Model, &clip.motion, &known, &raw_opts)
        .expect("raw");
    let clean = model
        .fill(&Target::Model, &clip.motion, &known, &opts)
        .expect("clean");
    // The clean-up after the fact on the raw output is what the fill does.
    let mut again = raw.clone();
    model
        .clean_up(&Target::Model, &mut again, &known, &FeetCleanup::default())
        .expect("clean-up")
        .expect("the model's skeleton is a humanoid");
    assert_eq!(
        again, clean,
        "deterministic, and the same as inside the fill"
    );
    for f in (0..frames).filter(|&f| known.is_known(f)) {
        assert_eq!(clean.frame_rotations(f), clip.motion.frame_rotations(f));
        assert_eq!(
            clean.frame_translations(f),
            clip.motion.frame_translations(f)
        );
    }
    let map = HumanoidMap::detect(&clip.skeleton, None).expect("map");
    let measure = |m| {
        let mut acc = PhysicsAccumulator::new();
        acc.add(
            &clip.skeleton,
            &map,
            &Ground::default(),
            &clip.motion,
            m,
            &known,
        )
        .expect("physics");
        acc.finish()
    };
    let (before, after) = (measure(&raw), measure(&clean));
    eprintln!("raw {before:?}\nclean {after:?}");
    assert!(
        after.foot_skate < before.foot_skate,
        "{before:?} → {after:?}"
    );
    // The floor of the metric is the whole capture's; the clean-up's is the keyframes' — at
    // least as high, so nothing is measured below it.
    assert!(after.penetration < 1e-9, "{after:?}");
}
