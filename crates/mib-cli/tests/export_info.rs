//! `mib info`, `mib export` and `mib eval` on fixtures, run as the real binary: outputs, the
//! exported tensors' FK against the source file, and refusals of bad input.

mod common;

use common::*;
use mib_core::BvhClip;
use mib_core::window::window_starts;

#[test]
fn info_prints_text_and_json() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fixture = mocapbank();
    let out = run_in(dir.path(), &["info", fixture.to_str().expect("utf-8")]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("frames:   455"), "{text}");
    assert!(text.contains("Zrotation Xrotation Yrotation"), "{text}");
    let out = run_in(
        dir.path(),
        &["info", "--json", fixture.to_str().expect("utf-8")],
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v[0]["frames"], 455);
    assert_eq!(v[0]["joints"][0]["name"], "Hips");
    assert!(
        v[0]["trajectory_extent"]["size"][0]
            .as_f64()
            .expect("number")
            > 0.0
    );
}

#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    // `mib info clip.bvh | head -1`: the reader has gone before the first line is written.
    let fixture = mocapbank();
    for args in [&["info"][..], &["info", "--json"]] {
        let (reader, writer) = std::io::pipe().expect("a pipe");
        drop(reader);
        let out = mib()
            .args(args)
            .arg(&fixture)
            .stdout(writer)
            .output()
            .expect("the mib binary runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {:?}, {stderr}", out.status);
        assert!(stderr.is_empty(), "{args:?}: {stderr}");
    }
}

