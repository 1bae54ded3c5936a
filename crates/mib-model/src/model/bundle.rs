//! Model bundles (FORMATS.md §2): one safetensors file holding the rotation UNet (`unet.*`) and
//! optionally the position LSTM (`lstm.*`) under their PyTorch names, with the architecture,
//! schedule, skeleton and canonicalisation in the `mib_bundle` metadata JSON.
//!
//! Loading checks everything a bundle claims: the metadata parses and is consistent, every
//! tensor the configured networks need exists with the right shape, nothing else is stored, and
//! no value is NaN or infinite. Every error names the field or tensor.

use std::path::Path;

use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use mib_core::retarget::{Calibration, CalibrationJson};
use mib_core::{PosStats, ResolvedCanonical, Skeleton};
use safetensors::SafeTensors;

use crate::fast::kernels::Kernels;
use crate::model::networks::Networks;
use crate::nets::lstm::{GateOrder, LstmConfig, PositionLstm};
use crate::nets::unet::{SimpleUnet, UnetConfig, UnetTrace};
use crate::nets::weights::Weights;
use crate::sampling::schedule::{Schedule, ScheduleConfig};

/// The `__metadata__` key holding the bundle JSON.
pub const BUNDLE_KEY: &str = "mib_bundle";

/// The bundle format version this crate reads.
pub const FORMAT_VERSION: u32 = 1;

/// Upper bounds on the sizes a bundle may declare, far above any network mib runs (the default
/// model: 22 joints, window 50, channels up to 384, LSTM 3 × 256, 1000 steps). Checked before
/// anything is computed from them, so that an untrusted bundle cannot make a size overflow
/// (`3 · n_joints`, tensor shapes) or drive an allocation (a schedule, a list of layers).
mod limits {
    /// Joints, window, channels of a level, time-embedding width, LSTM hidden size.
    pub const SIZE: usize = 1 << 16;
    /// UNet levels, LSTM layers.
    pub const LEVELS: usize = 64;
    /// Convolution kernel width.
    pub const KERNEL: usize = 1 << 10;
    /// Diffusion steps.
    pub const STEPS: usize = 1 << 20;
}

/// The whole `mib_bundle` metadata document, in the types the rest of mib uses: the networks'
/// configurations, the schedule, the skeleton, the canonicalisation and the L2P statistics
/// (FORMATS.md §2). Parse it with [`BundleMeta::from_json`], which also checks it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BundleMeta {
    /// Must be [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Rotation UNet architecture; absent fields take [`UnetConfig`]'s defaults (the report's).
    #[serde(deserialize_with = "config::unet")]
    pub unet: UnetConfig,
    /// Position LSTM architecture; `null` when the bundle has none. Absent fields take
    /// [`LstmConfig`]'s defaults.
    #[serde(default, deserialize_with = "config::lstm")]
    pub lstm: Option<LstmConfig>,
    /// Diffusion schedule.
    #[serde(default)]
    pub schedule: ScheduleConfig,
    /// Skeleton the model was trained for (required to fill motions): `names`, `parents` (−1
    /// for the root) and `offsets` (f32, the file's units) in the JSON, a validated
    /// [`Skeleton`] here (channels nominal: positions then ZXY rotations on every joint).
    #[serde(default, with = "skeleton_json")]
    pub skeleton: Option<Skeleton>,
    /// Canonicalisation of training windows (required to fill motions).
    #[serde(default)]
    pub canonical: Option<ResolvedCanonical>,
    /// L2P statistics of the training split (`pos_mean`, `pos_std`).
    #[serde(default)]
    pub stats: Option<PosStats>,
    /// Longest gap the model was trained for.
    #[serde(default)]
    pub max_gap: Option<usize>,
    /// Humanoid calibration of the model's skeleton, measured on its training motion (needed
    /// to fill other skeletons; `mib_core::retarget`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub humanoid: Option<CalibrationJson>,
    /// Where the weights come from (free-form JSON).
    #[serde(default)]
    pub provenance: serde_json::Value,
}

