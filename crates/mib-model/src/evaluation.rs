//! Evaluating in-betweening methods with L2Q, L2P and NPSS (the LaFAN1 metrics of mib-core) on a
//! set of windows under an evaluation [`Protocol`]: the interpolation and zero-velocity
//! baselines and the model. `mib eval` is this module plus file discovery and printing.

use std::fmt;
use std::str::FromStr;

use mib_core::metrics::evaluated_frames;
use mib_core::{Metrics, MetricsAccumulator, Motion, PosStats, Protocol, Skeleton, baseline};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::inbetweener::{FillOptions, Inbetweener};

/// A method under evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Method {
    /// Linear interpolation of translations, slerp of rotations ([`baseline::interpolate`]).
    Interpolation,
    /// The last known frame held ([`baseline::zero_velocity`]).
    ZeroVelocity,
    /// The model, with the evaluation's [`FillOptions`].
    Model,
}

impl Method {
    /// The name used on command lines and in results: `interp`, `zerovel`, `model`.
    pub fn name(self) -> &'static str {
        match self {
            Method::Interpolation => "interp",
            Method::ZeroVelocity => "zerovel",
            Method::Model => "model",
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = Error;

    /// `interp` (or `interpolation`), `zerovel` (or `zero-velocity`), `model`.
    fn from_str(s: &str) -> Result<Self> {
        match s.trim() {
            "interp" | "interpolation" => Ok(Method::Interpolation),
            "zerovel" | "zero-velocity" => Ok(Method::ZeroVelocity),
            "model" => Ok(Method::Model),
            other => Err(Error::Config {
                what: "evaluation",
                message: format!("unknown method {other:?} (expected interp, zerovel or model)"),
            }),
        }
    }
}

/// The metrics of one method at one gap length.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalResult {
    /// The method's label: its name, and for the model its sampler and steps (`model-ddim50`).
    pub method: String,
    /// The gap (transition) length.
    pub gap: usize,
    /// L2Q, L2P and NPSS.
    #[serde(flatten)]
    pub metrics: Metrics,
}

/// What an evaluation compares on.
#[derive(Debug, Clone, Copy)]
pub struct Evaluation<'a> {
    /// The protocol: its cases (gaps, masks, cropped lengths).
    pub protocol: &'a Protocol,
    /// The windows' skeleton.
    pub skeleton: &'a Skeleton,
    /// L2P normalisation statistics for that skeleton.
    pub stats: &'a PosStats,
    /// The model and its options, for [`Method::Model`].
    pub model: Option<(&'a Inbetweener, &'a FillOptions)>,
}

impl Evaluation<'_> {
    /// Units of work [`Evaluation::run`] reports: one per window, method and case.
    pub fn work(&self, methods: &[Method], windows: usize) -> usize {
        self.protocol.cases.len() * methods.len() * windows
    }

    /// The label of a method's results (see [`EvalResult::method`]).
    pub fn label(&self, method: Method) -> String {
        match (method, self.model) {
            (Method::Model, Some((m, opts))) => {
                format!(
                    "model-{}{}",
                    opts.sampler.name(),
                    m.sampler_steps(opts.sampler)
                )
            }
            _ => method.name().to_string(),
        }
    }

    /// Evaluates every method on every case of the protocol over `windows` (canonical windows
    /// of the protocol's length), case by case in protocol order, methods in the order given.
    /// `progress` receives the units of work done so far (of [`Evaluation::work`]).
    pub fn run(
        &self,
        windows: &[Motion],
        methods: &[Method],
        progress: &mut dyn FnMut(usize),
    ) -> Result<Vec<EvalResult>> {
        if let Some((m, _)) = self.model {
            m.check_skeleton(self.skeleton)?;
        }
        let mut done = 0;
        let mut results = Vec::with_capacity(self.protocol.cases.len() * methods.len());
        for case in &self.protocol.cases {
            let frames = evaluated_frames(&case.known);
            let crops: Vec<Motion> = windows
                .iter()
                .map(|w| w.slice(0..case.frames))
                .collect::<mib_core::Result<_>>()?;
            for &method in methods {
                let preds: Vec<Motion> = match (method, self.model) {
                    (Method::Interpolation, _) => crops
                        .iter()
                        .map(|c| baseline::interpolate(c, &case.known))
                        .collect::<mib_core::Result<_>>()?,
                    (Method::ZeroVelocity, _) => crops
                        .iter()
                        .map(|c| baseline::zero_velocity(c, &case.known))
                        .collect::<mib_core::Result<_>>()?,
                    (Method::Model, Some((m, opts))) => {
                        let masks = vec![case.known.clone(); crops.len()];
                        let base = done;
                        m.fill_many(&crops, &masks, opts, &mut |n| progress(base + n))?
                    }
                    (Method::Model, None) => {
                        return Err(Error::Config {
                            what: "evaluation",
                            message: "the model method needs a model".into(),
                        });
                    }
                };
                progress(done);
                let mut acc = MetricsAccumulator::new();
                for (c, p) in crops.iter().zip(&preds) {
                    acc.add(self.skeleton, c, p, &frames, self.stats)?;
                    done += 1;
                    progress(done);
                }
                results.push(EvalResult {
                    method: self.label(method),
                    gap: case.gap,
                    metrics: acc.finish(),
                });
            }
        }
        Ok(results)
    }
}
