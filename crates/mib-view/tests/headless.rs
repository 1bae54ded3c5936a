//! Runs the real `mib-view` binary headlessly on a small generated clip and checks the pictures:
//! the skeleton is drawn where the camera frames it, moves the way the clip moves, and takes the
//! generated colour exactly on frames the mask sidecar marks as generated.
//!
//! Without a graphics adapter these tests print why they skip; with `MIB_REQUIRE_GPU=1` (CI,
//! after installing `mesa-vulkan-drivers`) they fail instead.

use image::RgbaImage;
use mib_core::{KnownFrames, MaskSidecar, save_bvh};
use mib_view::fixture::{self, TopJoint};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const FRAMES: usize = 24;
const GAP: std::ops::Range<usize> = 10..16;

/// Writes the walker clip and its mask sidecar into `dir`; returns the BVH path.
fn fixture_clip(dir: &Path, placeholder_root: bool) -> PathBuf {
    fixture_clip_under(
        dir,
        if placeholder_root {
            TopJoint::Origin
        } else {
            TopJoint::None
        },
    )
}

/// [`fixture_clip`] under any top joint.
fn fixture_clip_under(dir: &Path, top: TopJoint) -> PathBuf {
    let (skeleton, motion) = fixture::walker_under(FRAMES, top).expect("fixture builds");
    let path = dir.join(match top {
        TopJoint::None => "walk_plain.bvh",
        TopJoint::Origin => "walk.bvh",
        TopJoint::FarNoisy => "walk_far.bvh",
    });
    save_bvh(&path, &skeleton, &motion, None).expect("fixture saves");
    let known = KnownFrames::from_gaps(FRAMES, std::slice::from_ref(&GAP)).expect("valid gap");
    MaskSidecar::new(&known, "walk.bvh", "interpolation", None)
        .write_beside(&path)
        .expect("mask saves");
    path
}

/// Runs mib-view; `None` when there is no adapter and the test may skip.
fn run_view(args: &[&std::ffi::OsStr]) -> Option<Output> {
    let out = Command::new(env!("CARGO_BIN_EXE_mib-view"))
        .args(args)
        .output()
        .expect("mib-view runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    if out.status.code() == Some(2) && stderr.contains("no graphics adapter") {
        if std::env::var("MIB_REQUIRE_GPU").is_ok_and(|v| v == "1") {
            panic!("MIB_REQUIRE_GPU=1 but no adapter: {stderr}");
        }
        eprintln!(
            "skipping: no graphics adapter on this machine ({})",
            stderr.trim()
        );
        return None;
    }
    assert!(out.status.success(), "mib-view {args:?} failed: {stderr}");
    Some(out)
}

fn render_png(bvh: &Path, out: &Path, frame: usize, extra: &[&str]) -> Option<RgbaImage> {
    let frame = frame.to_string();
    let mut args: Vec<&std::ffi::OsStr> = vec![bvh.as_os_str(), "--png".as_ref(), out.as_os_str()];
    let fixed = ["--frame", frame.as_str(), "--size", "320x240"];
    args.extend(fixed.iter().map(std::ffi::OsStr::new));
    args.extend(extra.iter().map(|s| std::ffi::OsStr::new(*s)));
    run_view(&args)?;
    Some(image::open(out).expect("PNG decodes").to_rgba8())
}

/// Pixels of each skeleton colour class, and the box around all skeleton pixels.
#[derive(Debug)]
struct Census {
    orange: usize,
    blue_grey: usize,
    green: usize,
    min: (u32, u32),
    max: (u32, u32),
    centroid_x: f64,
}

fn census(img: &RgbaImage) -> Census {
    let mut c = Census {
        orange: 0,
        blue_grey: 0,
        green: 0,
        min: (u32::MAX, u32::MAX),
        max: (0, 0),
        centroid_x: 0.0,
    };
    let mut sum_x = 0.0;
    for (x, y, p) in img.enumerate_pixels() {
        let [r, g, b, _] = p.0.map(i32::from);
        let class = if r > 140 && r > b + 80 && g > b + 20 {
            &mut c.orange
        } else if b > r + 12 && b > g + 4 && b > 60 {
            &mut c.blue_grey
        } else if g > r + 40 && g > b + 10 {
            &mut c.green
        } else {
            continue;
        };
        *class += 1;
        c.min = (c.min.0.min(x), c.min.1.min(y));
        c.max = (c.max.0.max(x), c.max.1.max(y));
        sum_x += f64::from(x);
    }
    let n = (c.orange + c.blue_grey + c.green).max(1);
    c.centroid_x = sum_x / n as f64;
    c
}

