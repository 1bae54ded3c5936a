//! mib's CPU kernels, the fast path beside the reference networks ([`Kernels::Mib`]): the math
//! and the GEMM convolutions (`kernels.rs`), the panel convolutions for one window (`panel.rs`),
//! and the two networks packed onto them (`unet_packed.rs`, `lstm_packed.rs`), built from the
//! reference modules when a bundle loads.
//!
//! [`Kernels::Mib`]: crate::Kernels::Mib

pub(crate) mod kernels;
pub(crate) mod lstm_packed;
pub(crate) mod panel;
pub(crate) mod unet_packed;
