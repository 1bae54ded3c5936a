//! The diffusion noise schedule, in f64: the linear β schedule of Ho et al. 2020, "Denoising
//! Diffusion Probabilistic Models" (β from 1e-4 to 0.02 over 1000 steps), and the quantities the
//! samplers derive from it (FORMATS.md "Sampling").

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Kind of β schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum ScheduleKind {
    /// `betas = linspace(beta_start, beta_end, steps)`.
    #[default]
    Linear,
}

/// Parameters of a schedule as the bundle metadata stores them (`"schedule"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Kind of schedule.
    #[serde(default)]
    pub kind: ScheduleKind,
    /// Diffusion steps `T` (the report: 1000).
    pub steps: usize,
    /// First β (the report: 1e-4).
    pub beta_start: f64,
    /// Last β (the report: 0.02).
    pub beta_end: f64,
}

impl Default for ScheduleConfig {
    /// The report's schedule: linear, 1000 steps, 1e-4 → 0.02.
    fn default() -> Self {
        Self {
            kind: ScheduleKind::Linear,
            steps: 1000,
            beta_start: 1e-4,
            beta_end: 0.02,
        }
    }
}

/// `β_t`, `α_t = 1 − β_t` and `ᾱ_t = ∏_{s≤t} α_s` for `t = 0 … T−1`, in f64. Built only by
/// [`Schedule::new`], so the three always have `T ≥ 2` entries and agree.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    betas: Vec<f64>,
    alphas: Vec<f64>,
    alpha_bar: Vec<f64>,
}

impl Schedule {
    /// Builds the schedule; fails on fewer than 2 steps or βs outside `(0, 1)` or decreasing.
    pub fn new(config: &ScheduleConfig) -> Result<Self> {
        let ScheduleConfig {
            kind,
            steps,
            beta_start,
            beta_end,
        } = *config;
        let ok = |b: f64| b > 0.0 && b < 1.0;
        if steps < 2 || !ok(beta_start) || !ok(beta_end) || beta_end < beta_start {
            return Err(Error::Config {
                what: "schedule",
                message: format!(
                    "need steps ≥ 2 and 0 < beta_start ≤ beta_end < 1, got steps {steps}, \
                     beta_start {beta_start}, beta_end {beta_end}"
                ),
            });
        }
        let betas = match kind {
            ScheduleKind::Linear => linspace(beta_start, beta_end, steps),
        };
        let alphas: Vec<f64> = betas.iter().map(|b| 1.0 - b).collect();
        let mut alpha_bar = Vec::with_capacity(steps);
        let mut acc = 1.0;
        for a in &alphas {
            acc *= a;
            alpha_bar.push(acc);
        }
        Ok(Self {
            betas,
            alphas,
            alpha_bar,
        })
    }

    /// Number of diffusion steps `T`.
    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// `β_t` for `t = 0 … T−1`.
    pub fn betas(&self) -> &[f64] {
        &self.betas
    }

    /// `α_t = 1 − β_t`.
    pub fn alphas(&self) -> &[f64] {
        &self.alphas
    }

    /// `ᾱ_t`, the cumulative product of the `α`s.
    pub fn alpha_bar(&self) -> &[f64] {
        &self.alpha_bar
    }

    /// Posterior variance `β̃_t = β_t (1 − ᾱ_{t−1}) / (1 − ᾱ_t)` (Ho et al. eq. 7), for `t ≥ 1`.
    pub fn posterior_variance(&self, t: usize) -> f64 {
        if t == 0 {
            return 0.0;
        }
        self.betas[t] * (1.0 - self.alpha_bar[t - 1]) / (1.0 - self.alpha_bar[t])
    }
}

/// `torch.linspace(start, end, n)` in f64, with PyTorch's symmetric evaluation (the first half
/// counts up from `start`, the second half down from `end`), so the βs equal PyTorch's bit for
/// bit.
pub fn linspace(start: f64, end: f64, n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![start];
    }
    let step = (end - start) / (n - 1) as f64;
    let half = n / 2;
    (0..n)
        .map(|i| {
            if i < half {
                start + step * i as f64
            } else {
                end - step * (n - 1 - i) as f64
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_schedule() {
        let s = Schedule::new(&ScheduleConfig::default()).expect("valid");
        assert_eq!(s.steps(), 1000);
        assert_eq!(s.betas[0], 1e-4);
        assert_eq!(s.betas[999], 0.02);
        assert!((s.betas[500] - (1e-4 + 500.0 * (0.02 - 1e-4) / 999.0)).abs() < 1e-15);
        // ᾱ_T of the report's schedule is about 4.04e-5.
        assert!(
            (s.alpha_bar[999] - 4.036e-5).abs() < 3e-7,
            "{}",
            s.alpha_bar[999]
        );
        assert!(s.alpha_bar.windows(2).all(|w| w[1] < w[0]));
        let v = s.posterior_variance(1);
        assert!(v > 0.0 && v < s.betas[1]);
    }

    #[test]
    fn invalid_schedules_are_errors() {
        for (steps, a, b) in [
            (1, 1e-4, 0.02),
            (10, 0.0, 0.02),
            (10, 0.1, 0.01),
            (10, 1e-4, 1.0),
        ] {
            let c = ScheduleConfig {
                kind: ScheduleKind::Linear,
                steps,
                beta_start: a,
                beta_end: b,
            };
            assert!(Schedule::new(&c).is_err(), "{c:?}");
        }
    }
}
