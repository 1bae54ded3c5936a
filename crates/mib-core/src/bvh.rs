//! BVH reading and writing.
//!
//! The file is split into lines once (`\n`, `\r\n` or a lone `\r`; a UTF-8 byte-order mark
//! at the start is skipped), as slices of the text. The HIERARCHY section is parsed by
//! `bvh_hierarchy.rs` (mib's own reader: no panic, no recursion, names and offsets kept
//! verbatim); the MOTION section is parsed here in f64, line by line, so that errors name the
//! line and saved files reproduce the loaded channel values. Memory is proportional to the file:
//! the values, one line slice per line, and no reservation larger than the text can fill.
//!
//! Writing produces the hierarchy and channel layout of the skeleton (offsets in Rust's shortest
//! round-trip form, so they read back as the same f64), any number of frames, and — given the
//! channel values the clip was loaded with — writes unchanged values verbatim and chooses Euler
//! branches nearest to them (or to the previous frame) for changed rotations.

use crate::error::{Error, Result};
use crate::motion::Motion;
use crate::rotation::{quat_from_euler_deg, quat_to_euler_deg, remove_quat_discontinuities};
use crate::skeleton::Skeleton;
use glam::{DQuat, DVec3};
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Channel values of every frame, frame-major, in the order of the CHANNELS lines.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelData {
    channels: usize,
    values: Vec<f64>,
}

impl ChannelData {
    /// Channels per frame.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.values.len().checked_div(self.channels).unwrap_or(0)
    }

    /// The values of one frame.
    pub fn frame(&self, f: usize) -> &[f64] {
        &self.values[f * self.channels..(f + 1) * self.channels]
    }

    /// All values, frame-major.
    pub fn values(&self) -> &[f64] {
        &self.values
    }
}

/// A clip loaded from a BVH file.
#[derive(Debug, Clone)]
pub struct BvhClip {
    /// Hierarchy and channel layout.
    pub skeleton: Skeleton,
    /// Local poses per frame (quaternion signs made continuous over time).
    pub motion: Motion,
    /// The channel values exactly as read.
    pub source: ChannelData,
}

impl BvhClip {
    /// Loads a BVH file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|error| Error::Io {
            path: path.into(),
            error,
        })?;
        Self::parse(&bytes, path)
    }

    /// Parses BVH text; `path` is used in error messages only.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Self> {
        parse_bvh(bytes, path)
    }

    /// Writes the clip's skeleton with `motion`, using this clip's channel values as reference
    /// (see [`write_bvh_string`]).
    pub fn to_bvh_string(&self, motion: &Motion) -> Result<String> {
        write_bvh_string(&self.skeleton, motion, Some(&self.source))
    }
}

fn first_token(line: &str) -> &str {
    line.split(|c: char| c.is_ascii_whitespace() || c == ':')
        .find(|t| !t.is_empty())
        .unwrap_or("")
}

/// The lines of `text` without their ends: a line ends at `\n`, `\r\n` or a lone `\r`.
fn split_lines(text: &str) -> Vec<&str> {
    let bytes = text.as_bytes();
    let mut lines = Vec::new();
    let (mut start, mut i) = (0, 0);
    while i < bytes.len() {
        match bytes[i] {
            b'\n' => {
                lines.push(&text[start..i]);
                start = i + 1;
            }
            b'\r' => {
                lines.push(&text[start..i]);
                if bytes.get(i + 1) == Some(&b'\n') {
                    i += 1;
                }
                start = i + 1;
            }
            _ => {}
        }
        i += 1;
    }
    if start < bytes.len() {
        lines.push(&text[start..]);
    }
    lines
}

/// `s` after the word `w` (ASCII case ignored), if `s` starts with it.
fn strip_word<'a>(s: &'a str, w: &str) -> Option<&'a str> {
    let head = s.get(..w.len())?;
    head.eq_ignore_ascii_case(w).then(|| &s[w.len()..])
}

/// The value of a `Frames: N` / `Frame Time: T` line: after the keyword words (any whitespace
/// between them, ASCII case ignored), an optional `:` and any whitespace.
fn header_value<'a>(line: &'a str, words: &[&str]) -> Option<&'a str> {
    let mut rest = line.trim();
    for w in words {
        rest = strip_word(rest.trim_start(), w)?;
    }
    let rest = rest.trim_start();
    let rest = rest.strip_prefix(':').unwrap_or(rest).trim();
    (!rest.is_empty()).then_some(rest)
}

