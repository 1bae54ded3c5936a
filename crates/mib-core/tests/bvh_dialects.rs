//! The BVH that exists in the wild, generated here: punctuation in joint names, leaf joints
//! without End Site, every line ending, indentation and header spelling, byte-order marks,
//! scientific notation, zero-length bones, position channels on any joint, every rotation order,
//! offsets read and written verbatim in f64, and malformed files reported with file and line.
//! Each file is compared value by value (bits) with what it declares, and round-tripped.

mod common;

use common::{assert_round_trip, assert_same_skeleton, assert_same_values, parse};
use glam::{DQuat, DVec3};
use mib_core::{BvhClip, Channel, EulerOrder};
use std::path::Path;

/// The f64 a decimal text denotes.
fn f(text: &str) -> f64 {
    text.parse().expect("a number")
}

/// `OFFSET`, `CHANNELS` and frame values of `clip` at frame `frame`, channel `c`, as bits.
fn value(clip: &BvhClip, frame: usize, c: usize) -> u64 {
    clip.source.frame(frame)[c].to_bits()
}

#[test]
fn joint_names_keep_their_punctuation() {
    let names = [
        "mixamorig7:Hips",
        "mixamorig7:LeftUpLeg",
        "Bip01 L Thigh",
        "joint-1.2(a)[b]#x",
        "Kopf_Ä_頭",
        "L_Wrist_End",
    ];
    let mut text = String::from("HIERARCHY\n");
    for (i, n) in names.iter().enumerate() {
        let kw = if i == 0 { "ROOT" } else { "JOINT" };
        text +=
            &format!("{kw} {n}\n{{\nOFFSET 0 {i} 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n");
    }
    text += "End Site\n{\nOFFSET 0 1 0\n}\n";
    text += &"}\n".repeat(names.len());
    text += &format!(
        "MOTION\nFrames: 1\nFrame Time: 0.0333333\n{}\n",
        "0 ".repeat(18)
    );
    let clip = parse("names.bvh", &text);
    assert_eq!(clip.skeleton.names(), names.map(String::from));
    assert_eq!(clip.skeleton.find("mixamorig7:LeftUpLeg"), Some(1));
    let written = assert_round_trip(&clip, "names");
    assert!(written.contains("JOINT Bip01 L Thigh\n"), "{written}");
}

#[test]
fn leaf_joints_need_no_end_site() {
    // SFU-style leaves: with CHANNELS and no End Site, and without either.
    let text = "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation\n\tJOINT L_Wrist_End\n\t{\n\t\tOFFSET 1.5 0 0\n\t\tCHANNELS 3 Xrotation Yrotation Zrotation\n\t}\n\tJOINT Prop\n\t{\n\t\tOFFSET 0 2.5 0\n\t}\n\tJOINT Head\n\t{\n\t\tOFFSET 0 3 0\n\t\tCHANNELS 3 Xrotation Yrotation Zrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 4 0\n\t\t}\n\t}\n}\nMOTION\nFrames: 2\nFrame Time: 0.008333\n1 2 3 4 5 6 7 8 9 10 11 12\n-1 -2 -3 -4 -5 -6 -7 -8 -9 -10 -11 -12\n";
    let clip = parse("leaves.bvh", text);
    let s = &clip.skeleton;
    assert_eq!(
        s.names(),
        ["Hips", "L_Wrist_End", "Prop", "Head"].map(String::from)
    );
    assert_eq!(s.parents(), &[None, Some(0), Some(0), Some(0)]);
    assert_eq!(
        s.end_sites(),
        &[None, None, None, Some(DVec3::new(0.0, 4.0, 0.0))]
    );
    assert_eq!(s.channels()[1].len(), 3);
    assert!(s.channels()[2].is_empty());
    assert_eq!(s.rotation_orders()[2], None);
    assert_eq!(clip.source.frame(1)[6..9], [-7.0, -8.0, -9.0]);
    // The channel-less leaf is at its offset, unrotated, in every frame.
    assert_eq!(clip.motion.translation(1, 2), DVec3::new(0.0, 2.5, 0.0));
    assert_eq!(clip.motion.rotation(1, 2), DQuat::IDENTITY);
    let written = assert_round_trip(&clip, "leaves");
    assert_eq!(written.matches("End Site").count(), 1, "{written}");
}

