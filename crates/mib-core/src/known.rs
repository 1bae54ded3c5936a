//! Which frames of a clip are kept and which are generated: [`KnownFrames`], the one mask that
//! travels from the command line (or an engine) to the sampler, and [`FrameRange`], the one way
//! a person writes and reads a run of frames.
//!
//! # The frame-range convention
//! Everything a person types or reads names a run of frames by its **first and last frame, both
//! included**, 0-based: `40..54` on a command line or in a message is the 15 frames 40 to 54, and
//! JSON files spell it out as `{"first": 40, "last": 54}` (`docs/FORMATS.md` "Frame ranges").
//! Rust code inside the workspace keeps Rust's own half-open `Range<usize>` (`40..55`), which
//! never reaches a person: [`FrameRange::frames`] and [`FrameRange::from_range`] convert.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use std::str::FromStr;

/// A run of frames as a person writes it: `first..last`, both included (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(deny_unknown_fields, try_from = "RawFrameRange")]
pub struct FrameRange {
    /// The first frame of the run.
    pub first: usize,
    /// The last frame of the run (included).
    pub last: usize,
}

/// A [`FrameRange`] as JSON has it, checked on the way in.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFrameRange {
    first: usize,
    last: usize,
}

impl TryFrom<RawFrameRange> for FrameRange {
    type Error = Error;

    fn try_from(r: RawFrameRange) -> Result<Self> {
        Self::new(r.first, r.last)
    }
}

impl FrameRange {
    /// The frames `first..=last`; an error if `last < first`.
    pub fn new(first: usize, last: usize) -> Result<Self> {
        if last < first {
            return Err(Error::InvalidArgument(format!(
                "frame range {first}..{last}: the last frame comes before the first"
            )));
        }
        Ok(Self { first, last })
    }

    /// The same frames as a half-open Rust range (`40..54` → `40..55`).
    pub fn frames(self) -> Range<usize> {
        self.first..self.last + 1
    }

    /// The frames of a non-empty half-open Rust range (`40..55` → `40..54`).
    pub fn from_range(r: Range<usize>) -> Option<Self> {
        (r.start < r.end).then(|| Self {
            first: r.start,
            last: r.end - 1,
        })
    }

    /// Number of frames (at least 1).
    pub fn len(self) -> usize {
        self.last - self.first + 1
    }

    /// Always false: a range holds at least its first frame.
    pub fn is_empty(self) -> bool {
        false
    }
}

impl fmt::Display for FrameRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}..{}", self.first, self.last)
    }
}

impl FromStr for FrameRange {
    type Err = Error;

    /// `A..B` (both included; `A..=B` is accepted too) or a single frame `A`.
    fn from_str(s: &str) -> Result<Self> {
        let num = |t: &str| -> Result<usize> {
            t.trim().parse().map_err(|_| {
                Error::InvalidArgument(format!("'{s}': '{}' is not a frame number", t.trim()))
            })
        };
        match s.split_once("..") {
            Some((a, b)) => {
                let b = b.strip_prefix('=').unwrap_or(b);
                Self::new(num(a)?, num(b)?).map_err(|_| {
                    Error::InvalidArgument(format!("'{s}': the end comes before the start"))
                })
            }
            None if s.contains(':') => Err(Error::InvalidArgument(format!(
                "'{s}' is not a frame range; write FIRST..LAST with both ends included, for example 40..54"
            ))),
            None => {
                let f = num(s)?;
                Ok(Self { first: f, last: f })
            }
        }
    }
}

/// Which frames of a motion are known (kept as they are) and which are to be generated.
///
/// Every constructor that takes frame numbers checks them against the clip (inside it, no
/// overlap); the rules of a particular model (longest gap, kept first and last frame) are the
/// model's to check (`mib_model::Inbetweener::check`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KnownFrames {
    known: Vec<bool>,
}

impl KnownFrames {
    /// All `frames` frames known.
    pub fn all(frames: usize) -> Self {
        KnownFrames {
            known: vec![true; frames],
        }
    }

    /// From a per-frame flag (`true` = known).
    pub fn from_mask(known: Vec<bool>) -> Self {
        KnownFrames { known }
    }