fn parse_bvh(bytes: &[u8], path: &Path) -> Result<BvhClip> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = 1 + bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        Error::parse(path, Some(line), format!("not UTF-8 text ({e})"))
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let lines = split_lines(text);
    let motion_line = lines
        .iter()
        .position(|l| first_token(l).eq_ignore_ascii_case("MOTION"))
        .ok_or_else(|| Error::parse(path, Some(lines.len().max(1)), "missing MOTION section"))?;

    let joints = crate::bvh_hierarchy::parse(&lines[..motion_line], path)?;
    let first_line = joints.first().map(|j| j.line);
    let (mut names, mut parents, mut offsets, mut channels, mut end_sites) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for j in joints {
        names.push(j.name);
        parents.push(j.parent);
        offsets.push(j.offset);
        channels.push(j.channels);
        end_sites.push(j.end_site);
    }
    if names.is_empty() {
        return Err(Error::parse(path, None, "HIERARCHY has no joints"));
    }
    let skeleton =
        Skeleton::new(names, parents, offsets, channels, end_sites).map_err(|e| match e {
            // bvh_hierarchy checks, with their lines, every rule of `Skeleton::new` that a file
            // can break; should one be missed, the error names the root's line.
            Error::InvalidArgument(m) | Error::Mismatch(m) => {
                Error::parse(path, first_line, format!("HIERARCHY: {m}"))
            }
            other => other,
        })?;
    let (source, frame_time) = parse_motion(
        &lines,
        motion_line,
        skeleton.channel_count(),
        text.len(),
        path,
    )?;
    let motion = motion_from_channels(&skeleton, &source, frame_time)?;
    Ok(BvhClip {
        skeleton,
        motion,
        source,
    })
}

struct MotionHeader {
    frames: usize,
    frame_time: f64,
}

/// Parses the MOTION section (`lines[motion_line]` is its keyword); `text_len` bounds what the
/// values can need, whatever the header announces.
fn parse_motion(
    lines: &[&str],
    motion_line: usize,
    channels: usize,
    text_len: usize,
    path: &Path,
) -> Result<(ChannelData, f64)> {
    let mut it = lines
        .iter()
        .enumerate()
        .skip(motion_line + 1)
        .filter(|(_, l)| !l.trim().is_empty());
    let (n_line, frames_line) = it.next().ok_or_else(|| {
        Error::parse(
            path,
            Some(lines.len()),
            "missing 'Frames:' line after MOTION",
        )
    })?;
    let frames: usize = header_value(frames_line, &["Frames"])
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| Error::parse(path, Some(n_line + 1), "expected 'Frames: N'"))?;
    let (t_line, time_line) = it
        .next()
        .ok_or_else(|| Error::parse(path, Some(lines.len()), "missing 'Frame Time:' line"))?;
    let frame_time: f64 = header_value(time_line, &["Frame", "Time"])
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| Error::parse(path, Some(t_line + 1), "expected 'Frame Time: SECONDS'"))?;
    if !(frame_time.is_finite() && frame_time > 0.0) {
        return Err(Error::parse(
            path,
            Some(t_line + 1),
            format!("frame time {frame_time} is not positive"),
        ));
    }
    let header = MotionHeader { frames, frame_time };
    if header.frames == 0 {
        return Err(Error::parse(
            path,
            Some(n_line + 1),
            "the clip has zero frames",
        ));
    }
    // Reserve for the values the file can actually hold (each takes at least a digit and a
    // separator), not for what a hostile header claims.
    let capacity = header.frames.saturating_mul(channels).min(text_len / 2 + 1);
    let mut values = Vec::with_capacity(capacity);
    let mut read = 0usize;
    for (i, line) in it {
        let line_no = i + 1;
        if read == header.frames {
            return Err(Error::parse(
                path,
                Some(line_no),
                format!(
                    "more frame lines than the {} announced by 'Frames:'",
                    header.frames
                ),
            ));
        }
        let before = values.len();
        for tok in line.split_ascii_whitespace() {
            let v: f64 = tok.parse().map_err(|_| {
                Error::parse(path, Some(line_no), format!("'{tok}' is not a number"))
            })?;
            if !v.is_finite() {
                return Err(Error::parse(
                    path,
                    Some(line_no),
                    format!("value '{tok}' is not finite"),
                ));
            }
            values.push(v);
        }
        let got = values.len() - before;
        if got != channels {
            return Err(Error::parse(
                path,
                Some(line_no),
                format!(
                    "frame {read} has {got} values, the hierarchy declares {channels} channels"
                ),
            ));
        }
        read += 1;
    }
    if read != header.frames {
        return Err(Error::parse(
            path,
            Some(n_line + 1),
            format!(
                "truncated: 'Frames:' announces {} frames, the file has {read}",
                header.frames
            ),
        ));
    }
    Ok((ChannelData { channels, values }, header.frame_time))
}