/// A small file in the most ordinary spelling: `\n`, tab indentation, `Frames: N`.
const PLAIN: &str = "HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 10.5 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.0083
1 2 3 10 20 30 5 6 7
1.5 2.5 3.5 -170 95 30 -0.5 6 7
2 3 4 0 0 0 0 0 0
";

#[test]
fn every_spelling_of_the_same_file_reads_the_same() {
    let want = parse("plain.bvh", PLAIN);
    assert_eq!(want.motion.frames(), 3);
    assert_eq!(want.motion.frame_time(), 0.0083);
    let crlf = PLAIN.replace('\n', "\r\n");
    let variants: Vec<(&str, String)> = vec![
        ("CRLF", crlf.clone()),
        ("lone CR", PLAIN.replace('\n', "\r")),
        ("BOM", format!("\u{feff}{PLAIN}")),
        ("BOM and CRLF", format!("\u{feff}{crlf}")),
        ("spaces", PLAIN.replace('\t', "    ")),
        ("no indentation", PLAIN.replace('\t', "")),
        (
            "tab after Frames:",
            PLAIN.replace("Frames: 3", "Frames:\t3"),
        ),
        (
            "tab after Frame Time:",
            PLAIN.replace("Frame Time: 0.0083", "Frame Time:\t0.0083"),
        ),
        (
            "tabs and spaces in Frame Time",
            PLAIN.replace("Frame Time: 0.0083", "Frame \t  Time:  \t0.0083"),
        ),
        ("no space after colons", PLAIN.replace(": ", ":")),
        ("space before colons", PLAIN.replace(": ", " : ")),
        (
            "other case",
            PLAIN
                .replace("Frames:", "FRAMES:")
                .replace("Frame Time", "frame time")
                .replace("End Site", "End site")
                .replace("MOTION", "Motion"),
        ),
        ("trailing whitespace", PLAIN.replace('\n', " \t \n")),
        (
            "blank lines between frames",
            PLAIN
                .replace("7\n", "7\n\n  \t\n")
                .replace("Frames: 3\n", "Frames: 3\n\n"),
        ),
        ("tabs between values", {
            let (head, frames) = PLAIN.split_at(PLAIN.find("1 2 3").expect("frames"));
            format!("{head}{}", frames.replace(' ', "\t"))
        }),
        ("no final newline", PLAIN.trim_end().to_string()),
        (
            "braces without whitespace",
            PLAIN
                .replace("ROOT Hips\n{", "ROOT Hips{")
                .replace("\t\t\tOFFSET 0 5 0\n\t\t}", "\t\t\tOFFSET 0 5 0}"),
        ),
        (
            "scientific notation",
            PLAIN
                .replace("OFFSET 0 10.5 0", "OFFSET 0e0 1.05E+1 0.0e-3")
                .replace("1.5 2.5 3.5 -170", "15e-1 2.5E0 0.35e+1 -1.7E2"),
        ),
    ];
    for (what, text) in &variants {
        let got = parse(what, text);
        assert_same_skeleton(&got.skeleton, &want.skeleton, what);
        assert_same_values(&got, &want, what);
        assert_round_trip(&got, what);
    }
}

#[test]
fn scientific_notation_is_read_exactly() {
    let text = PLAIN
        .replace("OFFSET 0 10.5 0", "OFFSET 1.2e-05 -3E+02 7.5e1")
        .replace(
            "1 2 3 10 20 30 5 6 7",
            "1.2e-05 -3E+02 1e0 2.5E-1 0 0 1E-10 0 0",
        );
    let clip = parse("sci.bvh", &text);
    assert_eq!(
        clip.skeleton.offsets()[1].to_array().map(f64::to_bits),
        [f("1.2e-05"), -300.0, 75.0].map(f64::to_bits)
    );
    let want: [f64; 9] = [1.2e-05, -300.0, 1.0, 0.25, 0.0, 0.0, 1e-10, 0.0, 0.0];
    for (c, w) in want.iter().enumerate() {
        assert_eq!(value(&clip, 0, c), w.to_bits(), "channel {c}");
    }
    assert_eq!(
        clip.motion.translation(0, 0),
        DVec3::new(1.2e-05, -300.0, 1.0)
    );
    assert_round_trip(&clip, "sci");
}

