//! The reference networks on burn's ops, layer by layer as the PyTorch module tree describes
//! them ([`unet`], [`lstm`], [`time_embedding`]), and their loading from PyTorch's tensors
//! ([`weights`]).

pub mod lstm;
pub mod time_embedding;
pub mod unet;
pub mod weights;
