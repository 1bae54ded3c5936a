//! Training tensors (FORMATS.md §1): BVH clips cut into canonical windows and written as one
//! safetensors file (`Q` ortho6D rotations, `X` translations, window provenance, L2P
//! statistics, and the `mib_export` metadata) for `weights_convert/train.py`. `mib export` is
//! this module plus file discovery and printing.

use std::borrow::Cow;
use std::collections::HashMap;

use mib_core::rotation::quat_to_ortho6d;
use mib_core::window::{canonical_windows, detect_trajectory_joint, window_starts};
use mib_core::{
    BvhClip, Canonical, KnownFrames, Motion, PosStats, PosStatsBuilder, ResolvedCanonical, Skeleton,
};
use safetensors::{Dtype, tensor::TensorView};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::fill::plan::pad_to_window;
use crate::model::bundle::BundleMeta;

/// Frames per window of an export unless told otherwise: the seed protocol's, and the window of
/// the models trained on it.
pub const DEFAULT_WINDOW: usize = 50;

/// Frames between window starts of an export unless told otherwise (the seed protocol's).
pub const DEFAULT_OFFSET: usize = 20;

/// How clips are cut into windows.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSettings {
    /// Frames per window.
    pub window: usize,
    /// Frames between window starts.
    pub offset: usize,
    /// Canonicalisation (its `facing_frame` inside the window); automatic choices are resolved
    /// on the first clip and used for every clip.
    pub canonical: Canonical,
    /// Clips too short for one window give one window padded by holding their first and last
    /// frames (half the padding on each side), as a fill pads a short clip; otherwise they are
    /// skipped.
    pub pad_short: bool,
}

/// A clip too short for one window.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SkippedClip {
    /// The clip's name as given to [`TrainingExport::add_clip`].
    pub path: String,
    /// Its frames.
    pub frames: usize,
    /// Why it was skipped.
    pub reason: String,
}

/// Training tensors being collected, clip by clip.
#[derive(Debug)]
pub struct TrainingExport {
    settings: ExportSettings,
    first: Option<(Skeleton, ResolvedCanonical, f64)>,
    stats: Option<PosStatsBuilder>,
    q: Vec<f32>,
    x: Vec<f32>,
    window_clip: Vec<i64>,
    window_start: Vec<i64>,
    clips: Vec<String>,
    skipped: Vec<SkippedClip>,
    padded: Vec<String>,
    trajectory_disagreements: usize,
}

/// A finished export.
#[derive(Debug)]
pub struct ExportSummary {
    /// The safetensors file.
    pub bytes: Vec<u8>,
    /// Windows written.
    pub windows: usize,
    /// Clips that gave windows.
    pub clips: usize,
    /// Clips too short for one window.
    pub skipped: Vec<SkippedClip>,
    /// Clips too short for one window that gave one padded window ([`ExportSettings::pad_short`]).
    pub padded: usize,
    /// The skeleton of every clip.
    pub skeleton: Skeleton,
    /// The canonicalisation used.
    pub canonical: ResolvedCanonical,
    /// Clips in which automatic detection would have chosen another trajectory joint than the
    /// first clip's (only counted when the joint was not given).
    pub trajectory_disagreements: usize,
}

impl TrainingExport {
    /// An empty export; fails on a zero window or offset or a facing frame outside the window.
    pub fn new(settings: ExportSettings) -> Result<Self> {
        let bad = |message: String| {
            Err(Error::Config {
                what: "export",
                message,
            })
        };
        if settings.window == 0 || settings.offset == 0 {
            return bad("window and offset must be positive".into());
        }
        if settings.canonical.facing_frame >= settings.window {
            return bad(format!(
                "facing frame {} is outside the {}-frame window",
                settings.canonical.facing_frame, settings.window
            ));
        }
        Ok(Self {
            settings,
            first: None,
            stats: None,
            q: Vec::new(),
            x: Vec::new(),
            window_clip: Vec::new(),
            window_start: Vec::new(),
            clips: Vec::new(),
            skipped: Vec::new(),
            padded: Vec::new(),
            trajectory_disagreements: 0,
        })
    }

    /// Adds the windows of one clip, named `name` in the metadata. Every clip must have the
    /// first clip's skeleton.
    pub fn add_clip(&mut self, name: &str, clip: &BvhClip) -> Result<()> {
        self.add_motion(name, &clip.skeleton, &clip.motion)
    }

