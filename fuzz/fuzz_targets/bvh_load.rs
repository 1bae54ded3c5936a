//! Fuzz target: arbitrary bytes through the BVH loader; whatever loads goes through the writer
//! and must load again as the same clip (skeleton, channel values and frame time bit for bit).
//! Run with `cargo +nightly fuzz run bvh_load` from the repository root (see fuzz/README.md).

#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(clip) = mib_core::BvhClip::parse(data, Path::new("fuzz.bvh")) {
        assert!(clip.motion.is_finite());
        let text = clip.to_bvh_string(&clip.motion).expect("what loads writes");
        let again = mib_core::BvhClip::parse(text.as_bytes(), Path::new("again.bvh"))
            .expect("what is written loads");
        assert_eq!(again.skeleton, clip.skeleton);
        let bits = |c: &mib_core::BvhClip| -> Vec<u64> {
            let offsets = c
                .skeleton
                .offsets()
                .iter()
                .chain(c.skeleton.end_sites().iter().flatten());
            offsets
                .flat_map(|o| o.to_array())
                .chain(c.source.values().iter().copied())
                .chain([c.motion.frame_time()])
                .map(f64::to_bits)
                .collect()
        };
        assert_eq!(bits(&again), bits(&clip));
    }
});
