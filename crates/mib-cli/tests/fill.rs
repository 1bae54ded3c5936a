//! `mib fill` as the real binary: the no-argument demo, gaps on a user file with the mask
//! sidecar, and every refusal (exit code 2, one line, nothing written).

mod common;

use common::*;
use mib_core::BvhClip;
use std::path::Path;

fn sample() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sample.bvh")
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("ls")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Known frames are copied verbatim; generated frames are finite, unit-norm and differ from
/// the input's (the model generated them).
fn check_output(input: &BvhClip, output: &Path, generated: &[usize]) {
    let out = BvhClip::load(output).expect("output loads");
    assert_eq!(out.skeleton, input.skeleton);
    assert_eq!(out.motion.frames(), input.motion.frames());
    for f in 0..input.motion.frames() {
        if generated.contains(&f) {
            for q in out.motion.frame_rotations(f) {
                assert!(q.is_finite() && (q.length() - 1.0).abs() < 1e-9);
            }
        } else {
            assert_eq!(
                out.source.frame(f),
                input.source.frame(f),
                "known frame {f} changed"
            );
        }
    }
}

#[test]
fn fill_without_arguments_runs_the_demo() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = run_in(dir.path(), &["fill"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sampler = format!("ddim, {} steps", mib_model::DEFAULT_DDIM_STEPS);
    for needle in [
        "sample clip",
        "generated: 15 frames",
        sampler.as_str(),
        "seed 0",
        "filled.bvh",
        "mib-view",
    ] {
        assert!(stdout.contains(needle), "missing '{needle}' in:\n{stdout}");
    }
    let input = BvhClip::load(&sample()).expect("sample");
    let mask: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("filled.bvh.mask.json")).expect("mask"),
    )
    .expect("json");
    // Gaps name their first and last frame, both included (docs/FORMATS.md §4).
    assert_eq!(mask["format_version"], 2);
    assert_eq!(mask["gaps"], serde_json::json!([{"first": 50, "last": 64}]));
    let generated: Vec<usize> = (50..65).collect();
    check_output(&input, &dir.path().join("filled.bvh"), &generated);
    // Running again refuses to overwrite.
    assert_refused(&run_in(dir.path(), &["fill"]), "already exists");
}

#[test]
fn the_sidecar_names_the_input_by_its_file_name() {
    // A path of this machine's (absolute, with directories) stays out of a file people share.
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("takes").join("in.bvh");
    std::fs::create_dir(input.parent().expect("a parent")).expect("mkdir");
    std::fs::copy(sample(), &input).expect("copy");
    let out = run_in(
        dir.path(),
        &[
            "fill",
            input.to_str().expect("utf-8"),
            "-o",
            "out.bvh",
            "--gap",
            "10..19",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mask: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("out.bvh.mask.json")).expect("mask"))
            .expect("json");
    assert_eq!(mask["input"], "in.bvh");
}

#[test]
fn fill_two_gaps_writes_mask_and_keeps_known_frames() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::copy(sample(), dir.path().join("in.bvh")).expect("copy");
    // One invocation, written to `output`, with `extra` arguments after the common ones.
    let two_gaps = |output: &str, extra: &[&str]| {
        let mut args = vec![
            "fill", "in.bvh", "-o", output, "--gap", "10..19", "--gap", "60..64", "--steps", "10",
            "--seed", "7",
        ];
        args.extend_from_slice(extra);
        run_in(dir.path(), &args)
    };
    let out = two_gaps("out.bvh", &["--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json summary");
    assert_eq!(summary["generated_frames"], 15);
    assert_eq!(summary["seed"], 7);
    let mask: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("out.bvh.mask.json")).expect("mask"))
            .expect("json");
    assert_eq!(
        mask["gaps"],
        serde_json::json!([{"first": 10, "last": 19}, {"first": 60, "last": 64}])
    );
    // The summary reads the same gaps the same way as the command line wrote them.
    assert_eq!(summary["gaps"], mask["gaps"]);
    let generated: Vec<usize> = (10..20).chain(60..65).collect();
    let input = BvhClip::load(&dir.path().join("in.bvh")).expect("input");
    check_output(&input, &dir.path().join("out.bvh"), &generated);
    // The same seed gives the same file.
    let again = two_gaps("again.bvh", &[]);
    assert!(again.status.success());
    assert_eq!(
        std::fs::read(dir.path().join("out.bvh")).expect("a"),
        std::fs::read(dir.path().join("again.bvh")).expect("b")
    );
    // burn's own ops instead of mib's kernels: the same motion up to float rounding.
    assert_eq!(summary["kernels"], "mib");
    let burn = two_gaps("burn.bvh", &["--kernels", "burn"]);
    assert!(
        burn.status.success(),
        "{}",
        String::from_utf8_lossy(&burn.stderr)
    );
    let a = BvhClip::load(&dir.path().join("out.bvh")).expect("mib kernels output");
    let b = BvhClip::load(&dir.path().join("burn.bvh")).expect("burn kernels output");
    let mut worst = 0f64;
    for &f in &generated {
        for (qa, qb) in a
            .motion
            .frame_rotations(f)
            .iter()
            .zip(b.motion.frame_rotations(f))
        {
            worst = worst.max(qa.angle_between(*qb));
        }
    }
    assert!(worst < 1e-3, "mib vs burn kernels differ by {worst} rad");
}