#[test]
fn zero_length_bones_load_and_round_trip() {
    // CMU-style: LHipJoint and LowerBack are internal joints with OFFSET 0 0 0.
    let text = "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n\tJOINT LHipJoint\n\t{\n\t\tOFFSET 0 0 0\n\t\tCHANNELS 3 Zrotation Yrotation Xrotation\n\t\tJOINT LeftUpLeg\n\t\t{\n\t\t\tOFFSET 1.36306 -1.79463 0.83929\n\t\t\tCHANNELS 3 Zrotation Yrotation Xrotation\n\t\t\tEnd Site\n\t\t\t{\n\t\t\t\tOFFSET 0 0 0\n\t\t\t}\n\t\t}\n\t}\n\tJOINT LowerBack\n\t{\n\t\tOFFSET 0 0 0\n\t\tCHANNELS 3 Zrotation Yrotation Xrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 2 0\n\t\t}\n\t}\n}\nMOTION\nFrames: 1\nFrame Time: 0.008333\n0 17 0 0 0 0 10 0 0 20 0 0 0 0 0\n";
    let clip = parse("cmu.bvh", text);
    assert_eq!(clip.skeleton.offsets()[1], DVec3::ZERO);
    assert_eq!(clip.skeleton.offsets()[3], DVec3::ZERO);
    assert_eq!(clip.skeleton.end_sites()[2], Some(DVec3::ZERO));
    assert_eq!(
        clip.skeleton.offsets()[2].to_array().map(f64::to_bits),
        [f("1.36306"), f("-1.79463"), f("0.83929")].map(f64::to_bits)
    );
    let g = mib_core::forward_kinematics(&clip.skeleton, &clip.motion).expect("fk");
    // A zero-length bone puts the child at its parent.
    assert_eq!(g.positions()[1], g.positions()[0]);
    assert!(g.positions().iter().all(|p| p.is_finite()));
    assert_round_trip(&clip, "zero-length bones");
}

/// The local rotation of Euler angles in degrees applied in channel order, from glam's
/// single-axis quaternions: `Rz · Rx · Ry` for `Zrotation Xrotation Yrotation`.
fn composed(axes: [char; 3], deg: [f64; 3]) -> DQuat {
    axes.iter()
        .zip(deg)
        .map(|(a, d)| {
            let r = d.to_radians();
            match a {
                'X' => DQuat::from_rotation_x(r),
                'Y' => DQuat::from_rotation_y(r),
                _ => DQuat::from_rotation_z(r),
            }
        })
        .fold(DQuat::IDENTITY, |acc, q| acc * q)
}

