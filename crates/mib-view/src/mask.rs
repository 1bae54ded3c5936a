//! The fill mask sidecar (`OUT.bvh.mask.json`, `docs/FORMATS.md` §4): which frames of a clip
//! mib generated. The viewer reads `frames` and `generated` and ignores the informative fields;
//! it writes the whole document when it saves a fill of its own.

use crate::error::{Error, Result};
use mib_core::KnownFrames;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The sidecar path for a clip: `walk.bvh` → `walk.bvh.mask.json`.
pub fn sidecar_path(bvh: &Path) -> PathBuf {
    let mut s = bvh.as_os_str().to_owned();
    s.push(".mask.json");
    PathBuf::from(s)
}

/// The parts of the sidecar the viewer needs.
#[derive(Debug, Deserialize)]
struct MaskDoc {
    frames: usize,
    generated: Vec<usize>,
}

/// Reads a sidecar and checks it against a clip of `frames` frames; returns the mask with the
/// generated frames unknown.
pub fn read_mask(path: &Path, frames: usize) -> Result<KnownFrames> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_mask(&text, path, frames)
}

/// Parses sidecar text (see [`read_mask`]); `path` is for messages only.
pub fn parse_mask(text: &str, path: &Path, frames: usize) -> Result<KnownFrames> {
    let bad = |message: String| Error::Mask {
        path: path.to_path_buf(),
        message,
    };
    let doc: MaskDoc =
        serde_json::from_str(text).map_err(|e| bad(format!("not a mask sidecar: {e}")))?;
    if doc.frames != frames {
        return Err(bad(format!(
            "mask is for {} frames, the clip has {frames}",
            doc.frames
        )));
    }
    let mut known = vec![true; frames];
    for &f in &doc.generated {
        let slot = known
            .get_mut(f)
            .ok_or_else(|| bad(format!("generated frame {f} outside 0..{frames}")))?;
        *slot = false;
    }
    Ok(KnownFrames::from_mask(known))
}

/// What produced a fill, for the informative fields of the sidecar.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FillProvenance {
    /// The input clip's file name.
    pub input: String,
    /// `"interpolation"`, `"zero-velocity"` or `"model"`.
    pub method: String,
    /// For `"model"`: the sampler settings and which model.
    pub model: Option<ModelProvenance>,
}

/// The sidecar fields of a model fill: `"sampler": "ddim", "steps": 50, "seed": 0,
/// "model": "default"`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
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

#[derive(Serialize)]
struct MaskOut<'a> {
    format_version: u32,
    frames: usize,
    generated: Vec<usize>,
    gaps: Vec<[usize; 2]>,
    input: &'a str,
    method: &'a str,
    #[serde(flatten)]
    model: Option<&'a ModelProvenance>,
}

/// The sidecar text for `known` (generated = not known).
pub fn mask_json(known: &KnownFrames, provenance: &FillProvenance) -> String {
    let doc = MaskOut {
        format_version: 1,
        frames: known.len(),
        generated: (0..known.len()).filter(|&f| !known.is_known(f)).collect(),
        gaps: known.gaps().into_iter().map(|g| [g.start, g.end]).collect(),
        input: &provenance.input,
        method: &provenance.method,
        model: provenance.model.as_ref(),
    };
    // Serialising plain integers and strings cannot fail.
    serde_json::to_string_pretty(&doc).unwrap_or_default()
}

/// Writes the sidecar next to `bvh` (atomically, like mib-core writes BVH files).
pub fn write_mask(bvh: &Path, known: &KnownFrames, provenance: &FillProvenance) -> Result<PathBuf> {
    let path = sidecar_path(bvh);
    let mut text = mask_json(known, provenance);
    text.push('\n');
    mib_core::write_atomic(&path, text.as_bytes())?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_rejects_bad_frames() {
        let known = KnownFrames::from_gaps(10, std::slice::from_ref(&(3..6))).expect("valid gap");
        let prov = FillProvenance {
            input: "a.bvh".into(),
            method: "interpolation".into(),
            model: None,
        };
        let text = mask_json(&known, &prov);
        assert!(!text.contains("sampler"), "{text}");
        assert!(text.contains("\"gaps\""), "{text}");
        let back = parse_mask(&text, Path::new("m.json"), 10).expect("parses");
        assert_eq!(back, known);
        assert!(parse_mask(&text, Path::new("m.json"), 11).is_err());
        let err = parse_mask(r#"{"frames": 4, "generated": [9]}"#, Path::new("m.json"), 4);
        assert!(err.is_err());
        assert!(parse_mask("[1, 2", Path::new("m.json"), 4).is_err());
        let model = FillProvenance {
            input: "a.bvh".into(),
            method: "model".into(),
            model: Some(ModelProvenance {
                sampler: "ddim".into(),
                steps: 50,
                seed: 7,
                model: "default".into(),
            }),
        };
        let doc: serde_json::Value =
            serde_json::from_str(&mask_json(&known, &model)).expect("valid JSON");
        assert_eq!(doc["method"], "model");
        assert_eq!(doc["sampler"], "ddim");
        assert_eq!(doc["steps"], 50);
        assert_eq!(doc["seed"], 7);
        assert_eq!(doc["model"], "default");
        assert_eq!(doc["generated"], serde_json::json!([3, 4, 5]));
        assert_eq!(
            sidecar_path(Path::new("x/walk.bvh")),
            PathBuf::from("x/walk.bvh.mask.json")
        );
    }
}