#[test]
fn kept_and_generated_frames_are_drawn_in_their_colours_where_expected() {
    let dir = tempfile::tempdir().expect("temp dir");
    let bvh = fixture_clip(dir.path(), true);
    let Some(kept) = render_png(&bvh, &dir.path().join("kept.png"), 2, &[]) else {
        return;
    };
    let Some(generated) = render_png(&bvh, &dir.path().join("gen.png"), 12, &[]) else {
        return;
    };
    let Some(late) = render_png(&bvh, &dir.path().join("late.png"), 22, &[]) else {
        return;
    };
    let (k, g, l) = (census(&kept), census(&generated), census(&late));

    // Colours: kept frames blue-grey only, generated frames orange only.
    assert!(
        k.blue_grey > 300,
        "kept frame shows too little skeleton: {k:?}"
    );
    assert_eq!(k.orange, 0, "kept frame has generated-colour pixels: {k:?}");
    assert!(
        g.orange > 300,
        "generated frame shows too little orange: {g:?}"
    );
    assert!(
        g.blue_grey < g.orange / 50,
        "generated frame has kept-colour pixels: {g:?}"
    );

    // Region: the fitted camera keeps the figure inside the picture, away from the edges, and
    // tall enough to read; the clip walks along +X, which the default camera shows as rightwards.
    let (w, h) = kept.dimensions();
    for c in [&k, &g, &l] {
        assert!(
            c.min.0 > 2 && c.min.1 > 2 && c.max.0 < w - 3 && c.max.1 < h - 3,
            "figure touches the border: {c:?}"
        );
        assert!(c.max.1 - c.min.1 > h / 4, "figure too small: {c:?}");
    }
    assert!(
        k.centroid_x < g.centroid_x && g.centroid_x < l.centroid_x,
        "figure does not move right: {k:?} {g:?} {l:?}"
    );
    // Background in the corners.
    let bg = kept.get_pixel(1, 1).0;
    assert!(
        bg[0].abs_diff(30) < 12 && bg[2].abs_diff(34) < 12,
        "corner is not background: {bg:?}"
    );
}

/// Bandai as `mib fill` writes it: `joint_Root` static (up to model noise) at the origin, the
/// hips 4.3 m away. The body alone is framed, as big as the hips-rooted walker, and no bone
/// runs to the root: the pictures of both clips show the same figure.
#[test]
fn a_far_bookkeeping_root_is_neither_drawn_nor_framed() {
    let dir = tempfile::tempdir().expect("temp dir");
    let far = fixture_clip_under(dir.path(), TopJoint::FarNoisy);
    let plain = fixture_clip(dir.path(), false);

    // The scene's geometry, exactly: no bone from the root, framing without it.
    let track = mib_view::Track::load(&far, None).expect("loads");
    assert_eq!(track.bookkeeping, [0], "joint_Root is bookkeeping");
    let opts = mib_view::scene::SceneOptions::default();
    let bounds = mib_view::scene::scene_bounds(&[&track], None, &opts);
    let root = track.poses.frame_positions(0)[0].as_vec3();
    assert!(
        root.cmplt(bounds.min).any() || root.cmpgt(bounds.max).any(),
        "root {root} inside the framing {bounds:?}"
    );
    for f in 0..FRAMES {
        let scene = mib_view::scene::build_scene(&[&track], None, f, &opts);
        let pos = track.poses.frame_positions(f);
        for b in &scene.solid.bones {
            let a = glam::Vec3::from_slice(&b.translation[..3]);
            let q = glam::Quat::from_array(b.rotation);
            let e = a + q * glam::Vec3::Y * b.scale[1];
            let root = pos[0].as_vec3();
            assert!(
                a.distance(root) > 1.0 && e.distance(root) > 1.0,
                "frame {f}: bone {a}..{e} runs to the root {root}"
            );
        }
    }

    // The pictures: the same figure, as large, in the same place.
    let Some(far_img) = render_png(&far, &dir.path().join("far.png"), 12, &[]) else {
        return;
    };
    let Some(plain_img) = render_png(&plain, &dir.path().join("plain.png"), 12, &[]) else {
        return;
    };
    let (a, b) = (census(&far_img), census(&plain_img));
    let (w, h) = far_img.dimensions();
    assert!(
        a.min.0 > 2 && a.min.1 > 2 && a.max.0 < w - 3 && a.max.1 < h - 3,
        "figure touches the border: {a:?}"
    );
    let (ha, hb) = (a.max.1 - a.min.1, b.max.1 - b.min.1);
    assert!(
        ha > h / 3 && ha.abs_diff(hb) <= hb / 10,
        "figure height {ha} px, hips-rooted walker {hb} px: {a:?} {b:?}"
    );
    let (na, nb) = (a.orange + a.blue_grey, b.orange + b.blue_grey);
    assert!(
        na.abs_diff(nb) <= nb / 10,
        "different amounts of skeleton: {a:?} {b:?}"
    );
}

