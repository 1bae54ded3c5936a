//! The one error type of mib-view's library: loading clips and masks, loading and running the
//! model, setting up the GPU, rendering and encoding pictures, each with the context (file,
//! frame, adapter) needed to act.

use std::path::PathBuf;

/// Errors returned by mib-view.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading or processing motion failed in mib-core (bad BVH, bad or mismatched mask sidecar,
    /// …).
    #[error(transparent)]
    Core(#[from] mib_core::Error),
    /// Loading or running the learned model failed in mib-model (bad bundle, skeleton mismatch).
    #[error("model: {0}")]
    Model(#[from] mib_model::Error),
    /// A file could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error (printed in this error's message, not as its source).
        error: std::io::Error,
    },
    /// No graphics adapter is available (no GPU and no software driver).
    #[error(
        "no graphics adapter found ({0}); install a Vulkan driver, e.g. Mesa's software \
         renderer lavapipe (`apt-get install mesa-vulkan-drivers`), or run on a machine with a GPU"
    )]
    NoAdapter(String),
    /// The adapter exists but a device could not be created or a GPU operation failed.
    #[error("GPU: {0}")]
    Gpu(String),
    /// Encoding or writing a PNG/GIF failed.
    #[error("{}: {message}", path.display())]
    Image {
        /// The output file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// An argument is outside its valid range (frame number, image size, …).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// Two clips that must agree do not (skeleton topology, frame count).
    #[error("mismatch: {0}")]
    Mismatch(String),
}

impl Error {
    /// Whether the error is the user's input (bad file or argument) rather than the machine's,
    /// so that `main` can exit with code 2.
    pub fn is_bad_input(&self) -> bool {
        match self {
            // A bad bundle or a motion the model cannot fill is the user's; a failing tensor
            // backend is the machine's.
            Error::Model(e) => e.is_bad_input(),
            Error::Core(_) | Error::Io { .. } | Error::InvalidArgument(_) | Error::Mismatch(_) => {
                true
            }
            Error::NoAdapter(_) | Error::Gpu(_) | Error::Image { .. } => false,
        }
    }
}

/// Result alias for mib-view.
pub type Result<T, E = Error> = std::result::Result<T, E>;