#[test]
fn export_writes_tensors_whose_fk_matches_the_source() {
    let dir = tempfile::tempdir().expect("tempdir");
    let clips = dir.path().join("clips");
    std::fs::create_dir(&clips).expect("mkdir");
    std::fs::copy(mocapbank(), clips.join("capture.bvh")).expect("copy");
    // A clip too short for a window is reported, not silently dropped.
    let short = std::fs::read_to_string(mocapbank()).expect("read");
    let header_end = short.find("MOTION").expect("motion");
    let mut lines: Vec<&str> = short[header_end..].lines().collect();
    lines.truncate(3 + 30);
    let short_text = format!("{}{}\n", &short[..header_end], lines.join("\n"))
        .replace("Frames:\t455", "Frames:\t30");
    std::fs::write(clips.join("short.bvh"), short_text).expect("write");
    let out = run_in(dir.path(), &["export", "clips", "-o", "out.safetensors"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("short.bvh (30 frames)"), "{err}");
    let bytes = std::fs::read(dir.path().join("out.safetensors")).expect("output");
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("safetensors");
    let meta = export_meta(&bytes);
    let (qshape, _) = read_f32(&st, "Q");
    assert_eq!(qshape, vec![window_starts(455, 50, 20).len(), 50, 19, 6]);
    assert_eq!(meta["skipped"][0]["frames"], 30);
    assert_eq!(meta["skeleton"]["parents"][0], -1);
    let clip = BvhClip::load(&mocapbank()).expect("loads");
    check_export_windows(&st, &meta, &clip, 0, 5);
    // Refuses to overwrite without --force.
    let out = run_in(dir.path(), &["export", "clips", "-o", "out.safetensors"]);
    assert_refused(&out, "already exists");
    // --pad-short: the short clip gives one window, centred, its edge frames held.
    let out = run_in(
        dir.path(),
        &[
            "export",
            "clips",
            "-o",
            "out.safetensors",
            "--force",
            "--pad-short",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("padded 1 clip(s)"), "{err}");
    let bytes = std::fs::read(dir.path().join("out.safetensors")).expect("output");
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("safetensors");
    let meta = export_meta(&bytes);
    let (qshape, q) = read_f32(&st, "Q");
    let windows = window_starts(455, 50, 20).len();
    assert_eq!(qshape, vec![windows + 1, 50, 19, 6]);
    assert_eq!(meta["padded"][0], "short.bvh");
    assert!(meta["skipped"].as_array().expect("array").is_empty());
    let frame = |f: usize| &q[(windows * 50 + f) * 19 * 6..(windows * 50 + f + 1) * 19 * 6];
    // 20 frames of padding: frames 0..=10 hold the clip's first frame, 39..50 its last.
    for f in 1..=10 {
        assert_eq!(frame(f), frame(0), "frame {f}");
    }
    for f in 40..50 {
        assert_eq!(frame(f), frame(39), "frame {f}");
    }
    assert_ne!(frame(11), frame(10));
    assert_ne!(frame(38), frame(39));
}

fn bad_inputs() -> Vec<(&'static str, String, &'static str)> {
    let good = std::fs::read_to_string(mocapbank()).expect("read");
    let motion = good.find("MOTION").expect("motion");
    let first_frame = good[motion..]
        .lines()
        .nth(3)
        .expect("frame line")
        .to_string();
    let tokens: Vec<&str> = first_frame.split_whitespace().collect();
    let with_first = |v: &str| format!("{v} {}", tokens[1..].join(" "));
    let fewer = tokens[1..].join(" ");
    vec![
        (
            "truncated.bvh",
            good[..good.len() - 5000].to_string(),
            "truncated",
        ),
        (
            "nonnumeric.bvh",
            good.replacen(&first_frame, &with_first("abc"), 1),
            "not a number",
        ),
        (
            "wrongcount.bvh",
            good.replacen(&first_frame, &fewer, 1),
            "values",
        ),
        ("nomotion.bvh", good[..motion].to_string(), "MOTION"),
        (
            "zeroframes.bvh",
            format!(
                "{}MOTION\nFrames: 0\nFrame Time: 0.033333\n",
                &good[..motion]
            ),
            "zero frames",
        ),
        (
            "nan.bvh",
            good.replacen(&first_frame, &with_first("NaN"), 1),
            "not finite",
        ),
        (
            "inf.bvh",
            good.replacen(&first_frame, &with_first("-inf"), 1),
            "not finite",
        ),
        (
            "garbage.bvh",
            "HIERARCHY\nROOT\n{\n}\n}\n".to_string(),
            "bvh",
        ),
    ]
}

#[test]
fn bad_input_is_refused_with_one_line_and_no_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (name, text, needle) in bad_inputs() {
        std::fs::write(dir.path().join(name), text).expect("write");
        for cmd in [
            vec!["export", name, "-o", "out.safetensors"],
            vec!["info", name],
        ] {
            let out = run_in(dir.path(), &cmd);
            assert_refused(&out, name);
            assert_refused(&out, needle);
            assert!(
                !dir.path().join("out.safetensors").exists(),
                "{name}: partial output left"
            );
        }
        std::fs::remove_file(dir.path().join(name)).expect("rm");
    }
    std::fs::create_dir(dir.path().join("empty")).expect("mkdir");
    assert_refused(
        &run_in(dir.path(), &["export", "empty", "-o", "out.safetensors"]),
        "no .bvh files",
    );
    assert_refused(&run_in(dir.path(), &["info", "missing.bvh"]), "missing.bvh");
    assert!(std::fs::read_dir(dir.path()).expect("ls").all(|e| {
        !e.expect("entry")
            .file_name()
            .to_string_lossy()
            .contains("tmp")
    }));
}

#[test]
fn eval_json_has_the_documented_shape_and_interp_beats_zerovel() {
    let dir = tempfile::tempdir().expect("tempdir");
    let clips = dir.path().join("clips");
    std::fs::create_dir(&clips).expect("mkdir");
    std::fs::copy(mocapbank(), clips.join("capture.bvh")).expect("copy");
    let out = run_in(
        dir.path(),
        &[
            "eval",
            "clips",
            "--stats-from",
            "clips",
            "--gaps",
            "5,10",
            "--methods",
            "interp,zerovel",
            "--json",
            "r.json",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("r.json")).expect("json"))
            .expect("parse");
    assert_eq!(v["protocol"], "seed");
    assert_eq!(v["windows"], window_starts(455, 50, 20).len());
    let results = v["results"].as_array().expect("array");
    assert_eq!(results.len(), 4);
    for gap in [5, 10] {
        let get = |m: &str| {
            results
                .iter()
                .find(|r| r["method"] == m && r["gap"] == gap)
                .expect("row")
                .clone()
        };
        let (i, z) = (get("interp"), get("zerovel"));
        for k in ["l2q", "l2p", "npss"] {
            assert!(i[k].as_f64().expect("number").is_finite());
        }
        assert!(i["l2q"].as_f64() < z["l2q"].as_f64(), "{i} vs {z}");
    }
    let out = run_in(dir.path(), &["eval", "clips"]);
    assert_refused(&out, "statistics");
}
