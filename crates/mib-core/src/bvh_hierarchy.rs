//! The HIERARCHY section of a BVH file, parsed without panics or unbounded allocation: a
//! token reader over the lines before `MOTION` and an explicit stack (no recursion, so a deeply
//! nested hostile file cannot overflow the call stack). It yields the joints in file order with
//! their parents, offsets, channels and End Sites; [`crate::Skeleton::new`] then validates them.
//!
//! Joint names are the rest of their `ROOT`/`JOINT` line (so `mixamorig:Hips` or names with
//! spaces keep every character). Offsets are read as f64 exactly as written (`1.2e-05` and
//! `-3E+02` included), so a load → save → load round trip gives the same bits. Keywords are
//! matched without regard to ASCII case, braces need no surrounding whitespace, and a joint may
//! end without an End Site, with or without CHANNELS. The rules that need a line to be useful
//! (a repeated joint name, a repeated channel, a rotation count other than 0 or 3) are checked
//! here as each joint is read, so their errors name the line.

use crate::error::{Error, Result};
use crate::skeleton::Channel;
use glam::DVec3;
use std::collections::HashSet;
use std::path::Path;

/// One joint as the file declares it.
pub(crate) struct RawJoint {
    /// The 1-based line of its `ROOT`/`JOINT` keyword.
    pub line: usize,
    pub name: String,
    pub parent: Option<usize>,
    pub offset: DVec3,
    pub channels: Vec<Channel>,
    pub end_site: Option<DVec3>,
}

/// A token with its 1-based line.
struct Tok<'a> {
    text: &'a str,
    line: usize,
}

/// The token stream, with the context its errors need.
struct Tokens<'a> {
    toks: std::iter::Peekable<std::vec::IntoIter<Tok<'a>>>,
    last_line: usize,
    path: &'a Path,
}

impl<'a> Tokens<'a> {
    fn err(&self, line: usize, message: String) -> Error {
        Error::parse(self.path, Some(line), format!("HIERARCHY: {message}"))
    }

    /// The next token; an error naming `what` was expected if the section ends.
    fn next(&mut self, what: &str) -> Result<Tok<'a>> {
        let last = self.last_line;
        match self.toks.next() {
            Some(t) => Ok(t),
            None => Err(self.err(last, format!("the section ends before {what}"))),
        }
    }

    /// Three OFFSET numbers.
    fn offset(&mut self, line: usize) -> Result<DVec3> {
        let mut v = [0f64; 3];
        for x in &mut v {
            let t = match self.toks.next() {
                Some(t) => t,
                None => return Err(self.err(line, "OFFSET needs three numbers".into())),
            };
            *x = match offset_value(t.text) {
                Some(v) => v,
                // A keyword on a later line: the OFFSET line itself is short.
                None if t.line != line => {
                    return Err(self.err(
                        line,
                        format!("OFFSET needs three numbers, found '{}' next", t.text),
                    ));
                }
                None => {
                    return Err(self.err(
                        t.line,
                        format!("OFFSET value '{}' is not a finite number", t.text),
                    ));
                }
            };
        }
        Ok(DVec3::from_array(v))
    }
}

/// What the parser is inside.
enum Frame {
    /// A joint's braces: its index.
    Joint(usize),
    /// An End Site's braces.
    EndSite,
}

fn channel(name: &str) -> Option<Channel> {
    Some(match name.to_ascii_lowercase().as_str() {
        "xposition" => Channel::Xposition,
        "yposition" => Channel::Yposition,
        "zposition" => Channel::Zposition,
        "xrotation" => Channel::Xrotation,
        "yrotation" => Channel::Yrotation,
        "zrotation" => Channel::Zrotation,
        _ => return None,
    })
}

/// The f64 the text denotes, if it is a finite number.
fn offset_value(t: &str) -> Option<f64> {
    t.parse().ok().filter(|v: &f64| v.is_finite())
}

/// Whether token `t` is the keyword `kw`, ignoring ASCII case.
fn is(t: &str, kw: &str) -> bool {
    t.eq_ignore_ascii_case(kw)
}

/// Pushes the whitespace-separated tokens of `text`, with `{` and `}` as tokens of their own
/// even where no whitespace surrounds them (`OFFSET 0 0 0}`).
fn push_tokens<'a>(toks: &mut Vec<Tok<'a>>, text: &'a str, line: usize) {
    for word in text.split_ascii_whitespace() {
        let mut rest = word;
        while let Some(i) = rest.find(['{', '}']) {
            if i > 0 {
                toks.push(Tok {
                    text: &rest[..i],
                    line,
                });
            }
            toks.push(Tok {
                text: &rest[i..i + 1],
                line,
            });
            rest = &rest[i + 1..];
        }
        if !rest.is_empty() {
            toks.push(Tok { text: rest, line });
        }
    }
}

