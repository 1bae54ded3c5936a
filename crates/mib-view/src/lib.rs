//! # mib-view
//!
//! A skeleton player for mib's in-betweens: it plays BVH clips with bones drawn as solid
//! octahedra and joints as spheres over a ground grid, colours the frames mib generated (from the
//! `OUT.bvh.mask.json` sidecar, `docs/FORMATS.md` §4) apart from kept keyframes, overlays a
//! reference clip with its per-frame position error, plots root trajectories, fills selected
//! ranges in a background thread (mib-core's baselines or mib-model's learned model), and renders
//! PNG, GIF and contact sheets without a window.
//!
//! The window ([`app`], eframe + egui) and headless output ([`headless`]) draw through the same
//! [`render::Renderer`] into an offscreen [`render::Target`]; [`scene`] turns [`track::Track`]s
//! into instance lists and has no GPU code, so its logic is tested without an adapter. Only the
//! body is drawn and framed: [`body`] decides from the clip which joints at the top of the
//! hierarchy are bookkeeping (Bandai's static `joint_Root` metres from the hips, …).
//!
//! Software rendering works on Mesa's lavapipe (`apt-get install mesa-vulkan-drivers`); without
//! any adapter, headless calls return [`Error::NoAdapter`].

pub mod app;
pub mod body;
mod error;
pub mod fill;
pub mod fixture;
pub mod headless;
pub mod render;
pub mod scene;
pub mod track;

pub use error::{Error, Result};
pub use track::Track;