/// Decodes one joint's channel values into a local pose.
fn joint_pose(skeleton: &Skeleton, j: usize, vals: &[f64]) -> (DQuat, DVec3) {
    let mut t = skeleton.offsets()[j];
    let mut angles = [0.0; 3];
    let mut r = 0;
    for (c, v) in skeleton.channels()[j].iter().zip(vals) {
        if c.is_rotation() {
            angles[r] = *v;
            r += 1;
        } else {
            t[c.axis().index()] = *v;
        }
    }
    let q = match skeleton.rotation_orders()[j] {
        Some(order) => quat_from_euler_deg(order, angles),
        None => DQuat::IDENTITY,
    };
    (q, t)
}

fn motion_from_channels(
    skeleton: &Skeleton,
    data: &ChannelData,
    frame_time: f64,
) -> Result<Motion> {
    let joints = skeleton.len();
    let frames = data.frames();
    let mut rotations = Vec::with_capacity(frames * joints);
    let mut translations = Vec::with_capacity(frames * joints);
    for f in 0..frames {
        let vals = data.frame(f);
        let mut k = 0;
        for j in 0..joints {
            let n = skeleton.channels()[j].len();
            let (q, t) = joint_pose(skeleton, j, &vals[k..k + n]);
            rotations.push(q);
            translations.push(t);
            k += n;
        }
    }
    remove_quat_discontinuities(&mut rotations, joints);
    Motion::new(joints, frame_time, rotations, translations)
}

/// Writes a channel value: verbatim values in Rust's shortest round-trip form (so they read
/// back as the same f64, `-0` included), computed ones with 6 decimals (`-0.000000` as `0.000000`).
fn fmt_num(out: &mut String, v: f64, verbatim: bool) {
    if verbatim {
        let _ = write!(out, "{v}");
    } else {
        let v = if v == 0.0 { 0.0 } else { v };
        let _ = write!(out, "{v:.6}");
    }
}

/// Indentation stops growing past this depth, so a hostile chain of joints cannot make the
/// written text quadratic in its length.
const MAX_INDENT: usize = 32;

/// Writes the HIERARCHY section: joints in depth-first order (parents before children, as
/// [`Skeleton`] keeps them), with an explicit stack so that no skeleton can overflow the call
/// stack. Offsets are written in Rust's shortest round-trip form. Returns the joints in the
/// order written: the order a reader numbers them, and so the order of each frame's values.
fn write_hierarchy(out: &mut String, s: &Skeleton) -> Vec<usize> {
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); s.len()];
    for (c, p) in s.parents().iter().enumerate() {
        if let Some(p) = p {
            children[*p].push(c);
        }
    }
    /// A joint to open, or one whose children are written and which is to close.
    enum Step {
        Open(usize, usize),
        Close(usize, usize),
    }
    out.push_str("HIERARCHY\n");
    let mut order = Vec::with_capacity(s.len());
    let mut stack = vec![Step::Open(0, 0)];
    while let Some(step) = stack.pop() {
        match step {
            Step::Open(j, depth) => {
                order.push(j);
                let ind = "\t".repeat(depth.min(MAX_INDENT));
                let kw = if j == 0 { "ROOT" } else { "JOINT" };
                let _ = writeln!(out, "{ind}{kw} {}", s.names()[j]);
                let _ = writeln!(out, "{ind}{{");
                let o = s.offsets()[j];
                let _ = writeln!(out, "{ind}\tOFFSET {} {} {}", o.x, o.y, o.z);
                let ch = &s.channels()[j];
                if !ch.is_empty() {
                    let _ = write!(out, "{ind}\tCHANNELS {}", ch.len());
                    for c in ch {
                        out.push(' ');
                        out.push_str(c.as_str());
                    }
                    out.push('\n');
                }
                stack.push(Step::Close(j, depth));
                stack.extend(children[j].iter().rev().map(|&c| Step::Open(c, depth + 1)));
            }
            Step::Close(j, depth) => {
                let ind = "\t".repeat(depth.min(MAX_INDENT));
                if let Some(e) = s.end_sites()[j] {
                    let _ = writeln!(out, "{ind}\tEnd Site");
                    let _ = writeln!(out, "{ind}\t{{");
                    let _ = writeln!(out, "{ind}\t\tOFFSET {} {} {}", e.x, e.y, e.z);
                    let _ = writeln!(out, "{ind}\t}}");
                }
                let _ = writeln!(out, "{ind}}}");
            }
        }
    }
    order
}

