//! `mib info --humanoid` and `mib fill` on skeletons other than the model's: the foreign
//! development clips of `../shared/data/foreign` (CMU, Perfume, Mixamo, SFU; read in place,
//! never copied) and the committed MocapBank fixture (arms-down rest pose, no toes).

mod common;

use common::{mib, mocapbank, run_in};
use mib_core::BvhClip;
use std::path::{Path, PathBuf};

/// A folder of `../shared/data` (`var` overrides it) if it holds `probe`, or `None` with a printed
/// reason; `MIB_REQUIRE_DATA=1` turns a missing folder into a failure.
fn shared_dir(var: &str, sub: &str, probe: &str) -> Option<PathBuf> {
    let dir = std::env::var_os(var).map(PathBuf::from).unwrap_or_else(|| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/data")
            .join(sub)
    });
    if dir.join(probe).exists() {
        return Some(dir);
    }
    let reason = format!("{sub} not found at {}", dir.display());
    if std::env::var("MIB_REQUIRE_DATA").is_ok_and(|v| v == "1") {
        panic!("MIB_REQUIRE_DATA=1 but {reason}");
    }
    eprintln!("skipping: {reason}");
    None
}

/// The foreign clips (`MIB_FOREIGN_DIR`, default `<workspace>/../shared/data/foreign`).
fn foreign_dir() -> Option<PathBuf> {
    shared_dir("MIB_FOREIGN_DIR", "foreign", "cmu_02_01_walk.bvh")
}

/// The training pool (`MIB_POOL_DIR`, default `<workspace>/../shared/data/cmu-pool`).
fn pool_dir() -> Option<PathBuf> {
    shared_dir("MIB_POOL_DIR", "cmu-pool", "cmu-daz")
}

/// `mib info --humanoid --json` of one clip: role → joint name.
fn humanoid_map(clip: &Path) -> serde_json::Value {
    let out = mib()
        .args(["info", "--humanoid", "--json"])
        .arg(clip)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let h = &doc[0]["humanoid"];
    assert_eq!(
        h["missing"],
        serde_json::json!([]),
        "{}: {h}",
        clip.display()
    );
    h["map"].clone()
}

/// Fills a centred gap of about half a second and checks the output: the clip's joints and
/// channels, its frame count, known frames' values unchanged, generated values finite.
fn fills(clip: &Path) {
    let input = BvhClip::load(clip).expect("loads");
    let frames = input.motion.frames();
    let gap = (0.5 / input.motion.frame_time()).round() as usize;
    let first = frames / 2 - gap / 2;
    let last = first + gap - 1;
    let dir = tempfile::tempdir().expect("tempdir");
    let out_path = dir.path().join("filled.bvh");
    let out = run_in(
        dir.path(),
        &[
            "fill",
            clip.to_str().expect("utf-8 path"),
            "-o",
            "filled.bvh",
            "--gap",
            &format!("{first}..{last}"),
        ],
    );
    assert!(
        out.status.success(),
        "{}: {}",
        clip.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("retargeted"), "{stdout}");
    let filled = BvhClip::load(&out_path).expect("the output loads");
    assert_eq!(filled.skeleton.names(), input.skeleton.names());
    assert_eq!(filled.skeleton.parents(), input.skeleton.parents());
    assert_eq!(filled.skeleton.channels(), input.skeleton.channels());
    assert_eq!(filled.motion.frames(), frames);
    for f in 0..frames {
        let (a, b) = (input.source.frame(f), filled.source.frame(f));
        if f < first || f > last {
            assert_eq!(a, b, "{}: known frame {f} changed", clip.display());
        } else {
            assert!(b.iter().all(|v| v.is_finite()));
        }
    }
    // The generated frames are not a copy of the input (the gap was really filled).
    let changed = (first..=last).any(|f| input.source.frame(f) != filled.source.frame(f));
    assert!(changed, "{}: nothing was generated", clip.display());
}

#[test]
fn the_development_clips_map_onto_the_model() {
    let Some(dir) = foreign_dir() else { return };
    let expect = [
        ("cmu_02_01_walk.bvh", "left_upper_leg", "LeftUpLeg"),
        ("cmu_02_01_walk.bvh", "left_collar", "LeftShoulder"),
        ("cmu_02_01_walk.bvh", "chest", "Spine1"),
        ("aachan.bvh", "left_upper_arm", "LeftShoulder"),
        ("aachan.bvh", "left_upper_leg", "LeftHip"),
        ("aachan.bvh", "chest", "Chest4"),
        (
            "joe_walk_in_circle.bvh",
            "right_forearm",
            "mixamorig7:RightForeArm",
        ),
        ("joe_walk_in_circle.bvh", "chest", "mixamorig7:Spine2"),
        (
            "joe_walk_in_circle.bvh",
            "left_toe",
            "mixamorig7:LeftToeBase",
        ),
        ("sfu_0005_Walking001.bvh", "right_hand", "RightHand"),
        ("sfu_0005_Walking001.bvh", "head", "Head"),
    ];
    for (file, role, joint) in expect {
        let map = humanoid_map(&dir.join(file));
        assert_eq!(map[role], joint, "{file}: {role}");
    }
}

