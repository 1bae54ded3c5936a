//! The fill mask sidecar `OUT.bvh.mask.json` (`docs/FORMATS.md` §4): which frames of a BVH clip
//! were generated, and by what. `mib fill` writes it beside its output, `mib-view` reads it to
//! colour generated frames and writes it when it saves a fill of its own; both go through
//! [`MaskSidecar`], so the file has one reader and one writer.
//!
//! Format version 2 names every gap by its first and last frame, both included
//! (`{"first": 40, "last": 54}`, see [`FrameRange`]). Version 1 files (half-open `[start, end]`
//! pairs) are refused with a message saying so.

use crate::error::{Error, Result};
use crate::known::{FrameRange, KnownFrames};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The sidecar format version this crate reads and writes.
pub const SIDECAR_VERSION: u32 = 2;

/// The settings of a model fill, as recorded in a sidecar: `"sampler": "ddim", "steps": 50,
/// "seed": 0, "model": "default"`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelProvenance {
    /// `"ddim"` or `"ddpm"`.
    pub sampler: String,
    /// Network evaluations (DDPM: the schedule's length).
    pub steps: usize,
    /// Seed of the sampler's noise.
    pub seed: u64,
    /// `"default"` (the embedded model) or the bundle's file name.
    pub model: String,
}

/// A mask sidecar document.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MaskSidecar {
    /// Always [`SIDECAR_VERSION`] when written.
    pub format_version: u32,
    /// Frames of the clip the sidecar belongs to.
    pub frames: usize,
    /// The generated runs of frames, in order, each with its first and last frame.
    pub gaps: Vec<FrameRange>,
    /// The input clip, as the tool that filled it named it.
    pub input: String,
    /// `"model"`, `"interpolation"`, `"hermite"` or `"zero-velocity"`.
    pub method: String,
    /// For a model fill: its sampler settings and which model.
    #[serde(flatten, default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelProvenance>,
}

/// Only the version, read first so that an old file gets a clear message.
#[derive(Deserialize)]
struct VersionOnly {
    format_version: Option<u32>,
}

/// The sidecar path for a clip: `walk.bvh` → `walk.bvh.mask.json`.
pub fn sidecar_path(bvh: &Path) -> PathBuf {
    let mut s = bvh.as_os_str().to_owned();
    s.push(".mask.json");
    PathBuf::from(s)
}

impl MaskSidecar {
    /// The sidecar of a fill whose generated frames are `known`'s unknown ones.
    pub fn new(
        known: &KnownFrames,
        input: impl Into<String>,
        method: impl Into<String>,
        model: Option<ModelProvenance>,
    ) -> Self {
        Self {
            format_version: SIDECAR_VERSION,
            frames: known.len(),
            gaps: known.ranges(),
            input: input.into(),
            method: method.into(),
            model,
        }
    }

    /// The mask it describes (generated frames unknown), checked against a clip of `frames`
    /// frames; `path` names the file in errors.
    pub fn known(&self, frames: usize, path: &Path) -> Result<KnownFrames> {
        let bad = |message: String| Error::Sidecar {
            path: path.to_path_buf(),
            message,
        };
        if self.frames != frames {
            return Err(bad(format!(
                "the mask is for {} frames, the clip has {frames}",
                self.frames
            )));
        }
        KnownFrames::from_ranges(frames, &self.gaps).map_err(|e| bad(e.to_string()))
    }