impl BundleMeta {
    /// Parses the JSON document and checks it for consistency.
    pub fn from_json(json: &str) -> Result<Self> {
        let meta: BundleMeta = serde_json::from_str(json).map_err(|e| Error::Metadata {
            key: BUNDLE_KEY.to_string(),
            message: e.to_string(),
        })?;
        meta.validate()?;
        Ok(meta)
    }

    /// Reads and checks the metadata of bundle bytes without loading any tensor (for tools that
    /// need only the statistics or the skeleton).
    pub fn from_bundle_bytes(bytes: &[u8]) -> Result<Self> {
        let (_, header) =
            SafeTensors::read_metadata(bytes).map_err(|e| Error::Safetensors(e.to_string()))?;
        let md = header.metadata().clone().unwrap_or_default();
        let json = md.get(BUNDLE_KEY).ok_or_else(|| {
            let mut found: Vec<String> = md.keys().cloned().collect();
            found.sort();
            Error::MissingMetadata {
                key: BUNDLE_KEY.to_string(),
                found,
            }
        })?;
        Self::from_json(json)
    }

    /// Refuses sizes beyond [`limits`], naming the field.
    fn check_sizes(&self) -> Result<()> {
        let u = &self.unet;
        let mut sizes = vec![
            ("unet.n_joints", u.n_joints, limits::SIZE),
            ("unet.window", u.window, limits::SIZE),
            ("unet.time_emb_dim", u.time_emb_dim, limits::SIZE),
            ("unet.kernel_size", u.kernel_size, limits::KERNEL),
            (
                "unet.down_channels (levels)",
                u.down_channels.len(),
                limits::LEVELS,
            ),
            ("schedule.steps", self.schedule.steps, limits::STEPS),
        ];
        sizes.extend(
            u.down_channels
                .iter()
                .map(|&c| ("unet.down_channels", c, limits::SIZE)),
        );
        if let Some(l) = &self.lstm {
            sizes.extend([
                ("lstm.n_joints", l.n_joints, limits::SIZE),
                ("lstm.window", l.window, limits::SIZE),
                ("lstm.hidden", l.hidden, limits::SIZE),
                ("lstm.num_layers", l.num_layers, limits::LEVELS),
            ]);
        }
        match sizes.into_iter().find(|&(_, v, max)| v > max) {
            Some((field, v, max)) => Err(Error::Metadata {
                key: BUNDLE_KEY.to_string(),
                message: format!("{field} is {v}; mib reads bundles with at most {max}"),
            }),
            None => Ok(()),
        }
    }

    fn validate(&self) -> Result<()> {
        let bad = |message: String| {
            Err(Error::Metadata {
                key: BUNDLE_KEY.to_string(),
                message,
            })
        };
        if self.format_version != FORMAT_VERSION {
            return bad(format!(
                "format_version {} is not supported (this build reads {FORMAT_VERSION})",
                self.format_version
            ));
        }
        self.check_sizes()?;
        self.unet.validate()?;
        Schedule::new(&self.schedule)?;
        if let Some(l) = &self.lstm {
            l.validate()?;
            if l.n_joints != self.unet.n_joints || l.window != self.unet.window {
                return bad(format!(
                    "lstm (n_joints {}, window {}) disagrees with unet (n_joints {}, window {})",
                    l.n_joints, l.window, self.unet.n_joints, self.unet.window
                ));
            }
        }
        let j = self.unet.n_joints;
        if let Some(s) = &self.skeleton
            && s.len() != j
        {
            return bad(format!(
                "skeleton has {} joints, unet.n_joints is {j}",
                s.len()
            ));
        }
        if let Some(c) = &self.canonical
            && (c.trajectory_joint >= j || c.facing_frame >= self.unet.window)
        {
            return bad(format!(
                "canonical.trajectory_joint {} / facing_frame {} out of range \
                 ({j} joints, window {})",
                c.trajectory_joint, c.facing_frame, self.unet.window
            ));
        }
        if let Some(s) = &self.stats
            && (s.mean.len() != 3 * j || s.std.len() != 3 * j)
        {
            return bad(format!(
                "stats.pos_mean/pos_std have {}/{} values, expected {}",
                s.mean.len(),
                s.std.len(),
                3 * j
            ));
        }
        if let Some(h) = &self.humanoid
            && let Err(e) = Calibration::try_from(h)
        {
            return bad(format!("humanoid: {e}"));
        }
        Ok(())
    }

