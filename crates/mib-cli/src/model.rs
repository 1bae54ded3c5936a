//! The model named on the command line (or the embedded default) and the fill options of the
//! shared model arguments.

use crate::cli::ModelArgs;
use anyhow::{Context, Result};
use mib_model::{FillOptions, GapPolicy, Inbetweener};
use std::path::Path;

/// The model named on the command line, or the embedded default, with its display name.
pub fn load(path: Option<&Path>) -> Result<(Inbetweener, String)> {
    match path {
        None => Ok((
            Inbetweener::default_model().context("the embedded default model")?,
            "default".to_string(),
        )),
        Some(p) => {
            let bytes =
                std::fs::read(p).with_context(|| format!("model bundle {}", p.display()))?;
            let m = Inbetweener::from_bytes(bytes)
                .with_context(|| format!("model bundle {}", p.display()))?;
            Ok((m, p.display().to_string()))
        }
    }
}

/// The fill options the model arguments ask for (the model checks them when it fills).
pub fn options(args: &ModelArgs) -> FillOptions {
    FillOptions {
        sampler: match args.steps {
            Some(steps) => args.sampler.with_steps(steps),
            None => args.sampler,
        },
        seed: args.seed,
        root: args.root,
        backend: args.backend,
        kernels: args.kernels,
        gaps: if args.any_gap {
            GapPolicy::Any
        } else {
            GapPolicy::Trained
        },
        ..FillOptions::default()
    }
}