    /// Adds the windows of one motion of `skeleton` (for example a clip retargeted onto a
    /// model's skeleton, [`crate::Inbetweener::retarget_motion`]), named `name` in the
    /// metadata. Every motion must have the first one's skeleton.
    pub fn add_motion(
        &mut self,
        name: &str,
        clip_skeleton: &Skeleton,
        clip_motion: &Motion,
    ) -> Result<()> {
        if clip_motion.joints() != clip_skeleton.len() {
            return Err(Error::Core(mib_core::Error::Mismatch(format!(
                "{name}: the motion has {} joints, its skeleton {}",
                clip_motion.joints(),
                clip_skeleton.len()
            ))));
        }
        let first = match self.first.take() {
            Some(f) => f,
            None => {
                let resolved = self
                    .settings
                    .canonical
                    .resolve(clip_skeleton, clip_motion)?;
                self.stats = Some(PosStatsBuilder::new(clip_skeleton.len()));
                (clip_skeleton.clone(), resolved, clip_motion.frame_time())
            }
        };
        let (skeleton, resolved, _) = self.first.insert(first);
        let diffs = skeleton.topology_differences(clip_skeleton);
        if !diffs.is_empty() {
            return Err(Error::Core(mib_core::Error::Mismatch(format!(
                "{name}: skeleton differs from the first clip's ({})",
                diffs.join("; ")
            ))));
        }
        if self.settings.canonical.trajectory_joint.is_none()
            && detect_trajectory_joint(clip_motion) != resolved.trajectory_joint
        {
            self.trajectory_disagreements += 1;
        }
        let (window, offset) = (self.settings.window, self.settings.offset);
        let mut starts = window_starts(clip_motion.frames(), window, offset);
        let mut motion = Cow::Borrowed(clip_motion);
        if starts.is_empty() && self.settings.pad_short && clip_motion.frames() > 0 {
            let all = KnownFrames::all(clip_motion.frames());
            motion = Cow::Owned(pad_to_window(clip_motion, &all, window)?.motion);
            starts = vec![0];
            self.padded.push(name.to_string());
        }
        if starts.is_empty() {
            self.skipped.push(SkippedClip {
                path: name.to_string(),
                frames: clip_motion.frames(),
                reason: format!(
                    "too short for a {window}-frame window (needs at least {} frames)",
                    window + 1
                ),
            });
            return Ok(());
        }
        let windows = canonical_windows(clip_skeleton, &motion, &starts, window, resolved)?;
        let clip_index = self.clips.len() as i64;
        self.clips.push(name.to_string());
        for (w, s) in windows.iter().zip(&starts) {
            if let Some(st) = self.stats.as_mut() {
                st.add_window(clip_skeleton, w)?;
            }
            for (r, t) in w.rotations().iter().zip(w.translations()) {
                self.q.extend(quat_to_ortho6d(*r).map(|v| v as f32));
                self.x.extend(t.to_array().map(|v| v as f32));
            }
            self.window_clip.push(clip_index);
            self.window_start.push(*s as i64);
        }
        Ok(())
    }