    /// The bytes of a bundle with this metadata document and the tensors of `bundle` (a
    /// bundle's bytes), unchanged: only the safetensors header is rewritten, padded so that the
    /// tensor data starts at a multiple of 256 bytes.
    pub fn rewrite_bundle(&self, bundle: &[u8]) -> Result<Vec<u8>> {
        let corrupt = |m: &str| Error::Safetensors(format!("bundle header: {m}"));
        let len_bytes: [u8; 8] = bundle
            .get(..8)
            .and_then(|b| b.try_into().ok())
            .ok_or_else(|| corrupt("shorter than 8 bytes"))?;
        let n = usize::try_from(u64::from_le_bytes(len_bytes))
            .ok()
            .filter(|n| n.checked_add(8).is_some_and(|e| e <= bundle.len()))
            .ok_or_else(|| corrupt("header length beyond the file"))?;
        let mut header: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&bundle[8..8 + n]).map_err(|e| corrupt(&e.to_string()))?;
        let json = serde_json::to_string(self).map_err(|e| corrupt(&e.to_string()))?;
        let md = header
            .entry("__metadata__")
            .or_insert_with(|| serde_json::Value::Object(Default::default()));
        let Some(md) = md.as_object_mut() else {
            return Err(corrupt("__metadata__ is not an object"));
        };
        md.insert(
            BUNDLE_KEY.to_string(),
            serde_json::Value::String(json.clone()),
        );
        let mut text = serde_json::to_vec(&header).map_err(|e| corrupt(&e.to_string()))?;
        while (8 + text.len()) % 256 != 0 {
            text.push(b' ');
        }
        let mut out = Vec::with_capacity(8 + text.len() + bundle.len() - 8 - n);
        out.extend_from_slice(&(text.len() as u64).to_le_bytes());
        out.extend_from_slice(&text);
        out.extend_from_slice(&bundle[8 + n..]);
        // The result must load as the same bundle with the new metadata.
        if BundleMeta::from_bundle_bytes(&out)? != BundleMeta::from_json(&json)? {
            return Err(corrupt("rewritten metadata does not read back"));
        }
        Ok(out)
    }
}

/// The network configurations in the metadata: burn `Config`s, read strictly — absent fields
/// take the configuration's defaults (the report's), unknown fields are errors naming them.
mod config {
    use burn::config::Config;
    use serde::de::{DeserializeOwned, Error as _};
    use serde::{Deserialize, Deserializer};

    use crate::nets::lstm::LstmConfig;
    use crate::nets::unet::UnetConfig;

    fn strict<'de, D: Deserializer<'de>, C: Config + DeserializeOwned>(
        what: &str,
        defaults: C,
        d: D,
    ) -> Result<C, D::Error> {
        let given = serde_json::Value::deserialize(d)?;
        let mut merged = serde_json::to_value(defaults).map_err(D::Error::custom)?;
        let (Some(given), Some(fields)) = (given.as_object(), merged.as_object_mut()) else {
            return Err(D::Error::custom(format!("{what}: expected an object")));
        };
        for (key, value) in given {
            if !fields.contains_key(key) {
                let mut known: Vec<&String> = fields.keys().collect();
                known.sort();
                return Err(D::Error::custom(format!(
                    "{what}: unknown field `{key}` (known: {known:?})"
                )));
            }
            fields.insert(key.clone(), value.clone());
        }
        serde_json::from_value(merged).map_err(|e| D::Error::custom(format!("{what}: {e}")))
    }

