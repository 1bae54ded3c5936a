//! BVH round trips on real and generated files, and the interpolation baseline on a real clip.

use glam::DVec3;
use mib_core::window::{canonical_windows, window_starts};
use mib_core::{
    BvhClip, Canonical, KnownFrames, MetricsAccumulator, PosStatsBuilder, baseline,
    forward_kinematics,
};
use std::fmt::Write;
use std::path::Path;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn assert_round_trip(clip: &BvhClip) {
    let text = clip.to_bvh_string(&clip.motion).expect("writes");
    let again = BvhClip::parse(text.as_bytes(), Path::new("<round trip>")).expect("re-reads");
    assert_eq!(again.skeleton, clip.skeleton);
    assert_eq!(again.source.frames(), clip.source.frames());
    let worst = clip
        .source
        .values()
        .iter()
        .zip(again.source.values())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-6, "worst channel difference {worst}");
}

#[test]
fn mocapbank_capture_round_trips() {
    let clip = BvhClip::load(&fixture("test_mocapbank.bvh")).expect("loads");
    assert_eq!(clip.motion.frames(), 455);
    assert_eq!(clip.skeleton.names()[0], "Hips");
    assert_round_trip(&clip);
    // Written without the reference values, the poses still come back (Euler branches may differ).
    let text = mib_core::write_bvh_string(&clip.skeleton, &clip.motion, None).expect("writes");
    let again = BvhClip::parse(text.as_bytes(), Path::new("<no reference>")).expect("re-reads");
    let (a, b) = (
        forward_kinematics(&clip.skeleton, &clip.motion).expect("fk"),
        forward_kinematics(&again.skeleton, &again.motion).expect("fk"),
    );
    for (p, q) in a.positions().iter().zip(b.positions()) {
        assert!(p.abs_diff_eq(*q, 1e-4), "{p} vs {q}");
    }
}

/// A LaFAN1-layout file: 22 joints, a 6-channel root, 3-channel `Zrotation Yrotation Xrotation`
/// joints, centimetres, values written with 6 decimals.
fn lafan1_layout_text(frames: usize) -> String {
    let parents: [i32; 22] = [
        -1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 11, 14, 15, 16, 11, 18, 19, 20,
    ];
    let mut s = String::from("HIERARCHY\n");
    fn write_joint(s: &mut String, parents: &[i32], j: usize, depth: usize) {
        let ind = "  ".repeat(depth);
        let kw = if j == 0 { "ROOT" } else { "JOINT" };
        let _ = writeln!(s, "{ind}{kw} J{j}\n{ind}{{");
        let _ = writeln!(
            s,
            "{ind}  OFFSET {:.6} {:.6} {:.6}",
            j as f64 * 0.5,
            10.0 + j as f64,
            -(j as f64) * 0.25
        );
        if j == 0 {
            let _ = writeln!(
                s,
                "{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
            );
        } else {
            let _ = writeln!(s, "{ind}  CHANNELS 3 Zrotation Yrotation Xrotation");
        }
        let children: Vec<usize> = (0..parents.len())
            .filter(|&c| parents[c] == j as i32)
            .collect();
        if children.is_empty() {
            let _ = writeln!(
                s,
                "{ind}  End Site\n{ind}  {{\n{ind}    OFFSET 0.000000 5.000000 0.000000\n{ind}  }}"
            );
        }
        for c in children {
            write_joint(s, parents, c, depth + 1);
        }
        let _ = writeln!(s, "{ind}}}");
    }
    write_joint(&mut s, &parents, 0, 0);
    let _ = writeln!(s, "MOTION\nFrames: {frames}\nFrame Time: 0.033333");
    for f in 0..frames {
        let t = f as f64;
        let mut vals = vec![100.0 + 3.0 * t, 90.0 + (0.2 * t).sin(), -250.0 + 1.5 * t];
        for j in 0..22 {
            let a = j as f64 * 0.37 + t * 0.05;
            vals.extend([
                40.0 * a.sin() + 170.0 * (j == 3) as u8 as f64,
                60.0 * (1.3 * a).cos(),
                100.0 * (0.7 * a).sin(),
            ]);
        }
        let line: Vec<String> = vals.iter().map(|v| format!("{v:.6}")).collect();
        let _ = writeln!(s, "{}", line.join(" "));
    }
    s
}

#[test]
fn lafan1_layout_round_trips_and_canonicalises_on_joint_0() {
    let text = lafan1_layout_text(80);
    let clip = BvhClip::parse(text.as_bytes(), Path::new("lafan1.bvh")).expect("parses");
    assert_eq!(clip.skeleton.len(), 22);
    assert_eq!(clip.skeleton.channel_count(), 6 + 21 * 3);
    assert_round_trip(&clip);
    let c = Canonical::default()
        .resolve(&clip.skeleton, &clip.motion)
        .expect("resolves");
    assert_eq!(c.trajectory_joint, 0);
    assert_eq!(c.forward_axis, DVec3::Y);
    let w = canonical_windows(&clip.skeleton, &clip.motion, &[10], 50, &c).expect("windows");
    let g = forward_kinematics(&clip.skeleton, &w[0]).expect("fk");
    let fwd = g.rotations()[9 * 22] * DVec3::Y;
    assert!(fwd.z.abs() < 1e-9 && fwd.x > 0.0);
}

#[test]
fn interpolation_beats_zero_velocity_on_a_real_clip() {
    let clip = BvhClip::load(&fixture("test_mocapbank.bvh")).expect("loads");
    let c = Canonical::default()
        .resolve(&clip.skeleton, &clip.motion)
        .expect("resolves");
    let starts = window_starts(clip.motion.frames(), 50, 20);
    let windows =
        canonical_windows(&clip.skeleton, &clip.motion, &starts, 50, &c).expect("windows");
    let mut stats = PosStatsBuilder::new(clip.skeleton.len());
    for w in &windows {
        stats
            .add_window(&clip.skeleton, w)
            .expect("matching joints");
    }
    let stats = stats.finish();
    let known = KnownFrames::from_gaps(50, &[20..30]).expect("gap");
    let frames: Vec<usize> = (20..30).collect();
    let (mut interp, mut zerovel) = (MetricsAccumulator::new(), MetricsAccumulator::new());
    for w in &windows {
        let i = baseline::interpolate(w, &known).expect("interp");
        let z = baseline::zero_velocity(w, &known).expect("zerovel");
        interp
            .add(&clip.skeleton, w, &i, &frames, &stats)
            .expect("adds");
        zerovel
            .add(&clip.skeleton, w, &z, &frames, &stats)
            .expect("adds");
    }
    let (i, z) = (interp.finish(), zerovel.finish());
    assert!(windows.len() >= 20);
    assert!(
        i.l2q < z.l2q && i.l2p < z.l2p,
        "interp {i:?} vs zero-velocity {z:?}"
    );
}
