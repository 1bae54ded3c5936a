//! The Blender add-on, tested in Blender itself: packs `integrations/blender/mib_blender` with
//! the code of `cargo xtask blender-addon`, then runs `integrations/blender/tests/test_fill.py`
//! in a headless Blender (`blender -b --factory-startup`) against this test build of `mib`. The
//! script installs the zip, imports the MocapBank fixture, the sample walk and a Mixamo clip of
//! `../shared/data/foreign` with Blender's BVH importer, builds FBX-like and Rigify-named rigs
//! from them at 24, 30 and 60 fps, deletes the keys of a 1 s range, fills it with the operator
//! and checks the kept keys, the generated frames against `mib fill` on the same BVH, undo, a
//! refill with another seed and the error messages (its docstring has the details).
//!
//! Without Blender (`MIB_BLENDER`, default `blender` on PATH) the test prints why it skips;
//! `MIB_REQUIRE_BLENDER=1` (CI) makes a missing Blender a failure, and `MIB_REQUIRE_DATA=1` a
//! missing `../shared/data/foreign`.

// The packaging code of `cargo xtask blender-addon`, compiled into this test so that the test
// installs exactly the zip the task writes.
#[allow(dead_code)]
#[path = "../../../xtask/src/blender_addon.rs"]
mod blender_addon;

use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn required(var: &str) -> bool {
    std::env::var(var).is_ok_and(|v| v == "1")
}

/// The Blender executable, or `None` with a printed reason (a failure under
/// `MIB_REQUIRE_BLENDER=1`).
fn blender() -> Option<String> {
    let exe = std::env::var("MIB_BLENDER").unwrap_or_else(|_| "blender".to_string());
    let found = Command::new(&exe)
        .args(["-b", "--factory-startup", "--version"])
        .output()
        .is_ok_and(|o| o.status.success());
    if found {
        return Some(exe);
    }
    let reason = format!(
        "Blender not found (`{exe} --version` failed; install it, e.g. `apt-get install blender`, \
         or set MIB_BLENDER)"
    );
    if required("MIB_REQUIRE_BLENDER") {
        panic!("MIB_REQUIRE_BLENDER=1 but {reason}");
    }
    eprintln!("skipping: {reason}");
    None
}

/// The foreign clips, or `None` with a printed reason (a failure under `MIB_REQUIRE_DATA=1`).
fn foreign_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MIB_FOREIGN_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("../shared/data/foreign"));
    if dir.join("joe_walk_in_circle.bvh").is_file() {
        return Some(dir);
    }
    let reason = format!("foreign clips not found at {}", dir.display());
    if required("MIB_REQUIRE_DATA") {
        panic!("MIB_REQUIRE_DATA=1 but {reason}");
    }
    eprintln!("skipping: {reason}");
    None
}

#[test]
fn the_addon_fills_in_blender_as_mib_fill_does() {
    let (Some(blender), Some(foreign)) = (blender(), foreign_dir()) else {
        return;
    };
    let tmp = tempfile::tempdir().expect("a temporary directory");
    let zip = tmp.path().join("mib_blender.zip");
    let root = workspace();
    let entries = blender_addon::build_zip(&root.join(blender_addon::SOURCE), &zip)
        .expect("the add-on zip is written");
    assert!(entries.iter().any(|e| e == "mib_blender/__init__.py"));

    // Blender's user folders inside the temporary directory: the installed add-on and its
    // preferences never reach the user's own Blender.
    let config = tmp.path().join("blender-config");
    let out = Command::new(&blender)
        .env("BLENDER_USER_CONFIG", &config)
        .env("BLENDER_USER_SCRIPTS", config.join("scripts"))
        .args([
            "-b",
            "--factory-startup",
            "--python-exit-code",
            "1",
            "--python",
        ])
        .arg(root.join("integrations/blender/tests/test_fill.py"))
        .arg("--")
        .arg("--zip")
        .arg(&zip)
        .arg("--mib")
        .arg(env!("CARGO_BIN_EXE_mib"))
        .arg("--fixture")
        .arg(root.join("crates/mib-core/tests/data/test_mocapbank.bvh"))
        .arg("--sample")
        .arg(root.join("crates/mib-cli/assets/sample.bvh"))
        .arg("--foreign")
        .arg(&foreign)
        .arg("--work")
        .arg(tmp.path().join("work"))
        .output()
        .expect("Blender runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "the Blender test failed ({}):\n{stdout}\n{stderr}",
        out.status
    );
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .unwrap_or_else(|| panic!("no RESULT line:\n{stdout}\n{stderr}"));
    let result: serde_json::Value = serde_json::from_str(line).expect("RESULT is JSON");
    eprintln!(
        "{}",
        serde_json::to_string_pretty(&result).unwrap_or_default()
    );
    assert_eq!(result["failures"], serde_json::json!([]));

    // The script's checks, restated on what it measured.
    let cases = result["cases"].as_object().expect("cases");
    assert_eq!(cases.len(), 4, "four rigs: {cases:?}");
    let fps: Vec<u64> = cases.values().filter_map(|c| c["fps"].as_u64()).collect();
    for want in [24, 30, 60] {
        assert!(fps.contains(&want), "no case at {want} fps: {fps:?}");
    }
    for (name, c) in cases {
        assert_eq!(c["keyed_pose_max_diff"], 0.0, "{name}: keyed pose changed");
        let d = c["generated_world_max_diff"].as_f64().expect("measured");
        assert!(
            d <= 1e-3,
            "{name}: generated frames off mib fill by {d} of body height"
        );
    }
    let undo = &cases["bvh-import-mocapbank-30fps"];
    assert_eq!(undo["undo_restores_exactly"], true);
    assert_eq!(undo["redo_restores_fill"], true);
    let refill = &cases["fbx-like-mixamo-60fps"];
    assert!(refill["refill_changed_generated_keys"].as_u64() > Some(0));
    assert_eq!(result["selected_pairs_only"], true);
    let errors = result["errors"].as_object().expect("errors");
    assert_eq!(errors.len(), 4, "{errors:?}");
}