    pub(super) fn unet<'de, D: Deserializer<'de>>(d: D) -> Result<UnetConfig, D::Error> {
        let v = serde_json::Value::deserialize(d)?;
        // weights_convert's research networks (`--arch transformer`, `--objective regress`)
        // share the bundle format; name them rather than their first unknown field.
        let research = |key: &str, ours: &str| {
            v.get(key)
                .and_then(|x| x.as_str())
                .filter(|x| *x != ours)
                .map(str::to_string)
        };
        if let Some(what) = research("arch", "unet").or_else(|| research("objective", "diffusion"))
        {
            return Err(D::Error::custom(format!(
                "unet: the denoiser is weights_convert's research `{what}` network; mib runs only \
                 the diffusion UNet"
            )));
        }
        strict("unet", UnetConfig::new(), v).map_err(D::Error::custom)
    }

    pub(super) fn lstm<'de, D: Deserializer<'de>>(d: D) -> Result<Option<LstmConfig>, D::Error> {
        match Option::<serde_json::Value>::deserialize(d)? {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(v) => strict("lstm", LstmConfig::new(), v)
                .map(Some)
                .map_err(D::Error::custom),
        }
    }
}

/// The skeleton's JSON form: `{"names", "parents", "offsets"}`, turned into a validated
/// [`Skeleton`] as it is read.
mod skeleton_json {
    use glam::DVec3;
    use mib_core::{Channel, Skeleton};
    use serde::de::Error as _;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Topology {
        names: Vec<String>,
        parents: Vec<i64>,
        #[serde(default)]
        offsets: Vec<[f32; 3]>,
    }

    pub(super) fn serialize<S: Serializer>(
        skeleton: &Option<Skeleton>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        skeleton
            .as_ref()
            .map(|sk| Topology {
                names: sk.names().to_vec(),
                parents: sk.parents_i64(),
                offsets: sk
                    .offsets()
                    .iter()
                    .map(|o| o.as_vec3().to_array())
                    .collect(),
            })
            .serialize(s)
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Option<Skeleton>, D::Error> {
        let Some(t) = Option::<Topology>::deserialize(d)? else {
            return Ok(None);
        };
        let j = t.names.len();
        if t.parents.len() != j || !(t.offsets.is_empty() || t.offsets.len() == j) {
            return Err(D::Error::custom(format!(
                "skeleton has {j} names, {} parents and {} offsets",
                t.parents.len(),
                t.offsets.len()
            )));
        }
        let mut parents = Vec::with_capacity(j);
        for (i, &p) in t.parents.iter().enumerate() {
            let ok = if i == 0 {
                p == -1
            } else {
                p >= 0 && (p as usize) < i
            };
            if !ok {
                return Err(D::Error::custom(format!(
                    "skeleton.parents[{i}] = {p}: parents must come before children, root -1"
                )));
            }
            parents.push(usize::try_from(p).ok());
        }
        if let Some(i) = t
            .offsets
            .iter()
            .position(|o| !o.iter().all(|v| v.is_finite()))
        {
            return Err(D::Error::custom(format!(
                "skeleton.offsets[{i}] = {:?} is not finite",
                t.offsets[i]
            )));
        }
        let offsets = if t.offsets.is_empty() {
            vec![DVec3::ZERO; j]
        } else {
            t.offsets
                .iter()
                .map(|o| DVec3::new(o[0] as f64, o[1] as f64, o[2] as f64))
                .collect()
        };
        let six = Channel::POSITION_ZXY.to_vec();
        Skeleton::new(t.names, parents, offsets, vec![six; j], vec![None; j])
            .map(Some)
            .map_err(|e| D::Error::custom(format!("skeleton: {e}")))
    }
}

/// A loaded model bundle: networks on one device, plus metadata and schedule. The networks run
/// through [`Bundle::unet_forward`] and [`Bundle::lstm_forward`] on either implementation
/// ([`Kernels`]); the reference modules are [`Bundle::unet`] and [`Bundle::lstm`].
#[derive(Debug)]
pub struct Bundle {
    meta: BundleMeta,
    schedule: Schedule,
    networks: Networks,
}

impl Bundle {
    /// Loads a bundle from its bytes onto `device`.
    pub fn from_bytes(bytes: &[u8], device: &Device) -> Result<Self> {
        Self::from_weights(Weights::from_bytes(bytes, device)?, |_| false)
    }