    /// All frames known except the given half-open ranges. Ranges must lie inside `0..frames`
    /// and must not overlap.
    pub fn from_gaps(frames: usize, gaps: &[Range<usize>]) -> Result<Self> {
        let mut ranges = Vec::with_capacity(gaps.len());
        for g in gaps {
            ranges.push(FrameRange::from_range(g.clone()).ok_or_else(|| {
                Error::InvalidArgument(format!("gap {}..{} (half-open) is empty", g.start, g.end))
            })?);
        }
        Self::from_ranges(frames, &ranges)
    }

    /// All frames known except the given runs. Runs must lie inside the clip and must not
    /// overlap; errors name the runs as a person wrote them.
    pub fn from_ranges(frames: usize, gaps: &[FrameRange]) -> Result<Self> {
        let mut known = vec![true; frames];
        let mut sorted = gaps.to_vec();
        sorted.sort();
        for g in &sorted {
            // The fields are public: a range built by hand may run backwards.
            FrameRange::new(g.first, g.last)?;
            if g.last >= frames {
                return Err(Error::InvalidArgument(format!(
                    "gap {g} is outside the clip's {frames} frames ({})",
                    Self::all_frames(frames)
                )));
            }
        }
        for w in sorted.windows(2) {
            if w[1].first <= w[0].last {
                return Err(Error::InvalidArgument(format!(
                    "gaps {} and {} overlap",
                    w[0], w[1]
                )));
            }
        }
        for g in &sorted {
            known[g.frames()].fill(false);
        }
        Ok(KnownFrames { known })
    }

    /// Only the listed frames known; every other frame generated.
    pub fn from_keyframes(frames: usize, keys: &[usize]) -> Result<Self> {
        let mut known = vec![false; frames];
        for &k in keys {
            if k >= frames {
                return Err(Error::InvalidArgument(format!(
                    "keyframe {k} is outside the clip's {frames} frames ({})",
                    Self::all_frames(frames)
                )));
            }
            known[k] = true;
        }
        Ok(KnownFrames { known })
    }

    /// Parses gaps as a person types them (`40..54`, both ends included; a single frame `40`),
    /// for a clip of `frames` frames.
    pub fn parse_gaps<S: AsRef<str>>(frames: usize, gaps: &[S]) -> Result<Self> {
        let ranges = gaps
            .iter()
            .map(|g| g.as_ref().trim().parse())
            .collect::<Result<Vec<FrameRange>>>()?;
        Self::from_ranges(frames, &ranges)
    }

