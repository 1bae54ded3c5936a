//! A long clip: 100 000 frames of a small skeleton, generated in memory, load in one pass
//! (memory proportional to the file, no quadratic work) with every value exact.

mod common;

use std::fmt::Write;

/// The value of channel `c` at frame `f`: distinct per frame and channel, exact in decimal.
fn v(f: usize, c: usize) -> f64 {
    (f as f64) * 0.5 + (c as f64) * 0.125 - 1000.0
}

#[test]
fn a_100k_frame_clip_loads_exactly() {
    let frames = 100_000;
    let mut text = String::from(
        "HIERARCHY\r\nROOT Hips\r\n{\r\n\tOFFSET 0 0 0\r\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\r\n\tJOINT Leg\r\n\t{\r\n\t\tOFFSET 0 -10 0\r\n\t\tCHANNELS 3 Zrotation Yrotation Xrotation\r\n\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 -5 0\r\n\t\t}\r\n\t}\r\n}\r\n",
    );
    let _ = write!(
        text,
        "MOTION\r\nFrames:\t{frames}\r\nFrame Time:\t0.0083\r\n"
    );
    for f in 0..frames {
        for c in 0..9 {
            let _ = write!(text, "{}{}", if c == 0 { "" } else { " " }, v(f, c));
        }
        text.push_str("\r\n");
    }
    let clip = common::parse("long.bvh", &text);
    assert_eq!(clip.motion.frames(), frames);
    assert_eq!(clip.source.frames(), frames);
    assert_eq!(clip.source.values().len(), frames * 9);
    assert_eq!(clip.motion.frame_time(), 0.0083);
    for f in [0, 1, 49_999, 50_000, frames - 1] {
        for c in 0..9 {
            assert_eq!(clip.source.frame(f)[c], v(f, c), "frame {f}, channel {c}");
        }
        assert_eq!(
            clip.motion.translation(f, 0).to_array(),
            [v(f, 0), v(f, 1), v(f, 2)]
        );
    }
    // The last frame line is the last line of the file.
    let text = text.replace("Frames:\t100000", "Frames:\t100001");
    let e = mib_core::BvhClip::parse(text.as_bytes(), "long.bvh".as_ref())
        .expect_err("one frame short");
    assert!(e.to_string().starts_with("long.bvh:17:"), "{e}");
}