    /// Parses sidecar text; `path` names the file in errors.
    pub fn from_json(text: &str, path: &Path) -> Result<Self> {
        let bad = |message: String| Error::Sidecar {
            path: path.to_path_buf(),
            message,
        };
        let version: VersionOnly =
            serde_json::from_str(text).map_err(|e| bad(format!("not a mask sidecar: {e}")))?;
        match version.format_version {
            Some(SIDECAR_VERSION) => {}
            Some(v) if v < SIDECAR_VERSION => {
                return Err(bad(format!(
                    "format_version {v} sidecar from an older mib (gaps as half-open [start, end] \
                     pairs); this mib reads version {SIDECAR_VERSION} (gaps as {{\"first\", \"last\"}}, \
                     both included): fill the clip again to rewrite it"
                )));
            }
            Some(v) => {
                return Err(bad(format!(
                    "format_version {v} is newer than this mib reads ({SIDECAR_VERSION})"
                )));
            }
            None => return Err(bad("not a mask sidecar: no format_version".into())),
        }
        serde_json::from_str(text).map_err(|e| bad(format!("not a mask sidecar: {e}")))
    }

    /// The document as pretty-printed JSON, ending in a newline.
    pub fn to_json(&self) -> String {
        // Serialising integers and strings cannot fail.
        let mut text = serde_json::to_string_pretty(self).unwrap_or_default();
        text.push('\n');
        text
    }

    /// Reads a sidecar file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|error| Error::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_json(&text, path)
    }

    /// Writes the sidecar beside `bvh` (atomically, like BVH files); returns its path.
    pub fn write_beside(&self, bvh: &Path) -> Result<PathBuf> {
        let path = sidecar_path(bvh);
        crate::bvh::write_atomic(&path, self.to_json().as_bytes())?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> Option<ModelProvenance> {
        Some(ModelProvenance {
            sampler: "ddim".into(),
            steps: 50,
            seed: 7,
            model: "default".into(),
        })
    }

    #[test]
    fn round_trips_with_inclusive_gaps() {
        let known = KnownFrames::from_gaps(70, &[10..20, 60..65]).expect("valid");
        let doc = MaskSidecar::new(&known, "a.bvh", "model", model());
        let text = doc.to_json();
        let v: serde_json::Value = serde_json::from_str(&text).expect("JSON");
        assert_eq!(
            v["gaps"],
            serde_json::json!([{"first": 10, "last": 19}, {"first": 60, "last": 64}])
        );
        assert_eq!(v["format_version"], 2);
        assert_eq!(v["sampler"], "ddim");
        assert_eq!(v["model"], "default");
        let p = Path::new("m.json");
        let back = MaskSidecar::from_json(&text, p).expect("parses");
        assert_eq!(back, doc);
        assert_eq!(back.known(70, p).expect("fits"), known);
        assert!(back.known(71, p).is_err());
        let baseline = MaskSidecar::new(&known, "a.bvh", "interpolation", None);
        let text = baseline.to_json();
        assert!(!text.contains("sampler"), "{text}");
        assert_eq!(MaskSidecar::from_json(&text, p).expect("parses"), baseline);
    }

    #[test]
    fn old_and_bad_sidecars_are_refused_with_a_reason() {
        let p = Path::new("m.json");
        let old = r#"{"format_version": 1, "frames": 10, "generated": [3, 4], "gaps": [[3, 5]],
                      "input": "a", "method": "model"}"#;
        let e = MaskSidecar::from_json(old, p).expect_err("version 1");
        assert!(e.to_string().contains("format_version 1"), "{e}");
        assert!(e.to_string().contains("m.json"), "{e}");
        let outside = r#"{"format_version": 2, "frames": 4, "gaps": [{"first": 2, "last": 9}],
                          "input": "a", "method": "model"}"#;
        let doc = MaskSidecar::from_json(outside, p).expect("parses");
        assert!(doc.known(4, p).is_err());
        let backwards = r#"{"format_version": 2, "frames": 4, "gaps": [{"first": 2, "last": 1}],
                            "input": "a", "method": "model"}"#;
        assert!(MaskSidecar::from_json(backwards, p).is_err());
        assert!(MaskSidecar::from_json("[1, 2", p).is_err());
        assert!(MaskSidecar::from_json("{}", p).is_err());
        assert_eq!(
            sidecar_path(Path::new("x/walk.bvh")),
            PathBuf::from("x/walk.bvh.mask.json")
        );
    }
}