    /// Reads and loads a bundle file.
    pub fn from_file(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|error| Error::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_bytes(&bytes, device)
    }

    /// Loads from parsed tensors; tensors for which `ignore` is true may be present without
    /// being used (golden fixtures keep their `golden.*` case tensors in the same file).
    pub fn from_weights(mut weights: Weights, ignore: impl Fn(&str) -> bool) -> Result<Self> {
        let json = weights.metadata().get(BUNDLE_KEY).cloned().ok_or_else(|| {
            let mut found: Vec<String> = weights.metadata().keys().cloned().collect();
            found.sort();
            Error::MissingMetadata {
                key: BUNDLE_KEY.to_string(),
                found,
            }
        })?;
        let meta = BundleMeta::from_json(&json)?;
        let unet = meta.unet.load(&mut weights, "unet.")?;
        let lstm = match &meta.lstm {
            Some(l) => Some(l.load(&mut weights, "lstm.")?),
            None => None,
        };
        weights.finish(ignore)?;
        let schedule = Schedule::new(&meta.schedule)?;
        Ok(Self {
            meta,
            schedule,
            networks: Networks::new(unet, lstm)?,
        })
    }

    /// The metadata.
    pub fn meta(&self) -> &BundleMeta {
        &self.meta
    }

    /// The diffusion schedule.
    pub fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    /// The rotation UNet (the reference on burn's ops).
    pub fn unet(&self) -> &SimpleUnet {
        self.networks.unet()
    }

    /// The position LSTM (the reference on burn's ops), if the bundle has one.
    pub fn lstm(&self) -> Option<&PositionLstm> {
        self.networks.lstm()
    }

    /// The rotation UNet's prediction (ε or `x̂_0`, see [`UnetConfig::prediction`]) on the chosen
    /// implementation: [`Kernels::Burn`] runs [`SimpleUnet::forward`], [`Kernels::Mib`] the
    /// packed network, with the time conditioning of each diffusion step computed once per
    /// bundle and cached.
    ///
    /// # Shapes
    /// - `x`: `[B, C_in, N]`, the assembled input (see
    ///   [`assemble_input`](crate::unet::assemble_input)), `C_in = config.in_channels()`,
    ///   `N = config.window`
    /// - `t`: `B` diffusion steps (the integer step as f32)
    /// - output: `[B, J*6, N]`
    ///
    /// # Panics
    /// If `x` does not have `C_in` channels or `t.len() != B`.
    pub fn unet_forward(&self, x: Tensor<3>, t: &[f32], kernels: Kernels) -> Tensor<3> {
        self.networks.unet_forward(x, t, kernels)
    }

    /// [`Bundle::unet_forward`] recording every intermediate activation (golden tests). With
    /// [`Kernels::Mib`] the 1×1 head is run unfolded, to record its output, and the time
    /// conditioning is computed afresh rather than read from the cache.
    ///
    /// # Shapes
    /// As [`Bundle::unet_forward`].
    pub fn unet_trace(&self, x: Tensor<3>, t: &[f32], kernels: Kernels) -> UnetTrace {
        self.networks.unet_trace(x, t, kernels)
    }