#[test]
fn every_rotation_order_and_position_channels_on_any_joint() {
    // One joint per rotation order, each with a different set of position channels in a
    // different place on its CHANNELS line.
    let joints: [(&str, [char; 3], EulerOrder, &str); 6] = [
        (
            "a",
            ['X', 'Y', 'Z'],
            EulerOrder::XYZ,
            "Xrotation Yrotation Zrotation",
        ),
        (
            "b",
            ['X', 'Z', 'Y'],
            EulerOrder::XZY,
            "Xposition Zposition Xrotation Zrotation Yrotation",
        ),
        (
            "c",
            ['Y', 'X', 'Z'],
            EulerOrder::YXZ,
            "Yrotation Yposition Xrotation Zrotation",
        ),
        (
            "d",
            ['Y', 'Z', 'X'],
            EulerOrder::YZX,
            "Yrotation Zrotation Xrotation Zposition",
        ),
        (
            "e",
            ['Z', 'X', 'Y'],
            EulerOrder::ZXY,
            "Zrotation Xposition Xrotation Yposition Yrotation Zposition",
        ),
        (
            "f",
            ['Z', 'Y', 'X'],
            EulerOrder::ZYX,
            "Zposition Yposition Xposition Zrotation Yrotation Xrotation",
        ),
    ];
    let mut text = String::from("HIERARCHY\n");
    for (i, (name, _, _, ch)) in joints.iter().enumerate() {
        let kw = if i == 0 { "ROOT" } else { "JOINT" };
        let n = ch.split(' ').count();
        text += &format!("{kw} {name}\n{{\nOFFSET {i}.25 -{i}.5 {i}\nCHANNELS {n} {ch}\n");
    }
    text += "End Site\n{\nOFFSET 0 1 0\n}\n";
    text += &"}\n".repeat(joints.len());
    // Frame values: position channels get 100·joint + axis, rotations 10, 20, 30 plus joint.
    let mut frame = Vec::new();
    for (i, (_, _, _, ch)) in joints.iter().enumerate() {
        let mut r = 0;
        for c in ch.split(' ') {
            if c.ends_with("position") {
                let axis = (c.as_bytes()[0] - b'X') as usize;
                frame.push(format!("{}", 100 * i + axis));
            } else {
                r += 1;
                frame.push(format!("{}", 10 * r + i));
            }
        }
    }
    text += &format!("MOTION\nFrames: 1\nFrame Time: 0.04\n{}\n", frame.join(" "));
    let clip = parse("orders.bvh", &text);
    for (i, (name, axes, order, ch)) in joints.iter().enumerate() {
        assert_eq!(clip.skeleton.names()[i], *name);
        assert_eq!(clip.skeleton.rotation_orders()[i], Some(*order), "{name}");
        let channels: Vec<&str> = clip.skeleton.channels()[i]
            .iter()
            .map(|c| c.as_str())
            .collect();
        assert_eq!(channels.join(" "), *ch);
        let deg = [10.0, 20.0, 30.0].map(|d| d + i as f64);
        let q = clip.motion.rotation(0, i);
        let want = composed(*axes, deg);
        assert!(
            q.dot(want).abs() > 1.0 - 1e-12,
            "{name}: {q} vs {want} ({order:?})"
        );
        // Position channels replace their axis of the offset; the others keep it.
        let offset = DVec3::new(i as f64 + 0.25, -(i as f64) - 0.5, i as f64);
        let mut t = offset;
        for c in &clip.skeleton.channels()[i] {
            if !c.is_rotation() {
                t[c.axis().index()] = (100 * i + c.axis().index()) as f64;
            }
        }
        assert_eq!(clip.motion.translation(0, i), t, "{name}");
    }
    // Joint b has only X and Z positions: its Y is the offset's.
    assert_eq!(
        clip.motion.translation(0, 1),
        DVec3::new(100.0, -1.5, 102.0)
    );
    assert!(clip.skeleton.channels()[5].contains(&Channel::Zposition));
    assert_round_trip(&clip, "rotation orders");
}

#[test]
fn offsets_are_read_and_written_verbatim_in_f64() {
    // Decimals with more digits than an f32 holds, and values f32 would round.
    let texts = [
        "99.793892",
        "-0.011408",
        "0.1",
        "0.30000000000000004",
        "1234567.891",
        "1.2e-05",
        "-3E+02",
        "-0",
        "5e-324",
        "1.7976931348623157e308",
    ];
    let mut text = String::from(
        "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n",
    );
    for (i, w) in texts.chunks(3).enumerate() {
        let o = [w[0], w.get(1).unwrap_or(&"0"), w.get(2).unwrap_or(&"0")];
        text += &format!("JOINT j{i}\n{{\nOFFSET {} {} {}\n", o[0], o[1], o[2]);
    }
    text += "End Site\n{\nOFFSET 99.793892 -0.011408 1e-7\n}\n";
    text += &"}\n".repeat(texts.len().div_ceil(3));
    text += "}\nMOTION\nFrames: 1\nFrame Time: 0.0166667\n0 0 0\n";
    let clip = parse("offsets.bvh", &text);
    let got: Vec<f64> = clip.skeleton.offsets()[1..]
        .iter()
        .flat_map(|o| o.to_array())
        .collect();
    for (i, t) in texts.iter().enumerate() {
        assert_eq!(
            got[i].to_bits(),
            f(t).to_bits(),
            "offset '{t}' read as {}",
            got[i]
        );
    }
    // The f32 path mib used before would not have given these.
    assert_ne!(f64::from(f("99.793892") as f32), f("99.793892"));
    let end = clip.skeleton.end_sites()[4].expect("end site");
    assert_eq!(
        end.to_array().map(f64::to_bits),
        [f("99.793892"), f("-0.011408"), f("1e-7")].map(f64::to_bits)
    );
    let written = assert_round_trip(&clip, "offsets");
    // Shortest round-trip text: what the file said, in Rust's spelling.
    assert!(
        written.contains("OFFSET 99.793892 -0.011408 0.1\n"),
        "{written}"
    );
    assert!(
        written.contains("OFFSET 0.30000000000000004 1234567.891 0.000012\n"),
        "{written}"
    );
    assert!(written.contains("OFFSET -300 -0 0.000"), "{written}");
}