#[test]
fn the_development_clips_fill() {
    let Some(dir) = foreign_dir() else { return };
    for file in [
        "cmu_02_01_walk.bvh",
        "aachan.bvh",
        "joe_walk_in_circle.bvh",
        "sfu_0005_Walking001.bvh",
    ] {
        fills(&dir.join(file));
    }
}

#[test]
fn an_arms_down_rig_without_toes_fills() {
    let map = humanoid_map(&mocapbank());
    assert_eq!(map["left_upper_arm"], "LeftShoulder");
    assert_eq!(map["left_toe"], serde_json::Value::Null);
    fills(&mocapbank());
}

#[test]
fn a_gap_over_the_limit_is_filled_with_a_note_in_the_clips_terms() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = run_in(
        dir.path(),
        &[
            "fill",
            mocapbank().to_str().expect("utf-8"),
            "-o",
            "x.bvh",
            "--gap",
            "100..140",
            "--steps",
            "2",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(
            "note: gap 100..140 (41 frames) is longer than the model's 30 frames (1.03 s)"
        ),
        "{err}"
    );
    assert!(dir.path().join("x.bvh").exists());
}

#[test]
fn the_pool_rigs_map_onto_the_model() {
    let Some(dir) = pool_dir() else { return };
    let expect = [
        // Daz / Poser names (cgspeed's CMU conversion, 120 fps)
        ("cmu-daz/08_01.bvh", "hips", "hip"),
        ("cmu-daz/08_01.bvh", "spine", "abdomen"),
        ("cmu-daz/08_01.bvh", "left_collar", "lCollar"),
        ("cmu-daz/08_01.bvh", "left_upper_arm", "lShldr"),
        ("cmu-daz/08_01.bvh", "right_forearm", "rForeArm"),
        ("cmu-daz/08_01.bvh", "left_upper_leg", "lThigh"),
        ("cmu-daz/08_01.bvh", "right_lower_leg", "rShin"),
        ("cmu-daz/08_01.bvh", "left_foot", "lFoot"),
        // CMU's ASF names in small letters (the same conversion's 30 fps takes)
        ("cmu-daz/16_01.bvh", "left_upper_leg", "lfemur"),
        ("cmu-daz/16_01.bvh", "right_lower_leg", "rtibia"),
        ("cmu-daz/16_01.bvh", "left_upper_arm", "lhumerus"),
        ("cmu-daz/16_01.bvh", "right_collar", "rclavicle"),
        // Character Creator names
        ("cmu-cc/006_01.bvh", "left_upper_leg", "CC_Base_L_Thigh"),
    ];
    for (file, role, joint) in expect {
        let map = humanoid_map(&dir.join(file));
        assert_eq!(map[role], joint, "{file}: {role}");
    }
    // ReActIdle's Blender rig ends its arms at the forearms (the hands are end sites): its
    // other roles are found, the hands are named as what is missing.
    let out = mib()
        .args(["info", "--humanoid", "--json"])
        .arg(dir.join("reactidle/000_genuine.bvh"))
        .output()
        .expect("runs");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let h = &doc[0]["humanoid"];
    assert_eq!(
        h["missing"],
        serde_json::json!(["left_hand", "right_hand"]),
        "{h}"
    );
    assert_eq!(h["map"]["left_upper_leg"], "thigh.L", "{h}");
    assert_eq!(h["map"]["right_forearm"], "forearm.R", "{h}");
}

#[test]
fn eval_reports_a_clip_it_cannot_map_and_goes_on() {
    let dir = tempfile::tempdir().expect("tempdir");
    let clips = dir.path().join("clips");
    std::fs::create_dir(&clips).expect("mkdir");
    std::fs::copy(mocapbank(), clips.join("b_mocapbank.bvh")).expect("copy");
    // A three-joint chain: no humanoid roles at all.
    let mut chain = String::from(
        "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition \
         Zrotation Xrotation Yrotation\n JOINT b\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation \
         Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\nMOTION\nFrames: 90\n\
         Frame Time: 0.0333333\n",
    );
    for f in 0..90 {
        chain.push_str(&format!("0 {} 0 0 {f} 0 0 0 0\n", f as f64 * 0.1));
    }
    std::fs::write(clips.join("a_chain.bvh"), chain).expect("write");
    let out = run_in(
        dir.path(),
        &["eval", "clips", "--methods", "interp", "--seconds", "0.5"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(2), "{err}");
    let refused: Vec<&str> = err.lines().filter(|l| l.contains("refused")).collect();
    assert!(
        refused
            .first()
            .is_some_and(|l| l.contains("a_chain.bvh: refused: ")),
        "{err}"
    );
    assert!(err.contains("1 of 2 clips refused"), "{err}");
    // The clip after the refused one is still evaluated.
    assert!(stdout.contains("b_mocapbank.bvh"), "{stdout}");
    assert!(stdout.contains("interp "), "{stdout}");
    assert!(!err.contains("panicked"), "{err}");
}