#[test]
fn compare_overlays_a_ghost_and_sheets_mark_generated_tiles() {
    let dir = tempfile::tempdir().expect("temp dir");
    let bvh = fixture_clip(dir.path(), true);
    let reference = fixture_clip(dir.path(), false);
    let out = dir.path().join("cmp.png");
    let Some(img) = render_png(
        &bvh,
        &out,
        12,
        &[
            "--compare",
            reference.to_str().expect("utf-8 temp path"),
            "--side-by-side",
        ],
    ) else {
        return;
    };
    let c = census(&img);
    assert!(
        c.green > 300 && c.orange > 300,
        "reference beside the generated frame: {c:?}"
    );

    let sheet = dir.path().join("sheet.png");
    let args: Vec<&std::ffi::OsStr> = [
        bvh.as_os_str(),
        "--contact-sheet".as_ref(),
        sheet.as_os_str(),
    ]
    .into_iter()
    .chain(
        ["--tiles", "4", "--cols", "4", "--size", "160x120"]
            .iter()
            .map(std::ffi::OsStr::new),
    )
    .collect();
    let Some(_) = run_view(&args) else { return };
    let img = image::open(&sheet).expect("sheet decodes").to_rgba8();
    assert_eq!(img.dimensions(), (640, 120));
    // Tiles show frames 0, 7, 15, 23: only 15 lies in the generated range 10..16.
    let strip: Vec<[u8; 4]> = (0..4).map(|i| img.get_pixel(i * 160 + 80, 118).0).collect();
    assert!(
        strip[2][0] > 200 && strip[2][2] < 80,
        "tile 2 strip should be orange: {strip:?}"
    );
    for i in [0, 1, 3] {
        assert!(
            strip[i][2] > strip[i][0],
            "tile {i} strip should be blue-grey: {strip:?}"
        );
    }

    let gif = dir.path().join("walk.gif");
    let args: Vec<&std::ffi::OsStr> = [bvh.as_os_str(), "--gif".as_ref(), gif.as_os_str()]
        .into_iter()
        .chain(
            ["--step", "6", "--size", "96x72"]
                .iter()
                .map(std::ffi::OsStr::new),
        )
        .collect();
    let Some(_) = run_view(&args) else { return };
    let first = image::open(&gif).expect("GIF decodes");
    assert_eq!((first.width(), first.height()), (96, 72));
}

#[test]
fn bad_input_exits_2_with_a_message() {
    let dir = tempfile::tempdir().expect("temp dir");
    let bad = dir.path().join("bad.bvh");
    std::fs::write(&bad, "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0\n").expect("write");
    let out_png = dir.path().join("x.png");
    let missing = dir.path().join("missing.bvh");
    for args in [
        [bad.as_os_str(), "--png".as_ref(), out_png.as_os_str()],
        [missing.as_os_str(), "--png".as_ref(), out_png.as_os_str()],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_mib-view"))
            .args(args)
            .output()
            .expect("mib-view runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains("mib-view: error:") && !stderr.contains("panicked"),
            "{stderr}"
        );
    }
    // A sidecar from an older mib (half-open [start, end] gaps) is refused, saying why.
    let old = fixture_clip(dir.path(), false);
    std::fs::write(
        dir.path().join("walk_plain.bvh.mask.json"),
        r#"{"format_version": 1, "frames": 24, "generated": [10], "gaps": [[10, 11]]}"#,
    )
    .expect("write");
    let out = Command::new(env!("CARGO_BIN_EXE_mib-view"))
        .args([old.as_os_str(), "--png".as_ref(), out_png.as_os_str()])
        .output()
        .expect("mib-view runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("walk_plain.bvh.mask.json") && stderr.contains("format_version 1"),
        "{stderr}"
    );
    // A frame outside the clip is bad input too (needs the renderer to get that far).
    let bvh = fixture_clip(dir.path(), true);
    let out = Command::new(env!("CARGO_BIN_EXE_mib-view"))
        .args([
            bvh.as_os_str(),
            "--png".as_ref(),
            out_png.as_os_str(),
            "--frame".as_ref(),
            "999".as_ref(),
        ])
        .output()
        .expect("mib-view runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("frame 999") || stderr.contains("no graphics adapter"),
        "{stderr}"
    );
}
