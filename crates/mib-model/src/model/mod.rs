//! The loaded model: a bundle file and its metadata ([`bundle`]), and its networks — the
//! reference modules of `nets/` and their packed copies on the kernels of `fast/` — with the one
//! choice between them (`networks.rs`).

pub mod bundle;
pub(crate) mod networks;