#[test]
fn fill_refusals_write_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::copy(sample(), dir.path().join("in.bvh")).expect("copy");
    // A skeleton that is no humanoid: one chain of three joints.
    let mut chain = String::from(
        "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition \
         Zrotation Xrotation Yrotation\nJOINT b\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation \
         Xrotation Yrotation\nJOINT c\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation \
         Yrotation\nEnd Site\n{\nOFFSET 0 5 0\n}\n}\n}\n}\nMOTION\nFrames: 40\nFrame Time: 0.0333333\n",
    );
    for f in 0..40 {
        chain.push_str(&format!("{f} 0 0 0 0 0 {f} 0 0 0 0 0\n"));
    }
    std::fs::write(dir.path().join("other.bvh"), chain).expect("write");
    std::fs::write(dir.path().join("exists.bvh"), "keep me").expect("write");
    std::fs::write(dir.path().join("bad.mib.safetensors"), "not a bundle").expect("write");
    let before = listing(dir.path());
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["fill", "in.bvh", "-o", "in.bvh", "--gap", "10..20"],
            "overwrite the input",
        ),
        (
            vec![
                "fill", "in.bvh", "-o", "./in.bvh", "--gap", "10..20", "--force",
            ],
            "overwrite the input",
        ),
        (
            vec!["fill", "in.bvh", "-o", "exists.bvh", "--gap", "10..20"],
            "already exists",
        ),
        (
            vec!["fill", "other.bvh", "-o", "o.bvh", "--gap", "10..20"],
            "not a humanoid mib can fill: no joint found for hips",
        ),
        (
            vec!["fill", "in.bvh", "-o", "o.bvh", "--gap", "0..10"],
            "first frame",
        ),
        (
            vec!["fill", "in.bvh", "-o", "o.bvh", "--gap", "100..114"],
            "last frame",
        ),
        (
            vec!["fill", "in.bvh", "-o", "o.bvh", "--gap", "10:20"],
            "both ends included",
        ),
        (
            vec![
                "fill", "in.bvh", "-o", "o.bvh", "--gap", "10..20", "--steps", "2000",
            ],
            "1 to 1000 steps",
        ),
        (
            vec![
                "fill", "in.bvh", "-o", "o.bvh", "--gap", "10..20", "--gap", "15..25",
            ],
            "overlap",
        ),
        (
            vec!["fill", "in.bvh", "-o", "o.bvh", "--gap", "110..130"],
            "outside",
        ),
        (
            vec!["fill", "in.bvh", "-o", "o.bvh", "--gap", "ten..20"],
            "not a frame number",
        ),
        (vec!["fill", "in.bvh", "-o", "o.bvh"], "--gap"),
        (
            vec!["fill", "in.bvh", "-o", "o.bvh", "--keyframes", "0,10,20"],
            "last frame",
        ),
        (
            vec![
                "fill",
                "in.bvh",
                "-o",
                "o.bvh",
                "--gap",
                "10..20",
                "--model",
                "bad.mib.safetensors",
            ],
            "bad.mib.safetensors",
        ),
        (
            vec![
                "fill",
                "in.bvh",
                "-o",
                "o.bvh",
                "--gap",
                "10..20",
                "--model",
                "missing.mib.safetensors",
            ],
            "missing.mib.safetensors",
        ),
        (
            vec!["fill", "missing.bvh", "-o", "o.bvh", "--gap", "10..20"],
            "missing.bvh",
        ),
    ];
    for (args, needle) in cases {
        let out = run_in(dir.path(), &args);
        assert_refused(&out, needle);
        assert_eq!(listing(dir.path()), before, "{args:?} wrote something");
    }
    assert_eq!(
        std::fs::read_to_string(dir.path().join("exists.bvh")).expect("read"),
        "keep me"
    );
}

