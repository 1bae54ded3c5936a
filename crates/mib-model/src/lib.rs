//! mib-model: the networks of mib — the rotation denoiser [`SimpleUnet`] and the position model
//! [`PositionLstm`] of Arellano García's "Motion In-betweening using Diffusion Models" — in burn
//! 0.22 on its CPU backends, the DDPM and DDIM samplers, model bundles, and the
//! [`Inbetweener`] API that fills missing frames of a [`mib_core`] motion.
//!
//! The PyTorch reference in `weights_convert/` is the ground truth: tensor names are the PyTorch
//! state-dict names, the samplers implement `docs/FORMATS.md` "Sampling" exactly, and the golden
//! tests in `tests/` compare every layer and both samplers against tensors PyTorch wrote.
//!
//! # Layout surgery
//! PyTorch and burn store two things differently, and each difference is handled by one
//! function: matrices of `y = x Wᵀ` layers (Linear, LSTM) are PyTorch's `[out, in]` and burn's
//! `[in, out]`, converted by the one transpose of [`weights`] (applied at load time by
//! [`weights::Weights::transposed`], and undone once by the packed UNet for the per-frame Linear
//! its kernels read as `[out, in]`); the LSTM's four packed gates (PyTorch order i, f, g, o) are
//! located by [`lstm::GateOrder::blocks`], which both LSTM implementations read them through.
//! Everything else (Conv1d, ConvTranspose1d, BatchNorm) has the same layout in both.
//!
//! # Backends and kernels
//! [`Backend::Flex`] (default) and [`Backend::Ndarray`] are chosen at run time; burn 0.22 carries
//! the backend in the [`burn::tensor::Device`], so the networks are written once.
//!
//! The networks run on one of two implementations, [`Kernels`]: the reference modules
//! ([`SimpleUnet`], [`PositionLstm`]) on burn's own tensor ops, layer by layer as the module tree
//! describes them ([`Kernels::Burn`]), or mib's CPU kernels ([`Kernels::Mib`], the default):
//! copies of the same weights packed when a bundle loads — for one window, direct convolutions
//! on weights packed into output-channel panels, for batches one im2col copy and one GEMM per
//! convolution, both with bias, Mish, BatchNorm and the block's time term fused into the pass
//! that stores the output; the time conditioning cached per diffusion step; the LSTM's
//! recurrence on the host at the CPU's SIMD width. The choice is made in one place, [`Bundle::unet_forward`],
//! [`Bundle::unet_trace`] and [`Bundle::lstm_forward`] (the [`Inbetweener`] passes
//! [`FillOptions::kernels`] to them); the packed networks are internal. Both are held to the same
//! golden tolerances against PyTorch; on the default model mib's kernels make a DDIM-50 fill
//! about 3× faster than burn's ops and faster than PyTorch on the same CPU (`BENCHMARKS.md`).
//!
//! # Example
//! Fill a 15-frame gap of a clip with a model bundle (file I/O is the caller's: the API takes
//! bytes). The clip may be on any humanoid rig at any rate: [`Inbetweener::target`] decides
//! whether the model fills it directly or through a retarget, and every call after it takes
//! that [`Target`].
//! ```no_run
//! use mib_core::{BvhClip, KnownFrames};
//! use mib_model::{FillOptions, Inbetweener, SamplerKind};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let model = Inbetweener::from_bytes(std::fs::read("model.mib.safetensors")?)?;
//! let clip = BvhClip::parse(&std::fs::read("walk.bvh")?, "walk.bvh".as_ref())?;
//! let known = KnownFrames::from_gaps(clip.motion.frames(), &[40..55])?;
//! let target = model.target(&clip.skeleton, &clip.motion, &known)?;
//! let opts = FillOptions { sampler: SamplerKind::Ddim { steps: 50 }, seed: 7, ..FillOptions::default() };
//! model.check(&target, &clip.motion, &known, &opts)?;
//! let filled = model.fill(&target, &clip.motion, &known, &opts)?;
//! assert_eq!(filled.frame_rotations(0), clip.motion.frame_rotations(0)); // known: bit-identical
//! # Ok(())
//! # }
//! ```
//!
//! The networks can also be run directly:
//! ```no_run
//! use mib_model::{Backend, Bundle, Kernels};
//! use mib_model::burn::tensor::Tensor;
//!
//! # fn main() -> Result<(), mib_model::Error> {
//! let device = Backend::Flex.device();
//! let bundle = Bundle::from_file("model.mib.safetensors", &device)?;
//! let cfg = bundle.unet().config();
//! // Predict the noise of a batch of two windows at diffusion step 999, on mib's kernels.
//! let x = Tensor::<3>::zeros([2, cfg.in_channels(), cfg.window], &device);
//! let eps = bundle.unet_forward(x, &[999.0, 999.0], Kernels::Mib);
//! assert_eq!(eps.dims(), [2, cfg.x_channels(), cfg.window]);
//! # Ok(())
//! # }
//! ```
//!
//! # The embedded default model
//! [`Inbetweener::default_model`] loads the trained default bundle embedded in the crate with
//! [`include_bundle!`] (256-byte aligned); `MODEL_CARD.md` gives its provenance and measured
//! quality. The weights are trained on CC BY-NC 4.0 data: non-commercial use only.
//!
//! # Threads
//! An [`Inbetweener`] is shared by reference (`fill` takes `&self`) and fills run concurrently,
//! on one backend or several: a lock is held only to find a backend's networks, or to copy the
//! loaded ones there on its first use, never during a fill (`examples/concurrent_fills.rs`).

// Six rooms, each a folder, above the backends, the seeded noise and the one error type. From
// the bottom up: the reference networks (`nets`); mib's kernels (`fast`) and sampling beside
// each other; the loaded model (`model`); the fill engine (`fill`); evaluation and export
// (`eval`). The public modules keep their paths at the crate root (`mib_model::unet`,
// `mib_model::bundle`, …).
mod eval;
mod fast;
mod fill;
mod model;
mod nets;
mod sampling;

pub mod backend;
pub mod error;
pub mod rng;

pub use eval::{evaluation, export};
pub use fill::{character, default_model, gain_check, inbetweener, options, target, transition};
pub use model::bundle;
pub use nets::{lstm, time_embedding, unet, weights};
pub use sampling::{sampler, schedule};

pub use backend::Backend;
pub use bundle::{Bundle, BundleMeta};
pub use character::{Character, GapLimit};
pub use error::{Error, Result};
pub use evaluation::{
    EvalResult, Evaluation, HumanoidEvaluation, HumanoidResult, MappedClip, Method,
};
pub use export::{ExportSettings, ExportSummary, TrainingExport};
pub use fast::kernels::Kernels;
pub use gain_check::{GAIN_CANDIDATES, GainCheck};
pub use inbetweener::{Inbetweener, Progress};
pub use lstm::{LstmConfig, PositionLstm};
pub use options::{FillOptions, GapPolicy, HERMITE_ROTATION_SCALE, MAX_SAMPLES, RootSource};
pub use sampler::{DEFAULT_DDIM_STEPS, Ddim, Ddpm, Noise, Sampler, SamplerKind};
pub use schedule::{Schedule, ScheduleConfig};
pub use target::Target;
pub use transition::{Placement, RootPlacement, Transition, TransitionOptions};
pub use unet::{Prediction, ResidualBase, SimpleUnet, UnetConfig, UnetTrace, UnetVariant};

/// burn, re-exported so that users name the same `Tensor` and `Device` types.
pub use burn;