    /// The safetensors file of everything added.
    pub fn finish(self) -> Result<ExportSummary> {
        let (Some((skeleton, resolved, frame_time)), Some(stats)) = (self.first, self.stats) else {
            return Err(Error::Config {
                what: "export",
                message: "no clips to export".into(),
            });
        };
        let n_windows = self.window_clip.len();
        let n = self.settings.window;
        if n_windows == 0 {
            return Err(Error::Config {
                what: "export",
                message: format!(
                    "every clip is shorter than the {n}-frame window; nothing to export"
                ),
            });
        }
        let stats = stats.finish();
        let j = skeleton.len();
        let meta = serde_json::json!({
            "format_version": 1,
            "window": n,
            "offset": self.settings.offset,
            "facing_frame": resolved.facing_frame,
            "trajectory_joint": resolved.trajectory_joint,
            "forward_axis": resolved.forward_axis.to_array(),
            "frame_time": frame_time,
            "skeleton": {
                "names": skeleton.names(),
                "parents": skeleton.parents_i64(),
                "offsets": skeleton.offsets().iter().map(|o| o.to_array()).collect::<Vec<_>>(),
            },
            "clips": self.clips,
            "skipped": self.skipped,
            "padded": self.padded,
            "ortho6d": "columns01",
        });
        /// Little-endian bytes of `v`, as safetensors stores them.
        fn le<T: Copy, const N: usize>(v: &[T], bytes: fn(T) -> [u8; N]) -> Vec<u8> {
            v.iter().flat_map(|&x| bytes(x)).collect()
        }
        let (qb, xb) = (le(&self.q, f32::to_le_bytes), le(&self.x, f32::to_le_bytes));
        let (cb, sb) = (
            le(&self.window_clip, i64::to_le_bytes),
            le(&self.window_start, i64::to_le_bytes),
        );
        let (mb, db) = (
            le(&stats.mean, f64::to_le_bytes),
            le(&stats.std, f64::to_le_bytes),
        );
        fn view(dtype: Dtype, shape: Vec<usize>, data: &[u8]) -> Result<TensorView<'_>> {
            TensorView::new(dtype, shape, data).map_err(|e| Error::Safetensors(e.to_string()))
        }
        let tensors = vec![
            ("Q", view(Dtype::F32, vec![n_windows, n, j, 6], &qb)?),
            ("X", view(Dtype::F32, vec![n_windows, n, j, 3], &xb)?),
            ("window_clip", view(Dtype::I64, vec![n_windows], &cb)?),
            ("window_start", view(Dtype::I64, vec![n_windows], &sb)?),
            ("pos_mean", view(Dtype::F64, vec![j * 3], &mb)?),
            ("pos_std", view(Dtype::F64, vec![j * 3], &db)?),
        ];
        let md = HashMap::from([("mib_export".to_string(), meta.to_string())]);
        let bytes = safetensors::serialize(tensors, Some(md))
            .map_err(|e| Error::Safetensors(e.to_string()))?;
        Ok(ExportSummary {
            bytes,
            windows: n_windows,
            clips: self.clips.len(),
            skipped: self.skipped,
            padded: self.padded.len(),
            skeleton,
            canonical: resolved,
            trajectory_disagreements: self.trajectory_disagreements,
        })
    }
}
/// The L2P statistics in a safetensors file: an export's `pos_mean` and `pos_std` tensors
/// (f64, as [`TrainingExport::finish`] writes them), or else a model bundle's `stats`. Fails,
/// saying what is wrong, on a file that is neither, tensors of another type or of unequal
/// lengths, or a bundle without statistics.
pub fn read_stats(bytes: &[u8]) -> Result<PosStats> {
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| Error::Safetensors(e.to_string()))?;
    let stats_error = |message: String| Error::Config {
        what: "statistics",
        message,
    };
    match (st.tensor("pos_mean"), st.tensor("pos_std")) {
        (Ok(mean), Ok(std)) => {
            let f64s = |name: &str, t: TensorView<'_>| -> Result<Vec<f64>> {
                if t.dtype() != Dtype::F64 {
                    return Err(stats_error(format!(
                        "{name} is {:?}; an export writes F64",
                        t.dtype()
                    )));
                }
                let (values, rest) = t.data().as_chunks::<8>();
                if !rest.is_empty() {
                    return Err(stats_error(format!("{name}'s data is not whole f64s")));
                }
                Ok(values.iter().map(|c| f64::from_le_bytes(*c)).collect())
            };
            let stats = PosStats {
                mean: f64s("pos_mean", mean)?,
                std: f64s("pos_std", std)?,
            };
            if stats.mean.len() != stats.std.len() || !stats.mean.len().is_multiple_of(3) {
                return Err(stats_error(format!(
                    "pos_mean has {} values and pos_std {}; both must be 3 per joint",
                    stats.mean.len(),
                    stats.std.len()
                )));
            }
            Ok(stats)
        }
        (Ok(_), Err(_)) | (Err(_), Ok(_)) => Err(stats_error(
            "the file has one of pos_mean and pos_std, not both".into(),
        )),
        (Err(_), Err(_)) => BundleMeta::from_bundle_bytes(bytes)?
            .stats
            .ok_or_else(|| stats_error("the bundle carries no L2P statistics".into())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(tensors: &[(&str, Dtype, Vec<u8>)]) -> Vec<u8> {
        let views: Vec<(&str, TensorView<'_>)> = tensors
            .iter()
            .map(|(name, dtype, data)| {
                let n = data.len() * 8 / dtype.bitsize();
                (
                    *name,
                    TensorView::new(*dtype, vec![n], data).expect("a view"),
                )
            })
            .collect();
        safetensors::serialize(views, None).expect("serialises")
    }

    fn f64s(v: &[f64]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn export_statistics_are_read_back_and_bad_ones_are_errors() {
        let mean = [1.0, -2.0, 3.5, 0.0, 0.25, 7.0];
        let std = [0.5, 1.0, 2.0, 4.0, 8.0, 16.0];
        let good = file(&[
            ("pos_mean", Dtype::F64, f64s(&mean)),
            ("pos_std", Dtype::F64, f64s(&std)),
        ]);
        let stats = read_stats(&good).expect("an export's statistics");
        assert_eq!(
            (stats.mean.as_slice(), stats.std.as_slice()),
            (&mean[..], &std[..])
        );

        let f32s: Vec<u8> = mean
            .iter()
            .flat_map(|&x| (x as f32).to_le_bytes())
            .collect();
        let cases = [
            (
                file(&[
                    ("pos_mean", Dtype::F32, f32s),
                    ("pos_std", Dtype::F64, f64s(&std)),
                ]),
                "pos_mean is F32",
            ),
            (
                file(&[("pos_mean", Dtype::F64, f64s(&mean))]),
                "one of pos_mean and pos_std",
            ),
            (
                file(&[
                    ("pos_mean", Dtype::F64, f64s(&mean)),
                    ("pos_std", Dtype::F64, f64s(&std[..3])),
                ]),
                "pos_mean has 6 values and pos_std 3",
            ),
            (b"not a safetensors file".to_vec(), ""),
            (file(&[("Q", Dtype::F64, f64s(&mean))]), "bundle"),
        ];
        for (bytes, says) in cases {
            let e = read_stats(&bytes).expect_err("not usable statistics");
            assert!(e.to_string().contains(says), "{e}");
        }
    }
}
