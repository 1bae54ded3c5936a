//! The one error type of mib-model. Every variant carries the context a user needs to act on it:
//! the tensor name, the expected and found shapes, the metadata field, the joint.

use std::path::PathBuf;

/// Result alias of mib-model.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong while loading a model bundle or filling a motion.
///
/// Nothing a user supplies (bundle bytes, motions, masks, options) panics; it ends here.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A bundle file could not be read.
    #[error("cannot read model bundle {}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error (printed in this error's message, not as its source).
        error: std::io::Error,
    },
    /// The bytes are not a valid safetensors file.
    #[error("not a safetensors file: {0}")]
    Safetensors(String),
    /// The safetensors header has no `__metadata__` entry under the expected key.
    #[error("no {key:?} metadata in the safetensors header (keys present: {found:?})")]
    MissingMetadata {
        /// The metadata key looked for (`mib_bundle`).
        key: String,
        /// The keys that are present.
        found: Vec<String>,
    },
    /// The metadata JSON is malformed or has an unexpected value.
    #[error("invalid {key:?} metadata: {message}")]
    Metadata {
        /// The metadata key (`mib_bundle`).
        key: String,
        /// What is wrong, naming the field.
        message: String,
    },
    /// A tensor the network needs is not in the bundle.
    #[error("tensor {name:?} is missing from the bundle (expected shape {expected:?})")]
    MissingTensor {
        /// Full tensor name, e.g. `unet.downs.0.conv1.weight`.
        name: String,
        /// The shape the network expects.
        expected: Vec<usize>,
    },
    /// A tensor has a different shape than the network's configuration implies.
    #[error("tensor {name:?} has shape {found:?}, the configuration expects {expected:?}")]
    TensorShape {
        /// Full tensor name.
        name: String,
        /// The shape the network expects.
        expected: Vec<usize>,
        /// The shape stored in the bundle.
        found: Vec<usize>,
    },
    /// A tensor has a dtype the loader does not accept (F32, F16 and BF16 are accepted).
    #[error("tensor {name:?} has dtype {dtype}, expected F32, F16 or BF16")]
    TensorDtype {
        /// Full tensor name.
        name: String,
        /// The stored dtype.
        dtype: String,
    },
    /// A tensor holds NaN or infinity.
    #[error("tensor {name:?} holds a non-finite value at flat index {index}")]
    NonFinite {
        /// Full tensor name.
        name: String,
        /// Flat index of the first non-finite element.
        index: usize,
    },
    /// The bundle holds tensors that no network uses.
    #[error("the bundle holds {} tensor(s) no network uses: {}", names.len(), names.join(", "))]
    UnusedTensors {
        /// Their names.
        names: Vec<String>,
    },
    /// A configuration value is impossible (zero channels, an unknown variant, ...).
    #[error("invalid {what} configuration: {message}")]
    Config {
        /// Which configuration (`unet`, `lstm`, `schedule`, `sampler`).
        what: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The caller's motion does not fit the model's skeleton.
    #[error("the motion's skeleton does not match the model's: {message}")]
    SkeletonMismatch {
        /// Which joints differ and how.
        message: String,
    },
    /// An input tensor or array has the wrong shape for the model.
    #[error("{what}: expected shape {expected:?}, found {found:?}")]
    InputShape {
        /// What the input is (`unet input`, `known-frame mask`, `noise`).
        what: String,
        /// The expected shape.
        expected: Vec<usize>,
        /// The shape given.
        found: Vec<usize>,
    },
    /// The known-frame mask or the fill options cannot be used with this motion.
    #[error("cannot fill: {0}")]
    Fill(String),
    /// A gap is longer than the model was trained for (under [`crate::GapPolicy::Trained`]; the
    /// default [`crate::GapPolicy::Long`] fills it in overlapping pieces).
    #[error("cannot fill: {message}")]
    GapTooLong {
        /// Which gap, how long, and the model's limit.
        message: String,
        /// The longest gap the model accepts, in the clip's frames.
        max_frames: usize,
    },
    /// Supplied noise ran out before the sampler finished.
    #[error("supplied noise has {available} step tensor(s), the sampler needs more")]
    NoiseExhausted {
        /// How many step tensors were supplied.
        available: usize,
    },
    /// A motion operation of mib-core failed (interpolation, canonicalisation, slicing).
    #[error(transparent)]
    Core(#[from] mib_core::Error),
    /// The tensor backend failed while reading a result back.
    #[error("tensor backend error: {0}")]
    Backend(String),
}

impl Error {
    /// Whether the error is the caller's input (a bad bundle, motion, mask or option) rather
    /// than a failure of the machine (the tensor backend), for exit codes: `mib` and `mib-view`
    /// exit with 2 on bad input and 1 otherwise.
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, Error::Backend(_) | Error::NoiseExhausted { .. })
    }
}
