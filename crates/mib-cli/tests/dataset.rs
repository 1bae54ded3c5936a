//! Whole-dataset checks on the Bandai-Namco-2 train and val splits (skipped with a reason when
//! the dataset is absent; `MIB_REQUIRE_DATA=1` makes absence a failure): every clip loads and
//! round-trips within 1e-6, `mib export` of the train split completes with the reference window
//! count and FK-consistent tensors, and `mib eval` reproduces REFERENCE.md's baseline table.

mod common;

use common::*;
use mib_core::BvhClip;
use std::path::Path;

#[test]
fn every_clip_loads_and_round_trips() {
    let Some(data) = data_dir() else { return };
    let mut count = 0;
    let mut worst = 0.0f64;
    for split in ["train", "val"] {
        let mut paths: Vec<_> = std::fs::read_dir(data.join(split))
            .expect("split dir")
            .map(|e| e.expect("entry").path())
            .collect();
        paths.sort();
        for p in paths
            .iter()
            .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
        {
            let clip = BvhClip::load(p).unwrap_or_else(|e| panic!("{e}"));
            let text = clip.to_bvh_string(&clip.motion).expect("writes");
            let again =
                BvhClip::parse(text.as_bytes(), Path::new("<round trip>")).expect("re-reads");
            let w = clip
                .source
                .values()
                .iter()
                .zip(again.source.values())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(w <= 1e-6, "{}: worst channel difference {w}", p.display());
            worst = worst.max(w);
            count += 1;
        }
    }
    eprintln!("{count} clips round-tripped, worst channel difference {worst:e}");
    assert_eq!(count, 2640);
}

#[test]
fn export_of_the_train_split_matches_the_reference_and_the_source() {
    let Some(data) = data_dir() else { return };
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("train.safetensors");
    let r = mib()
        .args(["export"])
        .arg(data.join("train"))
        .arg("-o")
        .arg(&out)
        .output()
        .expect("runs");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let bytes = std::fs::read(&out).expect("output");
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("safetensors");
    let meta = export_meta(&bytes);
    let (shape, _) = read_f32(&st, "Q");
    assert_eq!(shape, vec![10_927, 50, 22, 6]);
    assert_eq!(meta["skeleton"]["names"][1], "Hips");
    assert_eq!(meta["trajectory_joint"], 1);
    // FK of a few windows of a few clips against the source files.
    for clip_index in [0usize, 500, 1500] {
        let rel = meta["clips"][clip_index].as_str().expect("clip path");
        let clip = BvhClip::load(&data.join("train").join(rel)).expect("loads");
        check_export_windows(&st, &meta, &clip, clip_index as i64, 3);
    }
}

#[test]
fn eval_on_val_reproduces_the_reference_baselines() {
    let Some(data) = data_dir() else { return };
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("eval.json");
    let r = mib()
        .arg("eval")
        .arg(data.join("val"))
        .arg("--stats-from")
        .arg(data.join("train"))
        .arg("--json")
        .arg(&json)
        .output()
        .expect("runs");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).expect("json")).expect("parse");
    assert_eq!(v["windows"], 1184);
    // REFERENCE.md, Bandai-2 val split, seed protocol.
    let want = [
        ("interp", 5, 0.16823, 1.00360, 0.00182),
        ("interp", 10, 0.34917, 1.99852, 0.01115),
        ("interp", 15, 0.48407, 2.38816, 0.03128),
        ("zerovel", 5, 0.41545, 2.19157, 0.00369),
        ("zerovel", 10, 0.63205, 3.17610, 0.01523),
        ("zerovel", 15, 0.75404, 3.72138, 0.03705),
    ];
    for (m, gap, l2q, l2p, npss) in want {
        let row = v["results"]
            .as_array()
            .expect("results")
            .iter()
            .find(|r| r["method"] == m && r["gap"] == gap)
            .expect("row");
        for (k, w) in [("l2q", l2q), ("l2p", l2p), ("npss", npss)] {
            let got = row[k].as_f64().expect("number");
            assert!((got - w).abs() < 1e-4, "{m} gap {gap} {k}: {got} vs {w}");
        }
    }
}