/// Parses `text` as `name` and returns the error message; panics if it loads.
fn error(name: &str, text: &[u8]) -> String {
    match BvhClip::parse(text, Path::new(name)) {
        Ok(_) => panic!("{name} should not load"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn malformed_files_name_the_file_and_line() {
    // Line numbers of PLAIN: 4 is the root OFFSET, 6 `JOINT Spine`, 9 its CHANNELS, 15 the
    // root's `}`, 16 MOTION, 17 Frames, 18 Frame Time, 19–21 the frames (the last line).
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "bad.bvh:20:",
            PLAIN.replace("-0.5 6 7", "-0.5 six 7"),
            "'six' is not a number",
        ),
        (
            "bad.bvh:20:",
            PLAIN.replace("-0.5 6 7", "-0.5 6"),
            "has 8 values",
        ),
        (
            "bad.bvh:19:",
            PLAIN.replace("1 2 3 10", "1 2 NaN 10"),
            "not finite",
        ),
        (
            "bad.bvh:21:",
            PLAIN.replace("2 3 4 0", "2 3 1e999 0"),
            "not finite",
        ),
        (
            "bad.bvh:8:",
            PLAIN.replace("OFFSET 0 10.5 0", "OFFSET 0 1e400 0"),
            "OFFSET value",
        ),
        (
            "bad.bvh:8:",
            PLAIN.replace("OFFSET 0 10.5 0", "OFFSET 0 10,5 0"),
            "OFFSET value",
        ),
        (
            "bad.bvh:4:",
            PLAIN.replace("OFFSET 0 0 0", "OFFSET 0 0"),
            "three numbers",
        ),
        (
            "bad.bvh:9:",
            PLAIN.replace(
                "CHANNELS 3 Zrotation Xrotation Yrotation",
                "CHANNELS 3 Zrotation Xrotation Xrotation",
            ),
            "lists channel Xrotation twice",
        ),
        (
            "bad.bvh:9:",
            PLAIN.replace(
                "CHANNELS 3 Zrotation Xrotation Yrotation",
                "CHANNELS 2 Zrotation Xrotation",
            ),
            "2 rotation channels",
        ),
        (
            "bad.bvh:9:",
            PLAIN.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"),
            "unknown channel 'Wrotation'",
        ),
        (
            "bad.bvh:6:",
            PLAIN.replace("JOINT Spine", "JOINT Hips"),
            "joint name 'Hips' repeats",
        ),
        (
            "bad.bvh:17:",
            PLAIN.replace("Frames: 3", "Frames: three"),
            "expected 'Frames: N'",
        ),
        (
            "bad.bvh:17:",
            PLAIN.replace("Frames: 3", "Frames: 0"),
            "zero frames",
        ),
        (
            "bad.bvh:17:",
            PLAIN.replace("Frames: 3", "Frames: 4"),
            "truncated",
        ),
        (
            "bad.bvh:21:",
            PLAIN.replace("Frames: 3", "Frames: 2"),
            "more frame lines",
        ),
        (
            "bad.bvh:17:",
            PLAIN.replace("Frames: 3", "Frames: 99999999999"),
            "'Frames:' announces 99999999999 frames, the file has 3",
        ),
        (
            "bad.bvh:17:",
            PLAIN.replace("Frames: 3", "Frames: 99999999999999999999999"),
            "expected 'Frames: N'",
        ),
        ("bad.bvh:18:", PLAIN.replace("0.0083", "0"), "not positive"),
        (
            "bad.bvh:18:",
            PLAIN.replace("Frame Time: 0.0083", "Frame Tim: 0.0083"),
            "Frame Time",
        ),
        (
            "bad.bvh:21:",
            PLAIN.replace("MOTION", "MOTON"),
            "missing MOTION",
        ),
        (
            "bad.bvh:14:",
            PLAIN.replacen("}\nMOTION", "MOTION", 1),
            "unclosed",
        ),
        (
            "bad.bvh:1:",
            PLAIN.replace("HIERARCHY", "HIERARCH"),
            "expected HIERARCHY",
        ),
        (
            "bad.bvh:16:",
            PLAIN[..PLAIN.find("Frames").expect("frames")].to_string(),
            "Frames",
        ),
    ];
    for (prefix, text, want) in &cases {
        let msg = error("bad.bvh", text.as_bytes());
        assert!(
            msg.starts_with(prefix),
            "'{msg}' should start with {prefix}"
        );
        assert!(msg.contains(want), "'{msg}' should mention {want}");
    }
    // Bytes that are not UTF-8, on line 3.
    let mut bytes = PLAIN.as_bytes().to_vec();
    let at = PLAIN.find("{\n\tOFFSET").expect("brace");
    bytes[at] = 0xff;
    let msg = error("latin.bvh", &bytes);
    assert!(
        msg.starts_with("latin.bvh:3:") && msg.contains("UTF-8"),
        "{msg}"
    );
}

#[test]
fn a_hostile_frame_count_reserves_nothing() {
    // 2 000 channels and a header that announces 10^12 frames over 50 000 blank lines: the
    // loader reserves for the values the text can hold, not for the header's claim (which
    // would be 16 PB), and reports the truncation.
    let mut text = String::from(
        "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n",
    );
    for i in 0..333 {
        text += &format!(
            "JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n}}\n"
        );
    }
    text += "}\nMOTION\nFrames: 1000000000000\nFrame Time: 0.01\n";
    text += &"\n".repeat(50_000);
    let msg = error("hostile.bvh", text.as_bytes());
    assert!(
        msg.contains("announces 1000000000000 frames, the file has 0"),
        "{msg}"
    );
}

#[test]
fn a_deep_skeleton_writes_without_recursion() {
    // 20 000 nested joints load (no recursion in the reader) and write (none in the writer).
    let n = 20_000;
    let mut text = String::from("HIERARCHY\n");
    for i in 0..n {
        let kw = if i == 0 { "ROOT" } else { "JOINT" };
        text += &format!("{kw} j{i}\n{{\nOFFSET 0 1 0\n");
    }
    text += "CHANNELS 3 Zrotation Xrotation Yrotation\n";
    text += &"}\n".repeat(n);
    text += "MOTION\nFrames: 1\nFrame Time: 0.01\n1 2 3\n";
    let clip = parse("deep.bvh", &text);
    assert_eq!(clip.skeleton.len(), n);
    assert_eq!(clip.skeleton.parents()[n - 1], Some(n - 2));
    let written = assert_round_trip(&clip, "deep");
    assert!(written.len() < 40 * text.len(), "{} bytes", written.len());
}

#[test]
fn a_skeleton_not_in_file_order_is_written_in_file_order() {
    // Built in code with the siblings' subtrees interleaved (parents still before children):
    // the writer writes depth-first, and each frame's values in that same order.
    let names = ["root", "a", "b", "a1", "b1"].map(String::from).to_vec();
    let parents = vec![None, Some(0), Some(0), Some(1), Some(2)];
    let offsets: Vec<DVec3> = (0..5).map(|i| DVec3::new(i as f64, 1.0, 0.0)).collect();
    let rot = vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    let skeleton = mib_core::Skeleton::new(
        names,
        parents,
        offsets,
        vec![rot; 5],
        vec![None, None, None, Some(DVec3::Y), Some(DVec3::Y)],
    )
    .expect("valid");
    let rotations: Vec<DQuat> = (0..5)
        .map(|j| DQuat::from_rotation_z((10.0 * j as f64).to_radians()))
        .collect();
    let translations = skeleton.offsets().to_vec();
    let motion = mib_core::Motion::new(5, 0.04, rotations, translations).expect("motion");
    let text = mib_core::write_bvh_string(&skeleton, &motion, None).expect("writes");
    let clip = parse("written.bvh", &text);
    assert_eq!(
        clip.skeleton.names(),
        ["root", "a", "a1", "b", "b1"].map(String::from)
    );
    // Each joint comes back with its own rotation: b (index 2 in code, 3 in the file) has 20°.
    for (file_j, code_j) in [0, 1, 3, 2, 4].into_iter().enumerate() {
        let (q, want) = (clip.motion.rotation(0, file_j), motion.rotation(0, code_j));
        assert!(
            q.dot(want).abs() > 1.0 - 1e-12,
            "joint {file_j}: {q} vs {want}"
        );
        assert_eq!(clip.skeleton.offsets()[file_j], skeleton.offsets()[code_j]);
    }
}
