//! The library halves of `mib eval` ([`evaluation`]) and `mib export` ([`export`]).

pub mod evaluation;
pub mod export;