/// Writes `motion` on `skeleton` as BVH text.
///
/// `reference` (the channel values a clip was loaded with, same frame count) makes the output
/// reproduce the input: a joint's values at a frame are written verbatim when they decode to the
/// same pose as `motion` has there; otherwise rotations are written on the Euler branch nearest to
/// the reference (or, without one, to the previous frame), translations with 6 decimals.
/// Offsets are written in Rust's shortest round-trip form, so they read back as the same f64.
/// Joints are written depth-first (children in index order), each frame's values in that order:
/// for a skeleton read from a file that is its own order.
pub fn write_bvh_string(
    skeleton: &Skeleton,
    motion: &Motion,
    reference: Option<&ChannelData>,
) -> Result<String> {
    if motion.joints() != skeleton.len() {
        return Err(Error::Mismatch(format!(
            "motion has {} joints, skeleton {}",
            motion.joints(),
            skeleton.len()
        )));
    }
    if !motion.is_finite() {
        return Err(Error::InvalidArgument(
            "motion contains non-finite values".into(),
        ));
    }
    let reference = reference
        .filter(|r| r.frames() == motion.frames() && r.channels() == skeleton.channel_count());
    let mut out = String::with_capacity(1024 + motion.frames() * skeleton.channel_count() * 12);
    let order = write_hierarchy(&mut out, skeleton);
    // Where each joint's values start in a frame of `reference` (skeleton order).
    let starts: Vec<usize> = skeleton
        .channels()
        .iter()
        .scan(0, |k, ch| {
            let start = *k;
            *k += ch.len();
            Some(start)
        })
        .collect();
    let _ = writeln!(
        out,
        "MOTION\nFrames: {}\nFrame Time: {}",
        motion.frames(),
        motion.frame_time()
    );
    let mut prev_angles: Vec<Option<[f64; 3]>> = vec![None; skeleton.len()];
    for f in 0..motion.frames() {
        let mut first = true;
        // Values in the order the hierarchy was written, which a reader gives back as joint order.
        for &j in &order {
            let ch = &skeleton.channels()[j];
            let (k, n) = (starts[j], ch.len());
            let refv = reference.map(|r| &r.frame(f)[k..k + n]);
            let (q, t) = (motion.rotation(f, j), motion.translation(f, j));
            let (ref_q, ref_t) = match refv {
                Some(v) => {
                    let (rq, rt) = joint_pose(skeleton, j, v);
                    (Some(rq), Some(rt))
                }
                None => (None, None),
            };
            let rot_same = ref_q.is_some_and(|rq| rq == q || rq == -q);
            let ref_angles = refv.map(|v| {
                let mut a = [0.0; 3];
                let mut r = 0;
                for (c, x) in ch.iter().zip(v) {
                    if c.is_rotation() {
                        a[r] = *x;
                        r += 1;
                    }
                }
                a
            });
            let angles = match skeleton.rotation_orders()[j] {
                Some(_) if rot_same => ref_angles.unwrap_or([0.0; 3]),
                Some(order) => quat_to_euler_deg(order, q, prev_angles[j].or(ref_angles)),
                None => [0.0; 3],
            };
            prev_angles[j] = Some(angles);
            let mut r = 0;
            for (i, c) in ch.iter().enumerate() {
                if !first {
                    out.push(' ');
                }
                first = false;
                if c.is_rotation() {
                    fmt_num(&mut out, angles[r], rot_same);
                    r += 1;
                } else {
                    let a = c.axis().index();
                    match (refv, ref_t) {
                        (Some(v), Some(rt))
                            if (rt[a] - t[a]).abs() <= 1e-12 * (1.0 + t[a].abs()) =>
                        {
                            fmt_num(&mut out, v[i], true)
                        }
                        _ => fmt_num(&mut out, t[a], false),
                    }
                }
            }
        }
        out.push('\n');
    }
    Ok(out)
}

