//! Fuzz target: arbitrary bytes through the BVH loader, and whatever loads through the writer.
//! Run with `cargo +nightly fuzz run bvh_load` from the repository root (see fuzz/README.md).

#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(clip) = mib_core::BvhClip::parse(data, Path::new("fuzz.bvh")) {
        assert!(clip.motion.is_finite());
        let _ = clip.to_bvh_string(&clip.motion);
    }
});
