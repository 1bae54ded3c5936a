//! The fill engine: the [`Inbetweener`](inbetweener::Inbetweener) API, its options
//! ([`options`]) and the [`Target`](target::Target) it fills, the plan of a fill's windows (`plan.rs`), one batch of windows through the
//! networks (`window_batch.rs`), fills of other skeletons and rates ([`character`]), transitions
//! between clips ([`transition`]), the gain check ([`gain_check`]) and the embedded default
//! model ([`default_model`]).

pub mod character;
pub mod default_model;
pub mod gain_check;
pub mod inbetweener;
pub mod options;
pub(crate) mod plan;
pub mod target;
pub mod transition;
pub(crate) mod window_batch;
