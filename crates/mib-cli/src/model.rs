//! Loading a model for `fill` and `eval`: the embedded default or a bundle file, and the sampler
//! options from the command line.

use anyhow::{Context, Result, bail};
use mib_model::{Backend, FillOptions, Inbetweener, Kernels, RootSource, SamplerKind};
use std::path::Path;

/// The model named on the command line, or the embedded default.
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

/// Fill options from the command-line strings.
pub fn options(
    sampler: &str,
    steps: usize,
    seed: u64,
    root: Option<&str>,
    backend: &str,
    kernels: &str,
    model: &Inbetweener,
) -> Result<FillOptions> {
    let sampler = match sampler {
        "ddpm" => SamplerKind::Ddpm,
        "ddim" => {
            let total = model.meta().schedule.steps;
            if steps == 0 || steps > total {
                bail!("--steps {steps}: DDIM needs 1 to {total} steps (the model's schedule)");
            }
            SamplerKind::Ddim { steps }
        }
        other => bail!("unknown sampler '{other}' (ddim, ddpm)"),
    };
    let root = match root {
        None => RootSource::Auto,
        Some("lstm") => {
            if !model.has_lstm() {
                bail!("--root lstm: this model bundle has no position LSTM (use --root interp)");
            }
            RootSource::Lstm
        }
        Some("interp") => RootSource::Interpolation,
        Some(other) => bail!("unknown root source '{other}' (lstm, interp)"),
    };
    let backend: Backend = backend.parse().map_err(anyhow::Error::msg)?;
    let kernels: Kernels = kernels.parse().map_err(anyhow::Error::msg)?;
    Ok(FillOptions {
        sampler,
        seed,
        root,
        backend,
        kernels,
        ..FillOptions::default()
    })
}

/// Short description of the sampler for summaries.
pub fn sampler_name(opts: &FillOptions, model: &Inbetweener) -> (String, usize) {
    match opts.sampler {
        SamplerKind::Ddpm => ("ddpm".into(), model.meta().schedule.steps),
        SamplerKind::Ddim { steps } => ("ddim".into(), steps),
        other => (format!("{other:?}").to_lowercase(), 0),
    }
}
