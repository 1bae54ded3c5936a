//! Helpers shared by the CLI tests: running the real `mib` binary, locating fixtures and the
//! (optional) Bandai-Namco dataset, reading exported tensors.

#![allow(dead_code)]

use glam::DVec3;
use mib_core::rotation::ortho6d_to_quat;
use mib_core::window::canonical_windows;
use mib_core::{BvhClip, Canonical, Motion, forward_kinematics};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `mib` binary built for these tests.
pub fn mib() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mib"))
}

/// Runs `mib` with arguments in a directory.
pub fn run_in(dir: &Path, args: &[&str]) -> Output {
    mib()
        .current_dir(dir)
        .args(args)
        .output()
        .expect("the mib binary runs")
}

/// The real 455-frame BVH fixture of mib-core.
pub fn mocapbank() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../mib-core/tests/data/test_mocapbank.bvh")
}

/// The unpacked dataset (`MIB_DATA_DIR`, default `<workspace>/data/bandai2`, made by
/// `cargo xtask data`), or `None` with a printed reason. With `MIB_REQUIRE_DATA=1` (CI) a
/// missing dataset fails the test instead.
pub fn data_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MIB_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/bandai2"));
    if dir.join("train").is_dir() && dir.join("val").is_dir() {
        return Some(dir);
    }
    let reason = format!(
        "dataset not found at {} (run `cargo xtask data` to unpack ../shared/data/bandai2-trainval.tar.xz)",
        dir.display()
    );
    if std::env::var("MIB_REQUIRE_DATA").is_ok_and(|v| v == "1") {
        panic!("MIB_REQUIRE_DATA=1 but {reason}");
    }
    eprintln!("skipping: {reason}");
    None
}

/// A tensor of an exported file as f32/f64/i64 values, with its shape.
pub fn read_f32(st: &safetensors::SafeTensors<'_>, name: &str) -> (Vec<usize>, Vec<f32>) {
    let t = st.tensor(name).expect("tensor present");
    let v = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
        .collect();
    (t.shape().to_vec(), v)
}

/// An I64 tensor.
pub fn read_i64(st: &safetensors::SafeTensors<'_>, name: &str) -> Vec<i64> {
    let t = st.tensor(name).expect("tensor present");
    t.data()
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect()
}

/// The `mib_export` metadata.
pub fn export_meta(bytes: &[u8]) -> serde_json::Value {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes).expect("header");
    let meta = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get("mib_export"))
        .expect("mib_export metadata");
    serde_json::from_str(meta).expect("JSON metadata")
}

/// Asserts a failed run: exit code 2, one error line naming `needle`.
pub fn assert_refused(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got: {err}");
    assert!(lines[0].starts_with("error: "), "{err}");
    assert!(
        lines[0].contains(needle),
        "'{}' should mention '{needle}'",
        lines[0]
    );
    assert!(
        !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
        "{err}"
    );
}

/// Checks exported windows against the source clip: FK of the tensors equals FK of mib-core's
/// canonical window, and joint-to-joint distances equal those of the untransformed source.
pub fn check_export_windows(
    st: &safetensors::SafeTensors<'_>,
    meta: &serde_json::Value,
    clip: &BvhClip,
    clip_index: i64,
    max_windows: usize,
) {
    let (qshape, q) = read_f32(st, "Q");
    let (_, x) = read_f32(st, "X");
    let (n, j) = (qshape[1], qshape[2]);
    let clips = read_i64(st, "window_clip");
    let starts = read_i64(st, "window_start");
    let c = Canonical {
        trajectory_joint: meta["trajectory_joint"].as_u64().map(|v| v as usize),
        forward_axis: None,
        facing_frame: 9,
    }
    .resolve(&clip.skeleton, &clip.motion)
    .expect("resolves");
    let src = forward_kinematics(&clip.skeleton, &clip.motion).expect("fk");
    let mut checked = 0;
    for w in 0..clips.len() {
        if clips[w] != clip_index || checked == max_windows {
            continue;
        }
        let start = starts[w] as usize;
        let mut rot = Vec::with_capacity(n * j);
        let mut pos = Vec::with_capacity(n * j);
        for k in 0..n * j {
            let base = (w * n * j + k) * 6;
            let v: [f64; 6] = std::array::from_fn(|i| q[base + i] as f64);
            rot.push(ortho6d_to_quat(v));
            let b3 = (w * n * j + k) * 3;
            pos.push(DVec3::new(x[b3] as f64, x[b3 + 1] as f64, x[b3 + 2] as f64));
        }
        let m = Motion::new(j, clip.motion.frame_time(), rot, pos).expect("motion");
        let got = forward_kinematics(&clip.skeleton, &m).expect("fk");
        let want_w =
            canonical_windows(&clip.skeleton, &clip.motion, &[start], n, &c).expect("window");
        let want = forward_kinematics(&clip.skeleton, &want_w[0]).expect("fk");
        for (a, b) in got.positions().iter().zip(want.positions()) {
            assert!(a.abs_diff_eq(*b, 2e-3), "window {w}: {a} vs {b}");
        }
        // Rigid invariance against the raw source: distances from the trajectory joint to its
        // descendants (static ancestors are not moved by canonicalisation).
        let t = c.trajectory_joint;
        for f in 0..n {
            for jj in (0..j).filter(|&jj| clip.skeleton.is_ancestor_or_self(t, jj)) {
                let d_got = (got.positions()[f * j + jj] - got.positions()[f * j + t]).length();
                let d_src = (src.positions()[(start + f) * j + jj]
                    - src.positions()[(start + f) * j + t])
                    .length();
                assert!(
                    (d_got - d_src).abs() < 2e-3,
                    "window {w} frame {f} joint {jj}"
                );
            }
        }
        checked += 1;
    }
    assert!(checked > 0, "no window of clip {clip_index} checked");
}
