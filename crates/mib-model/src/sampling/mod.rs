//! Sampling: the diffusion schedule ([`schedule`]) and the DDPM and DDIM samplers
//! ([`sampler`]), which draw their noise from [`crate::rng`].

pub mod sampler;
pub mod schedule;