    /// Parses a keyframe list as a person types it: comma-separated frames and `A..B` runs
    /// (both ends included), e.g. `0,20,40..45,60`.
    pub fn parse_keyframes(frames: usize, list: &str) -> Result<Self> {
        let mut keys = Vec::new();
        for item in list.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            keys.extend(item.parse::<FrameRange>()?.frames());
        }
        if keys.is_empty() {
            return Err(Error::InvalidArgument("the keyframe list is empty".into()));
        }
        Self::from_keyframes(frames, &keys)
    }

    /// `0..N-1` for messages ("the clip's 115 frames (0..114)").
    fn all_frames(frames: usize) -> String {
        FrameRange::from_range(0..frames).map_or_else(|| "none".into(), |r| r.to_string())
    }

    /// The mask of `known` frames repeated end to end (one window after another).
    pub fn concat<'a>(parts: impl IntoIterator<Item = &'a KnownFrames>) -> Self {
        KnownFrames {
            known: parts
                .into_iter()
                .flat_map(|k| k.known.iter().copied())
                .collect(),
        }
    }

    /// Number of frames covered by the mask.
    pub fn len(&self) -> usize {
        self.known.len()
    }

    /// Whether the mask covers no frames.
    pub fn is_empty(&self) -> bool {
        self.known.is_empty()
    }

    /// Whether frame `f` is known (false outside the mask).
    pub fn is_known(&self, f: usize) -> bool {
        self.known.get(f).copied().unwrap_or(false)
    }

    /// Marks the frames of `range` known (clamped to the mask).
    pub fn set_known(&mut self, range: Range<usize>) {
        let end = range.end.min(self.known.len());
        if range.start < end {
            self.known[range.start..end].fill(true);
        }
    }

    /// The per-frame flags.
    pub fn as_slice(&self) -> &[bool] {
        &self.known
    }

    /// Number of generated frames.
    pub fn generated_count(&self) -> usize {
        self.known.iter().filter(|k| !**k).count()
    }

    /// The generated frames, in order.
    pub fn generated(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.known.len()).filter(|&f| !self.known[f])
    }

    /// Maximal runs of generated frames, as half-open ranges, in order.
    pub fn gaps(&self) -> Vec<Range<usize>> {
        let mut out = Vec::new();
        let mut f = 0;
        while f < self.known.len() {
            if self.known[f] {
                f += 1;
                continue;
            }
            let start = f;
            while f < self.known.len() && !self.known[f] {
                f += 1;
            }
            out.push(start..f);
        }
        out
    }

    /// Maximal runs of generated frames as a person reads them (first and last included).
    pub fn ranges(&self) -> Vec<FrameRange> {
        self.gaps()
            .into_iter()
            .filter_map(FrameRange::from_range)
            .collect()
    }

    /// The mask restricted to `range` (clamped to the mask).
    pub fn slice(&self, range: Range<usize>) -> KnownFrames {
        let end = range.end.min(self.known.len());
        let start = range.start.min(end);
        KnownFrames {
            known: self.known[start..end].to_vec(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_round_trip() {
        let k = KnownFrames::from_gaps(10, &[1..3, 6..9]).expect("valid");
        assert_eq!(k.gaps(), vec![1..3, 6..9]);
        assert_eq!(k.generated_count(), 5);
        assert!(KnownFrames::from_gaps(10, &[1..3, 2..4]).is_err());
        assert!(KnownFrames::from_gaps(10, &[8..11]).is_err());
        let k = KnownFrames::from_keyframes(5, &[0, 4]).expect("valid");
        assert_eq!(k.gaps(), vec![1..4]);
    }

    #[test]
    fn ranges_are_inclusive_as_typed_and_printed() {
        let r: FrameRange = "40..54".parse().expect("a range");
        assert_eq!((r.first, r.last, r.len()), (40, 54, 15));
        assert_eq!(r.frames(), 40..55);
        assert_eq!(r.to_string(), "40..54");
        assert_eq!("40..=54".parse::<FrameRange>().expect("a range"), r);
        assert_eq!("7".parse::<FrameRange>().expect("one frame").frames(), 7..8);
        assert_eq!(FrameRange::from_range(40..55), Some(r));
        assert_eq!(FrameRange::from_range(4..4), None);
        assert!(serde_json::from_str::<FrameRange>(r#"{"first": 5, "last": 4}"#).is_err());
        assert!(KnownFrames::from_ranges(10, &[FrameRange { first: 5, last: 4 }]).is_err());
        for bad in ["54..40", "a..3", "40:55", "", "1..2..3"] {
            assert!(bad.parse::<FrameRange>().is_err(), "{bad:?}");
        }
        let e = "40:55".parse::<FrameRange>().expect_err("old syntax");
        assert!(e.to_string().contains("both ends included"), "{e}");
        assert_eq!(
            serde_json::to_value(r).expect("serialises"),
            serde_json::json!({"first": 40, "last": 54})
        );
    }

    #[test]
    fn parsing_checks_the_clip_once() {
        let k = KnownFrames::parse_gaps(100, &["10..19", "60..64"]).expect("valid");
        assert_eq!(k.gaps(), vec![10..20, 60..65]);
        assert_eq!(
            k.ranges(),
            vec![
                FrameRange::new(10, 19).expect("ok"),
                FrameRange::new(60, 64).expect("ok")
            ]
        );
        let e = KnownFrames::parse_gaps(100, &["10..20", "15..25"]).expect_err("overlap");
        assert!(e.to_string().contains("10..20 and 15..25 overlap"), "{e}");
        let e = KnownFrames::parse_gaps(100, &["90..100"]).expect_err("outside");
        assert!(
            e.to_string()
                .contains("outside the clip's 100 frames (0..99)"),
            "{e}"
        );
        let k = KnownFrames::parse_keyframes(10, "0, 4..5,9").expect("valid");
        assert_eq!(k.gaps(), vec![1..4, 6..9]);
        assert!(KnownFrames::parse_keyframes(10, "0,10").is_err());
        assert!(KnownFrames::parse_keyframes(10, " , ").is_err());
        let mut k = KnownFrames::from_gaps(10, &[2..8]).expect("valid");
        k.set_known(2..4);
        assert_eq!(k.gaps(), vec![4..8]);
        assert_eq!(KnownFrames::concat([&k.slice(0..5), &k.slice(5..10)]), k);
    }
}