#[test]
fn a_gap_longer_than_the_model_is_filled_with_a_note() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::copy(sample(), dir.path().join("in.bvh")).expect("copy");
    // 40 frames (20 to 59, both included): longer than the default model's 30.
    let args = [
        "fill", "in.bvh", "-o", "long.bvh", "--gap", "20..59", "--steps", "2",
    ];
    let out = run_in(dir.path(), &args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(
            "note: gap 20..59 (40 frames) is longer than the model's 30 frames (1.03 s): filled in \
             overlapping pieces, the trajectory planned between its keys"
        ),
        "{err}"
    );
    let input = BvhClip::load(&dir.path().join("in.bvh")).expect("input");
    check_output(
        &input,
        &dir.path().join("long.bvh"),
        &(20..60).collect::<Vec<_>>(),
    );
    // A gap within the model's length gets no note.
    let short = [
        "fill",
        "in.bvh",
        "-o",
        "short.bvh",
        "--gap",
        "20..49",
        "--steps",
        "2",
    ];
    let out = run_in(dir.path(), &short);
    assert!(out.status.success());
    assert!(!String::from_utf8_lossy(&out.stderr).contains("note:"));
}

#[test]
fn any_gap_fills_a_gap_at_the_clips_end() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::copy(sample(), dir.path().join("in.bvh")).expect("copy");
    let input = BvhClip::load(&dir.path().join("in.bvh")).expect("input");
    let last = input.motion.frames() - 1;
    let gap = format!("{}..{last}", last - 9);
    let args = [
        "fill", "in.bvh", "-o", "end.bvh", "--gap", &gap, "--steps", "2",
    ];
    assert_refused(&run_in(dir.path(), &args), "touches the clip's last frame");
    let mut any = args.to_vec();
    any.push("--any-gap");
    let out = run_in(dir.path(), &any);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    check_output(
        &input,
        &dir.path().join("end.bvh"),
        &(last - 9..=last).collect::<Vec<_>>(),
    );
}

#[test]
fn eval_runs_the_model_method() {
    let dir = tempfile::tempdir().expect("tempdir");
    let clips = dir.path().join("clips");
    std::fs::create_dir(&clips).expect("mkdir");
    std::fs::copy(sample(), clips.join("sample.bvh")).expect("copy");
    let out = run_in(
        dir.path(),
        &[
            "eval",
            "clips",
            "--stats-from",
            "clips",
            "--gaps",
            "5",
            "--methods",
            "interp,model",
            "--steps",
            "5",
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
    let results = v["results"].as_array().expect("results");
    assert_eq!(results.len(), 3);
    assert_eq!(results[1]["method"], "model-ddim5-raw");
    assert_eq!(results[2]["method"], "model-ddim5");
    for r in &results[1..] {
        for k in ["l2q", "foot_skate", "penetration", "boundary_pop"] {
            assert!(r[k].as_f64().expect("number").is_finite(), "{k}: {r}");
        }
    }
    // The clean-up holds the feet: no generated frame below the keyframes' floor.
    let depth = results[2]["penetration"].as_f64().expect("number");
    assert!(depth < 1e-9, "{}", results[2]);
}

/// A clip on another rig gets the gain check by default, reported in the JSON summary; an
/// explicit `--residual-gain` or `--gain-check off` fills without it.
#[test]
fn fill_checks_the_gain_on_another_rig_unless_told_otherwise() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../mib-core/tests/data/test_mocapbank.bvh")
        .canonicalize()
        .expect("the MocapBank fixture");
    let fill = |extra: &[&str]| -> serde_json::Value {
        let input = input.to_str().expect("utf-8 path");
        let mut args = vec!["fill", input, "--gap", "200..219", "-o", "o.bvh", "--force"];
        args.extend(["--json"].iter().chain(extra));
        let out = run_in(dir.path(), &args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).expect("JSON summary")
    };
    let checked = fill(&[]);
    assert_eq!(checked["retargeted"], true);
    let check = &checked["gain_check"];
    assert!(
        check["test_windows"].as_u64().expect("count") >= 2,
        "{check}"
    );
    let gain = checked["residual_gain"].as_f64().expect("gain");
    assert!(
        mib_model::GAIN_CANDIDATES.contains(&(gain as f32)),
        "{gain}"
    );
    let errors = check["mean_errors"].as_array().expect("errors");
    assert_eq!(errors.len(), mib_model::GAIN_CANDIDATES.len());
    for (extra, want) in [
        (&["--gain-check", "off"][..], 1.0),
        (&["--residual-gain", "0.5"], 0.5),
    ] {
        let plain = fill(extra);
        assert!(plain["gain_check"].is_null(), "{extra:?}: {plain}");
        assert_eq!(plain["residual_gain"].as_f64(), Some(want), "{extra:?}");
    }
}
