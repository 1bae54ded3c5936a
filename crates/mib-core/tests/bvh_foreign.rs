//! The foreign-skeleton clips of `../shared/data/foreign` (CMU, Perfume, Mixamo, SFU; never
//! copied into the repository): each loads with the skeleton its README describes, and saving
//! it with its own channel values and loading it again gives the same skeleton (names, parents,
//! channels, offsets bit for bit) and the same channel values bit for bit. Skipped with a reason
//! when the folder is absent; `MIB_REQUIRE_DATA=1` (CI) makes absence a failure.

mod common;

use mib_core::{BvhClip, EulerOrder};
use std::path::{Path, PathBuf};

/// The folder of foreign clips (`MIB_FOREIGN_DIR`, default `<workspace>/../shared/data/foreign`),
/// or `None` with a printed reason; with `MIB_REQUIRE_DATA=1` a missing folder panics.
fn foreign_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MIB_FOREIGN_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/foreign")
        });
    if dir.join("README.md").is_file() {
        return Some(dir);
    }
    let reason = format!("foreign BVH clips not found at {}", dir.display());
    if std::env::var("MIB_REQUIRE_DATA").is_ok_and(|v| v == "1") {
        panic!("MIB_REQUIRE_DATA=1 but {reason}");
    }
    eprintln!("skipping: {reason}");
    None
}

#[test]
fn foreign_clips_load_and_round_trip_bit_for_bit() {
    let Some(dir) = foreign_dir() else { return };
    // file, frames, joints, first joint, rotation order of joint 1, frame time.
    let clips = [
        (
            "cmu_02_01_walk.bvh",
            343,
            31,
            "Hips",
            EulerOrder::ZYX,
            0.008333,
        ),
        ("aachan.bvh", 2820, 23, "Hips", EulerOrder::YXZ, 0.025),
        (
            "joe_walk_in_circle.bvh",
            753,
            65,
            "mixamorig7:Hips",
            EulerOrder::XYZ,
            0.016667,
        ),
        (
            "sfu_0005_Walking001.bvh",
            270,
            25,
            "Hips",
            EulerOrder::XYZ,
            0.008333,
        ),
    ];
    for (file, frames, joints, root, order, frame_time) in clips {
        let path = dir.join(file);
        let clip = BvhClip::load(&path).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(clip.motion.frames(), frames, "{file}");
        assert_eq!(clip.skeleton.len(), joints, "{file}");
        assert_eq!(clip.skeleton.names()[0], root, "{file}");
        assert_eq!(clip.skeleton.rotation_orders()[1], Some(order), "{file}");
        assert_eq!(clip.motion.frame_time(), frame_time, "{file}");
        assert!(clip.motion.is_finite(), "{file}");
        common::assert_round_trip(&clip, file);
    }
}

#[test]
fn foreign_offsets_are_the_decimals_of_the_file() {
    let Some(dir) = foreign_dir() else { return };
    // Joe's hips: `OFFSET 0.000000 99.793892 0.000000`, more digits than an f32 holds.
    let clip = BvhClip::load(&dir.join("joe_walk_in_circle.bvh")).expect("loads");
    let y: f64 = "99.793892".parse().expect("number");
    assert_eq!(clip.skeleton.offsets()[0].y.to_bits(), y.to_bits());
    // SFU's wrist ends are leaf JOINTs with CHANNELS and no End Site.
    let clip = BvhClip::load(&dir.join("sfu_0005_Walking001.bvh")).expect("loads");
    let j = clip.skeleton.find("L_Wrist_End").expect("joint");
    assert_eq!(clip.skeleton.end_sites()[j], None);
    assert!(!clip.skeleton.channels()[j].is_empty());
}
