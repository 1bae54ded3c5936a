//! Helpers shared by the BVH tests: parsing text, and the bit-exact round-trip check.

#![allow(dead_code)]

use mib_core::{BvhClip, Skeleton};
use std::path::Path;

/// Parses BVH text named `name` in error messages; panics with the error if it does not load.
pub fn parse(name: &str, text: &str) -> BvhClip {
    BvhClip::parse(text.as_bytes(), Path::new(name))
        .unwrap_or_else(|e| panic!("{name} should load: {e}"))
}

/// The bits of every offset and End Site of a skeleton, joint by joint.
fn offset_bits(s: &Skeleton) -> Vec<([u64; 3], Option<[u64; 3]>)> {
    s.offsets()
        .iter()
        .zip(s.end_sites())
        .map(|(o, e)| {
            (
                o.to_array().map(f64::to_bits),
                e.map(|e| e.to_array().map(f64::to_bits)),
            )
        })
        .collect()
}

/// Asserts that two skeletons are the same, offsets and End Sites bit for bit.
pub fn assert_same_skeleton(got: &Skeleton, want: &Skeleton, what: &str) {
    assert_eq!(got.names(), want.names(), "{what}: names");
    assert_eq!(got.parents(), want.parents(), "{what}: parents");
    assert_eq!(got.channels(), want.channels(), "{what}: channels");
    let (g, w) = (offset_bits(got), offset_bits(want));
    for (j, (a, b)) in g.iter().zip(&w).enumerate() {
        assert_eq!(
            a,
            b,
            "{what}: offsets of joint '{}' differ: {:?} vs {:?}",
            want.names()[j],
            (got.offsets()[j], got.end_sites()[j]),
            (want.offsets()[j], want.end_sites()[j]),
        );
    }
    assert_eq!(got, want, "{what}");
}

/// Asserts that two clips have the same channel values, bit for bit.
pub fn assert_same_values(got: &BvhClip, want: &BvhClip, what: &str) {
    assert_eq!(got.source.channels(), want.source.channels(), "{what}");
    assert_eq!(got.source.frames(), want.source.frames(), "{what}");
    for (i, (a, b)) in got
        .source
        .values()
        .iter()
        .zip(want.source.values())
        .enumerate()
    {
        assert_eq!(
            a.to_bits(),
            b.to_bits(),
            "{what}: value {i} (frame {}, channel {}): {a} vs {b}",
            i / want.source.channels().max(1),
            i % want.source.channels().max(1)
        );
    }
    assert_eq!(
        got.motion.frame_time().to_bits(),
        want.motion.frame_time().to_bits(),
        "{what}: frame time"
    );
}

/// Saves `clip` with its own channel values as reference and loads the text again; the result
/// must be the same clip, bit for bit. Returns the written text.
pub fn assert_round_trip(clip: &BvhClip, what: &str) -> String {
    let text = clip.to_bvh_string(&clip.motion).expect("writes");
    let again = BvhClip::parse(text.as_bytes(), Path::new("<round trip>"))
        .unwrap_or_else(|e| panic!("{what}: the written file does not load: {e}\n{text}"));
    assert_same_skeleton(&again.skeleton, &clip.skeleton, what);
    assert_same_values(&again, clip, what);
    // Saving what was loaded from the saved text gives the same text.
    let text2 = again.to_bvh_string(&again.motion).expect("writes");
    assert_eq!(text2, text, "{what}: the second save differs");
    text
}