/// Writes `motion` on `skeleton` to `path` atomically (a temporary file in the same directory,
/// then a rename), so a failure never leaves a half-written file. See [`write_bvh_string`].
pub fn save_bvh(
    path: &Path,
    skeleton: &Skeleton,
    motion: &Motion,
    reference: Option<&ChannelData>,
) -> Result<()> {
    let text = write_bvh_string(skeleton, motion, reference)?;
    write_atomic(path, text.as_bytes())
}

/// Writes bytes to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |error| Error::Io {
        path: path.to_path_buf(),
        error,
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp: PathBuf = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIMPLE: &str = "HIERARCHY\r\nROOT Hips\r\n{\r\n\tOFFSET 0 0 0\r\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\r\n\tJOINT Leg\r\n\t{\r\n\t\tOFFSET 0 -10 0\r\n\t\tCHANNELS 3 Zrotation Yrotation Xrotation\r\n\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 -5 0\r\n\t\t}\r\n\t}\r\n}\r\nMOTION\r\nFrames:\t2\r\nFrame Time:\t0.0333333\r\n1 2 3 10 20 30 5 6 7\r\n1.5 2.5 3.5 -170 95 30 5 6 7\r\n";

    fn parse(s: &str) -> Result<BvhClip> {
        BvhClip::parse(s.as_bytes(), Path::new("t.bvh"))
    }

    #[test]
    fn parses_crlf_tabs() {
        let c = parse(SIMPLE).expect("valid");
        assert_eq!(c.skeleton.names(), &["Hips".to_string(), "Leg".to_string()]);
        assert_eq!(c.motion.frames(), 2);
        assert_eq!(c.motion.translation(1, 0), DVec3::new(1.5, 2.5, 3.5));
        assert_eq!(c.motion.translation(0, 1), DVec3::new(0.0, -10.0, 0.0));
        assert_eq!(c.skeleton.end_sites()[1], Some(DVec3::new(0.0, -5.0, 0.0)));
    }

    #[test]
    fn round_trip_reproduces_values() {
        let c = parse(SIMPLE).expect("valid");
        let text = c.to_bvh_string(&c.motion).expect("writes");
        let c2 = parse(&text).expect("re-reads");
        for (a, b) in c.source.values().iter().zip(c2.source.values()) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        // Without a reference the rotations are equivalent even if the angles differ.
        let text = write_bvh_string(&c.skeleton, &c.motion, None).expect("writes");
        let c3 = parse(&text).expect("re-reads");
        for (a, b) in c.motion.rotations().iter().zip(c3.motion.rotations()) {
            assert!(a.dot(*b).abs() > 1.0 - 1e-10);
        }
    }

    #[test]
    fn malformed_inputs_are_errors() {
        let cases: Vec<(String, &str)> = vec![
            (SIMPLE.replace("MOTION", "MOTON"), "missing MOTION"),
            (
                SIMPLE.replace("5 6 7\r\n1.5", "5 6 x\r\n1.5"),
                "not a number",
            ),
            (SIMPLE.replace("1.5 2.5 3.5", "1.5 2.5 NaN"), "not finite"),
            (SIMPLE.replace("1.5 2.5 3.5", "1.5 2.5 inf"), "not finite"),
            (
                SIMPLE.replace(" 5 6 7\r\n1.5", " 5 6\r\n1.5"),
                "has 8 values",
            ),
            (SIMPLE.replace("Frames:\t2", "Frames:\t3"), "truncated"),
            (SIMPLE.replace("Frames:\t2", "Frames:\t0"), "zero frames"),
            (
                SIMPLE.replace("Frames:\t2", "Frames:\t1"),
                "more frame lines",
            ),
            (SIMPLE[..SIMPLE.len() / 3].to_string(), "MOTION"),
            (SIMPLE.replace("JOINT Leg", "JOINT"), ""),
            (
                SIMPLE.replace("OFFSET 0 -10 0", "OFFSET 0 q 0"),
                "HIERARCHY",
            ),
            (
                SIMPLE.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"),
                "HIERARCHY",
            ),
            (String::new(), "MOTION"),
        ];
        for (text, want) in cases {
            match parse(&text) {
                Ok(_) => panic!("accepted: {want}"),
                Err(e) => {
                    let msg = e.to_string();
                    assert!(msg.starts_with("t.bvh"), "{msg}");
                    assert!(msg.contains(want), "{msg} should mention {want}");
                }
            }
        }
    }
}