    /// The position LSTM's prediction on the chosen implementation: [`Kernels::Burn`] runs
    /// [`PositionLstm::forward`], [`Kernels::Mib`] the recurrence on the host (one GEMM for the
    /// input projections of a layer, one vector–matrix product and one fused gate pass per step).
    /// Fails with [`Error::Config`] when the bundle has no LSTM or `input` is not of its shape.
    ///
    /// # Shapes
    /// - input: `[B, J*3, N]`, as [`PositionLstm::forward`]
    /// - output: `[B, J*3, N]`
    pub fn lstm_forward(&self, input: Tensor<3>, kernels: Kernels) -> Result<Tensor<3>> {
        self.networks.lstm_forward(input, kernels)
    }

    /// This bundle on `device`: the reference modules copied there, the packed networks (host
    /// memory) shared with `self`, not packed again. [`Kernels::Mib`] computes the time
    /// conditioning with the time MLPs of the device the bundle was loaded on.
    pub fn to_device(&self, device: &Device) -> Bundle {
        Bundle {
            meta: self.meta.clone(),
            schedule: self.schedule.clone(),
            networks: self.networks.to_device(device),
        }
    }

    /// The same bundle with its LSTM reading the packed gates in `order`, on both
    /// implementations ([`PositionLstm::with_gate_order`], then packed again). Only for proving
    /// that the golden tests detect a wrong gate layout; a loaded bundle is always in
    /// [`TORCH_GATE_ORDER`](crate::lstm::TORCH_GATE_ORDER). Fails with [`Error::Config`] when the
    /// bundle has no LSTM.
    pub fn with_lstm_gate_order(mut self, order: GateOrder) -> Result<Self> {
        self.networks = self.networks.with_lstm_gate_order(order)?;
        Ok(self)
    }
}

/// Bytes aligned to 256, for embedding a bundle with `include_bytes!` so that readers wanting
/// aligned tensor data (burn's burnpack, zero-copy loaders) can use it in place. Build one with
/// [`include_bundle!`](crate::include_bundle).
#[repr(C, align(256))]
pub struct Aligned256<T: ?Sized>(pub T);

/// Embeds a bundle file as a 256-byte aligned `&'static [u8]`.
///
/// ```ignore
/// static DEFAULT: &[u8] = mib_model::include_bundle!("../assets/default.mib.safetensors");
/// ```
#[macro_export]
macro_rules! include_bundle {
    ($path:expr) => {{
        static ALIGNED: &$crate::bundle::Aligned256<[u8]> =
            &$crate::bundle::Aligned256(*include_bytes!($path));
        &ALIGNED.0
    }};
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::nets::weights::{HostTensor, synthetic_tensors};
    use std::collections::HashMap;

    /// A small, valid bundle metadata document (3 joints).
    pub(crate) fn small_meta(with_lstm: bool) -> serde_json::Value {
        serde_json::json!({
            "format_version": 1,
            "unet": {"variant": "angles", "n_joints": 3, "window": 50, "time_emb_dim": 8,
                     "down_channels": [8, 16, 32], "kernel_size": 5, "residual": false},
            "lstm": if with_lstm {
                serde_json::json!({"n_joints": 3, "window": 50, "hidden": 4, "num_layers": 2,
                                   "residual": false})
            } else { serde_json::Value::Null },
            "schedule": {"kind": "linear", "steps": 20, "beta_start": 1e-4, "beta_end": 0.02},
            "skeleton": {"names": ["root", "a", "b"], "parents": [-1, 0, 1],
                         "offsets": [[0, 0, 0], [0, 1, 0], [0, 1, 0]]},
            "canonical": {"trajectory_joint": 0, "forward_axis": [0, 1, 0], "facing_frame": 9},
            "max_gap": 15,
            "provenance": {}
        })
    }

    /// Serialises synthetic weights for `meta` into safetensors bytes.
    pub(crate) fn small_bundle_bytes(meta: &serde_json::Value) -> Vec<u8> {
        bundle_bytes(meta, meta)
    }

    /// Synthetic weights for the networks of `tensors_for`, written with metadata `meta`.
    pub(crate) fn bundle_bytes(
        tensors_for: &serde_json::Value,
        meta: &serde_json::Value,
    ) -> Vec<u8> {
        let m: BundleMeta = serde_json::from_value(tensors_for.clone()).expect("valid meta");
        let mut shapes: Vec<(String, Vec<usize>)> = m
            .unet
            .tensor_shapes()
            .into_iter()
            .map(|(n, s)| (format!("unet.{n}"), s))
            .collect();
        if let Some(l) = &m.lstm {
            shapes.extend(
                l.tensor_shapes()
                    .into_iter()
                    .map(|(n, s)| (format!("lstm.{n}"), s)),
            );
        }
        encode(&synthetic_tensors(&shapes, 11, 0.2), meta)
    }

    pub(crate) fn encode(tensors: &[(String, HostTensor)], meta: &serde_json::Value) -> Vec<u8> {
        let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
            .iter()
            .map(|(n, t)| {
                (
                    n.clone(),
                    t.data.iter().flat_map(|v| v.to_le_bytes()).collect(),
                    t.shape.clone(),
                )
            })
            .collect();
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = bytes
            .iter()
            .map(|(n, b, s)| {
                (
                    n.clone(),
                    safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                        .expect("consistent view"),
                )
            })
            .collect();
        let md: HashMap<String, String> = [(BUNDLE_KEY.to_string(), meta.to_string())].into();
        safetensors::serialize(views, Some(md)).expect("serialisable")
    }

    #[test]
    fn a_small_bundle_loads_with_and_without_lstm() {
        let device = Backend::Flex.device();
        for with_lstm in [false, true] {
            let meta = small_meta(with_lstm);
            let b = Bundle::from_bytes(&small_bundle_bytes(&meta), &device).expect("loads");
            assert_eq!(b.lstm().is_some(), with_lstm);
            assert_eq!(b.schedule().steps(), 20);
            assert_eq!(b.unet().config().n_joints, 3);
        }
    }

    #[test]
    fn bad_bundles_give_errors_not_panics() {
        let device = Backend::Flex.device();
        let good = small_bundle_bytes(&small_meta(true));
        // Garbage and truncations.
        assert!(matches!(
            Bundle::from_bytes(b"not a bundle", &device),
            Err(Error::Safetensors(_))
        ));
        for cut in [0, 7, 8, 100, good.len() / 2, good.len() - 1] {
            assert!(
                Bundle::from_bytes(&good[..cut], &device).is_err(),
                "cut {cut}"
            );
        }
        // Byte flips in the header never panic.
        for i in (0..200.min(good.len())).step_by(3) {
            let mut b = good.clone();
            b[i] ^= 0x5a;
            let _ = Bundle::from_bytes(&b, &device);
        }
        // Tensors for an LSTM the metadata does not declare are unused.
        let e = Bundle::from_bytes(
            &bundle_bytes(&small_meta(true), &small_meta(false)),
            &device,
        )
        .expect_err("unused tensors");
        assert!(matches!(&e, Error::UnusedTensors { .. }), "{e}");
        assert!(
            e.to_string()
                .contains("lstm.temporal_processing.weight_ih_l0"),
            "{e}"
        );
        // Metadata errors name the field.
        let mut meta = small_meta(false);
        meta["unet"]["variant"] = "sideways".into();
        let e = BundleMeta::from_json(&meta.to_string()).expect_err("unknown variant");
        assert!(e.to_string().contains("sideways"), "{e}");
        let mut meta = small_meta(false);
        meta["unet"]["dilation"] = 2.into();
        let e = BundleMeta::from_json(&meta.to_string()).expect_err("unknown field");
        assert!(e.to_string().contains("dilation"), "{e}");
        // weights_convert's research networks are named as such.
        for (key, value) in [("arch", "transformer"), ("objective", "regress")] {
            let mut meta = small_meta(false);
            meta["unet"][key] = value.into();
            let e = BundleMeta::from_json(&meta.to_string()).expect_err("research network");
            assert!(
                e.to_string()
                    .contains(&format!("research `{value}` network")),
                "{e}"
            );
        }
        let mut meta = small_meta(false);
        meta["format_version"] = 2.into();
        assert!(BundleMeta::from_json(&meta.to_string()).is_err());
        let mut meta = small_meta(false);
        meta["skeleton"]["parents"] = serde_json::json!([-1, 2, 0]);
        let e = BundleMeta::from_json(&meta.to_string()).expect_err("bad parents");
        assert!(e.to_string().contains("parents[1]"), "{e}");
        // No metadata at all.
        let empty = safetensors::serialize(
            Vec::<(&str, safetensors::tensor::TensorView<'_>)>::new(),
            None,
        )
        .expect("serialisable");
        let e = Bundle::from_bytes(&empty, &device).expect_err("no metadata");
        assert!(matches!(e, Error::MissingMetadata { .. }), "{e}");
    }

    #[test]
    fn hostile_sizes_are_errors_not_panics_or_huge_allocations() {
        // Each would overflow a size computation (a panic) or allocate without bound.
        type Edit = fn(&mut serde_json::Value);
        let edits: [(&str, Edit); 9] = [
            ("schedule.steps", |m| {
                m["schedule"]["steps"] = 1_000_000_000_000_000u64.into()
            }),
            ("schedule.steps", |m| {
                m["schedule"]["steps"] = u64::MAX.into()
            }),
            ("unet.n_joints", |m| {
                m["unet"]["n_joints"] = (1u64 << 62).into()
            }),
            ("unet.window", |m| m["unet"]["window"] = u64::MAX.into()),
            ("unet.kernel_size", |m| {
                m["unet"]["kernel_size"] = ((1u64 << 63) + 1).into()
            }),
            ("unet.down_channels", |m| {
                m["unet"]["down_channels"] = serde_json::json!([8, 1u64 << 63]);
            }),
            ("lstm.hidden", |m| m["lstm"]["hidden"] = (1u64 << 62).into()),
            ("lstm.num_layers", |m| {
                m["lstm"]["num_layers"] = 1_000_000_000_000u64.into()
            }),
            ("skeleton.offsets[1]", |m| {
                m["skeleton"]["offsets"][1] = serde_json::json!([1e39, 0, 0]);
            }),
        ];
        let device = Backend::Flex.device();
        for (field, edit) in edits {
            let mut meta = small_meta(true);
            edit(&mut meta);
            let e = BundleMeta::from_json(&meta.to_string()).expect_err(field);
            assert!(e.to_string().contains(field), "{field}: {e}");
            // Without a skeleton or statistics to disagree with first, the same.
            if !field.starts_with("skeleton") {
                for drop in ["skeleton", "stats"] {
                    if let Some(o) = meta.as_object_mut() {
                        o.remove(drop);
                    }
                }
            }
            let bytes = bundle_bytes(&small_meta(true), &meta);
            assert!(BundleMeta::from_bundle_bytes(&bytes).is_err(), "{field}");
            assert!(Bundle::from_bytes(&bytes, &device).is_err(), "{field}");
        }
    }

    #[test]
    fn f16_tensors_are_upcast() {
        let device = Backend::Flex.device();
        let vals = [1.5f32, -0.25, 65504.0];
        let raw: Vec<u8> = vals
            .iter()
            .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
            .collect();
        let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F16, vec![3], &raw)
            .expect("view");
        let bytes = safetensors::serialize([("x", view)], None).expect("serialise");
        let mut w = Weights::from_bytes(&bytes, &device).expect("parses");
        assert_eq!(w.take("x", &[3]).expect("present").data, vals.to_vec());
    }

    #[test]
    fn the_alignment_wrapper_aligns() {
        static A: &Aligned256<[u8]> = &Aligned256(*b"abc");
        assert_eq!((&A.0 as *const [u8] as *const u8 as usize) % 256, 0);
        assert_eq!(&A.0, b"abc");
    }
}