/// Parses `lines` (the file up to, not including, its `MOTION` line).
pub(crate) fn parse(lines: &[&str], path: &Path) -> Result<Vec<RawJoint>> {
    let err = |line: usize, message: String| {
        Error::parse(path, Some(line), format!("HIERARCHY: {message}"))
    };
    // Tokens, except that a ROOT/JOINT name is the rest of its line.
    let mut toks: Vec<Tok<'_>> = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let line_no = i + 1;
        let trimmed = line.trim();
        let keyword = trimmed.split_ascii_whitespace().next().unwrap_or("");
        if is(keyword, "ROOT") || is(keyword, "JOINT") {
            let rest = trimmed[keyword.len()..].trim();
            let (name, brace) = match rest.strip_suffix('{') {
                Some(n) => (n.trim(), true),
                None => (rest, false),
            };
            toks.push(Tok {
                text: keyword,
                line: line_no,
            });
            toks.push(Tok {
                text: name,
                line: line_no,
            });
            if brace {
                toks.push(Tok {
                    text: "{",
                    line: line_no,
                });
            }
            continue;
        }
        push_tokens(&mut toks, trimmed, line_no);
    }
    let last_line = lines.len().max(1);
    let mut it = Tokens {
        toks: toks.into_iter().peekable(),
        last_line,
        path,
    };
    match it.toks.next() {
        Some(t) if is(t.text, "HIERARCHY") => {}
        Some(t) => {
            return Err(err(
                t.line,
                format!("expected HIERARCHY, found '{}'", t.text),
            ));
        }
        None => return Err(err(last_line, "the section is empty".into())),
    }
    let mut joints: Vec<RawJoint> = Vec::new();
    let mut names: HashSet<&str> = HashSet::new();
    let mut stack: Vec<Frame> = Vec::new();
    while let Some(t) = it.toks.next() {
        let root = is(t.text, "ROOT");
        let in_joint = matches!(stack.last(), Some(Frame::Joint(_)));
        if (root && stack.is_empty()) || (is(t.text, "JOINT") && in_joint) {
            if root && !joints.is_empty() {
                return Err(err(
                    t.line,
                    "a second ROOT: mib reads one skeleton per file".into(),
                ));
            }
            let name = it.next("a joint name")?;
            if name.text.is_empty() || name.text == "{" {
                return Err(err(t.line, format!("{} without a name", t.text)));
            }
            if !names.insert(name.text) {
                return Err(err(t.line, format!("joint name '{}' repeats", name.text)));
            }
            let open = it.next("'{'")?;
            if open.text != "{" {
                return Err(err(
                    open.line,
                    format!(
                        "expected '{{' after {} {}, found '{}'",
                        t.text, name.text, open.text
                    ),
                ));
            }
            let parent = match stack.last() {
                Some(Frame::Joint(p)) => Some(*p),
                _ => None,
            };
            let off = match it.toks.next() {
                Some(o) if is(o.text, "OFFSET") => it.offset(o.line)?,
                Some(o) => {
                    return Err(err(
                        o.line,
                        format!("joint '{}': expected OFFSET, found '{}'", name.text, o.text),
                    ));
                }
                None => {
                    return Err(err(
                        last_line,
                        format!("joint '{}' has no OFFSET", name.text),
                    ));
                }
            };
            let mut channels = Vec::new();
            if it.toks.peek().is_some_and(|c| is(c.text, "CHANNELS")) {
                let c = it.next("CHANNELS")?;
                let count_tok = it.next("a channel count")?;
                let count = match count_tok.text.parse::<usize>() {
                    Ok(n) if n <= 6 => n,
                    _ => {
                        return Err(err(
                            c.line,
                            format!(
                                "CHANNELS needs a count (at most 6), found '{}'",
                                count_tok.text
                            ),
                        ));
                    }
                };
                for _ in 0..count {
                    let ch = it.next("a channel name")?;
                    let channel = channel(ch.text).ok_or_else(|| {
                        err(
                            ch.line,
                            format!(
                                "joint '{}': unknown channel '{}' (CHANNELS announces {count})",
                                name.text, ch.text
                            ),
                        )
                    })?;
                    if channels.contains(&channel) {
                        return Err(err(
                            ch.line,
                            format!(
                                "joint '{}' lists channel {} twice",
                                name.text,
                                channel.as_str()
                            ),
                        ));
                    }
                    channels.push(channel);
                }
                let rotations = channels.iter().filter(|c| c.is_rotation()).count();
                if rotations != 0 && rotations != 3 {
                    return Err(err(
                        c.line,
                        format!(
                            "joint '{}' has {rotations} rotation channels; mib supports 0 or 3",
                            name.text
                        ),
                    ));
                }
            }
            joints.push(RawJoint {
                line: t.line,
                name: name.text.to_string(),
                parent,
                offset: off,
                channels,
                end_site: None,
            });
            stack.push(Frame::Joint(joints.len() - 1));
            continue;
        }
        match (t.text, stack.last()) {
            (end, Some(Frame::Joint(j))) if is(end, "End") => {
                let j = *j;
                let site = it.next("Site")?;
                let open = it.next("'{'")?;
                if !is(site.text, "Site") || open.text != "{" {
                    return Err(err(t.line, "expected 'End Site {'".into()));
                }
                let o = it.next("OFFSET")?;
                if !is(o.text, "OFFSET") {
                    return Err(err(
                        o.line,
                        format!("End Site: expected OFFSET, found '{}'", o.text),
                    ));
                }
                let v = it.offset(o.line)?;
                if joints[j].end_site.is_some() {
                    return Err(err(
                        t.line,
                        format!("joint '{}' has two End Sites", joints[j].name),
                    ));
                }
                joints[j].end_site = Some(v);
                stack.push(Frame::EndSite);
            }
            ("}", Some(_)) => {
                stack.pop();
                if stack.is_empty() {
                    // The root closed: only whitespace may follow before MOTION.
                    if let Some(extra) = it.toks.next() {
                        if is(extra.text, "ROOT") {
                            return Err(err(
                                extra.line,
                                "a second ROOT: mib reads one skeleton per file".into(),
                            ));
                        }
                        return Err(err(
                            extra.line,
                            format!("'{}' after the root joint closed", extra.text),
                        ));
                    }
                }
            }
            (other, _) => {
                return Err(err(t.line, format!("unexpected '{other}'")));
            }
        }
    }
    if !stack.is_empty() {
        return Err(err(last_line, "unclosed '{' before MOTION".into()));
    }
    if joints.is_empty() {
        return Err(err(last_line, "no ROOT joint".into()));
    }
    Ok(joints)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joints(text: &str) -> Result<Vec<RawJoint>> {
        let lines: Vec<&str> = text.lines().collect();
        parse(&lines, Path::new("h.bvh"))
    }

    #[test]
    fn reads_names_leaves_and_end_sites() {
        let text = "HIERARCHY\r\nROOT mixamorig7:Hips\r\n{\r\n\tOFFSET 0 1e2 0\r\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\r\n\tJOINT L_Wrist_End {\r\n\t\tOFFSET 1 0 0\r\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\r\n\t}\r\n\tJOINT Head\r\n\t{\r\n\t\tOFFSET 0 2 0\r\n\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 3 0\r\n\t\t}\r\n\t}\r\n}";
        let j = joints(text).expect("parses");
        assert_eq!(j.len(), 3);
        assert_eq!(j[0].name, "mixamorig7:Hips");
        assert_eq!(j[0].offset, DVec3::new(0.0, 100.0, 0.0));
        assert_eq!(j[1].name, "L_Wrist_End");
        assert_eq!(
            (j[1].parent, j[1].end_site, j[1].channels.len()),
            (Some(0), None, 3)
        );
        assert_eq!(
            (j[2].parent, j[2].end_site),
            (Some(0), Some(DVec3::new(0.0, 3.0, 0.0)))
        );
    }

    #[test]
    fn malformed_hierarchies_are_errors_with_a_line() {
        for (text, want) in [
            ("ROOT a\n{\nOFFSET 0 0 0\n}", "expected HIERARCHY"),
            ("HIERARCHY\nROOT a\n{\nOFFSET 0 0\n}", "three numbers"),
            (
                "HIERARCHY\nROOT a\n{\nOFFSET 0 x 0\n}",
                "not a finite number",
            ),
            (
                "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 7 X\n}",
                "at most 6",
            ),
            (
                "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Wrotation\n}",
                "unknown channel",
            ),
            ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\n", "unclosed"),
            (
                "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\n}\nROOT b\n{\nOFFSET 0 0 0\n}",
                "second ROOT",
            ),
            (
                "HIERARCHY\nJOINT a\n{\nOFFSET 0 0 0\n}",
                "unexpected 'JOINT'",
            ),
            ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\n}\n}", "after the root"),
            ("HIERARCHY\nROOT\n{\nOFFSET 0 0 0\n}", "without a name"),
            ("HIERARCHY\n", "no ROOT"),
        ] {
            let e = joints(text)
                .err()
                .unwrap_or_else(|| panic!("accepted: {want}"));
            let msg = e.to_string();
            assert!(msg.starts_with("h.bvh:"), "{msg}");
            assert!(msg.contains(want), "{msg} should mention {want}");
        }
        // Deep nesting is an error or a skeleton, never a stack overflow.
        let mut deep = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n");
        for i in 0..100_000 {
            deep.push_str(&format!("JOINT j{i}\n{{\nOFFSET 0 0 0\n"));
        }
        assert!(joints(&deep).is_err());
    }
}
