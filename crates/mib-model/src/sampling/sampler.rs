//! Reverse-diffusion samplers behind one small trait, and the loop that runs them with known
//! frames written back after every step (FORMATS.md "Sampling").
//!
//! - [`Ddpm`]: ancestral sampling of Ho, Jain & Abbeel 2020, "Denoising Diffusion Probabilistic
//!   Models" (NeurIPS), eq. 11 with the posterior variance β̃_t — what the report runs, all `T`
//!   steps.
//! - [`Ddim`]: the deterministic (η = 0) sampler of Song, Meng & Ermon 2021, "Denoising Diffusion
//!   Implicit Models" (ICLR), eq. 12, on `S` evenly spaced steps.
//!
//! Coefficients are computed in f64 from the [`Schedule`] and applied to f32 tensors.

use std::fmt;
use std::str::FromStr;

use burn::tensor::{Bool, Device, Tensor, TensorData};

use crate::error::{Error, Result};
use crate::nets::unet::Prediction;
use crate::rng::Rng;
use crate::sampling::schedule::Schedule;

/// One reverse-diffusion algorithm.
pub trait Sampler {
    /// The schedule the sampler runs on.
    fn schedule(&self) -> &Schedule;

    /// The diffusion steps `t` the network is evaluated at, in the order the loop runs.
    fn timesteps(&self) -> &[usize];

    /// Whether loop iteration `i` consumes a fresh noise tensor.
    fn needs_noise(&self, i: usize) -> bool;

    /// One reverse step at loop iteration `i` (step `t = timesteps()[i]`): from the state `x`
    /// and the predicted noise `eps` to the next state. `z` is fresh noise when
    /// [`Sampler::needs_noise`] says so. Known frames are written back by the caller.
    ///
    /// # Panics
    /// If `i` is not an iteration of the loop (`i ≥ timesteps().len()`), or `x`, `eps` and `z`
    /// differ in shape; [`Sampler::step_checked`] returns an error for the first instead.
    fn step(&self, i: usize, x: Tensor<3>, eps: Tensor<3>, z: Option<Tensor<3>>) -> Tensor<3>;

    /// [`Sampler::step`], or an error when `i` is not an iteration of the loop or `eps` (`z`)
    /// differs from `x` in shape.
    fn step_checked(
        &self,
        i: usize,
        x: Tensor<3>,
        eps: Tensor<3>,
        z: Option<Tensor<3>>,
    ) -> Result<Tensor<3>> {
        let steps = self.timesteps().len();
        if i >= steps {
            return Err(Error::Config {
                what: "sampler",
                message: format!("iteration {i} of a {steps}-step loop"),
            });
        }
        let shape = x.dims();
        if eps.dims() != shape || z.as_ref().is_some_and(|z| z.dims() != shape) {
            return Err(Error::Config {
                what: "sampler",
                message: format!("the state is {shape:?}, the noise of another shape"),
            });
        }
        Ok(self.step(i, x, eps, z))
    }
}

/// Ancestral DDPM over every step `T−1 … 0`:
/// `mean = (x − β_t/√(1−ᾱ_t) ε̂)/√α_t`, `x = mean + √β̃_t z` for `t > 0`, `x = mean` at `t = 0`.
#[derive(Debug, Clone)]
pub struct Ddpm {
    schedule: Schedule,
    timesteps: Vec<usize>,
}

impl Ddpm {
    /// DDPM over all steps of `schedule`.
    pub fn new(schedule: Schedule) -> Self {
        let timesteps = (0..schedule.steps()).rev().collect();
        Self {
            schedule,
            timesteps,
        }
    }
}

impl Sampler for Ddpm {
    fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    fn timesteps(&self) -> &[usize] {
        &self.timesteps
    }

    fn needs_noise(&self, i: usize) -> bool {
        self.timesteps.get(i).is_some_and(|&t| t > 0)
    }

    fn step(&self, i: usize, x: Tensor<3>, eps: Tensor<3>, z: Option<Tensor<3>>) -> Tensor<3> {
        let t = self.timesteps[i];
        let s = &self.schedule;
        let c = s.betas()[t] / (1.0 - s.alpha_bar()[t]).sqrt();
        let mean = x
            .sub(eps.mul_scalar(c as f32))
            .div_scalar(s.alphas()[t].sqrt() as f32);
        match z {
            Some(z) if t > 0 => mean.add(z.mul_scalar(s.posterior_variance(t).sqrt() as f32)),
            _ => mean,
        }
    }
}

/// Deterministic DDIM (η = 0) on `S` steps `t_i = ⌊i T / S⌋`, `i = S−1 … 0`:
/// `x̂₀ = (x − √(1−ᾱ_t) ε̂)/√ᾱ_t`, `x = √ᾱ_prev x̂₀ + √(1−ᾱ_prev) ε̂`, `ᾱ_prev = 1` after the last.
#[derive(Debug, Clone)]
pub struct Ddim {
    schedule: Schedule,
    timesteps: Vec<usize>,
}

impl Ddim {
    /// DDIM with `steps` steps (1 ≤ `steps` ≤ `T`).
    pub fn new(schedule: Schedule, steps: usize) -> Result<Self> {
        let total = schedule.steps();
        if steps == 0 || steps > total {
            return Err(Error::Config {
                what: "sampler",
                message: format!("DDIM needs 1 to {total} steps, got {steps}"),
            });
        }
        Ok(Self {
            timesteps: ddim_timesteps(total, steps),
            schedule,
        })
    }
}

/// `t_i = ⌊i · total / steps⌋` for `i = steps−1 … 0`, the order the loop runs.
pub fn ddim_timesteps(total: usize, steps: usize) -> Vec<usize> {
    (0..steps).rev().map(|i| i * total / steps).collect()
}

impl Sampler for Ddim {
    fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    fn timesteps(&self) -> &[usize] {
        &self.timesteps
    }

    fn needs_noise(&self, _i: usize) -> bool {
        false
    }

    fn step(&self, i: usize, x: Tensor<3>, eps: Tensor<3>, _z: Option<Tensor<3>>) -> Tensor<3> {
        let ab = self.schedule.alpha_bar()[self.timesteps[i]];
        let ab_prev = self
            .timesteps
            .get(i + 1)
            .map_or(1.0, |&t| self.schedule.alpha_bar()[t]);
        let x0_hat = x
            .sub(eps.clone().mul_scalar((1.0 - ab).sqrt() as f32))
            .div_scalar(ab.sqrt() as f32);
        x0_hat
            .mul_scalar(ab_prev.sqrt() as f32)
            .add(eps.mul_scalar((1.0 - ab_prev).sqrt() as f32))
    }
}

/// Which sampler to run, as a user chooses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum SamplerKind {
    /// DDPM over all steps of the schedule (the report's sampler).
    Ddpm,
    /// DDIM (η = 0) with this many steps.
    Ddim {
        /// Network evaluations.
        steps: usize,
    },
}

/// DDIM steps of the default sampler: 5. On the val split (seed protocol, gaps 5/15/30) DDIM-5
/// scored better than DDIM-10, -20 and -50 on L2Q, L2P and NPSS of the raw model at every gap,
/// and on L2P and NPSS after the clean-up (L2Q within 0.3 % of DDIM-10), at a tenth of DDIM-50's
/// cost (BENCHMARKS.md, "Step count").
pub const DEFAULT_DDIM_STEPS: usize = 5;

impl Default for SamplerKind {
    /// DDIM with [`DEFAULT_DDIM_STEPS`] steps.
    fn default() -> Self {
        SamplerKind::Ddim {
            steps: DEFAULT_DDIM_STEPS,
        }
    }
}

impl SamplerKind {
    /// Builds the sampler on `schedule`.
    pub fn build(self, schedule: &Schedule) -> Result<Box<dyn Sampler + Send + Sync>> {
        Ok(match self {
            SamplerKind::Ddpm => Box::new(Ddpm::new(schedule.clone())),
            SamplerKind::Ddim { steps } => Box::new(Ddim::new(schedule.clone(), steps)?),
        })
    }

    /// The algorithm's name: `ddim` or `ddpm`.
    pub fn name(self) -> &'static str {
        match self {
            SamplerKind::Ddpm => "ddpm",
            SamplerKind::Ddim { .. } => "ddim",
        }
    }

    /// Network evaluations on a schedule of `schedule_steps` steps (DDPM runs all of them).
    pub fn steps(self, schedule_steps: usize) -> usize {
        match self {
            SamplerKind::Ddpm => schedule_steps,
            SamplerKind::Ddim { steps } => steps,
        }
    }

    /// DDIM with `steps` steps instead of its own; DDPM, which always runs every step of the
    /// schedule, is returned unchanged.
    pub fn with_steps(self, steps: usize) -> Self {
        match self {
            SamplerKind::Ddim { .. } => SamplerKind::Ddim { steps },
            SamplerKind::Ddpm => SamplerKind::Ddpm,
        }
    }
}

impl fmt::Display for SamplerKind {
    /// `ddpm`, or `ddim` followed by its steps (`ddim50`); [`FromStr`] reads it back.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SamplerKind::Ddpm => f.write_str("ddpm"),
            SamplerKind::Ddim { steps } => write!(f, "ddim{steps}"),
        }
    }
}

impl FromStr for SamplerKind {
    type Err = Error;

    /// `ddpm`, `ddim` (with [`DEFAULT_DDIM_STEPS`]) or `ddim` with a step count (`ddim50`,
    /// `ddim:50`).
    fn from_str(s: &str) -> Result<Self> {
        let lower = s.trim().to_ascii_lowercase();
        let bad = || Error::Config {
            what: "sampler",
            message: format!(
                "unknown sampler {s:?} (expected ddim, ddimN such as ddim50, or ddpm)"
            ),
        };
        match lower.as_str() {
            "ddpm" => Ok(SamplerKind::Ddpm),
            "ddim" => Ok(SamplerKind::default()),
            other => {
                let steps = other.strip_prefix("ddim").ok_or_else(bad)?;
                let steps = steps.strip_prefix(':').unwrap_or(steps);
                match steps.parse::<usize>() {
                    Ok(steps) if steps > 0 => Ok(SamplerKind::Ddim { steps }),
                    _ => Err(bad()),
                }
            }
        }
    }
}

/// Where the sampler's noise comes from.
#[derive(Debug)]
// One value per fill; boxing the supplied tensors would buy nothing.
#[allow(clippy::large_enum_variant)]
pub enum Noise {
    /// Drawn from the seeded generator, row-major over `[B, C, N]`: first the initial state,
    /// then one tensor per noisy step.
    Seeded(Rng),
    /// Supplied tensors (golden tests): the initial state and one tensor per noisy step, in the
    /// order the loop runs.
    Supplied {
        /// Initial noise `z_init`, `[B, C, N]`.
        init: Tensor<3>,
        /// Step noise, each `[B, C, N]`.
        steps: Vec<Tensor<3>>,
    },
}

impl Noise {
    /// Seeded noise.
    pub fn seeded(seed: u64) -> Self {
        Noise::Seeded(Rng::new(seed))
    }

    fn init(&mut self, shape: [usize; 3], device: &Device) -> Result<Tensor<3>> {
        match self {
            Noise::Seeded(rng) => Ok(normal_tensor(rng, shape, device)),
            Noise::Supplied { init, .. } => check_shape("initial noise", init.clone(), shape),
        }
    }

    fn step(&mut self, k: usize, shape: [usize; 3], device: &Device) -> Result<Tensor<3>> {
        match self {
            Noise::Seeded(rng) => Ok(normal_tensor(rng, shape, device)),
            Noise::Supplied { steps, .. } => match steps.get(k) {
                Some(z) => check_shape("step noise", z.clone(), shape),
                None => Err(Error::NoiseExhausted {
                    available: steps.len(),
                }),
            },
        }
    }
}

fn check_shape(what: &str, t: Tensor<3>, shape: [usize; 3]) -> Result<Tensor<3>> {
    if t.dims() == shape {
        Ok(t)
    } else {
        Err(Error::InputShape {
            what: what.to_string(),
            expected: shape.to_vec(),
            found: t.dims().to_vec(),
        })
    }
}

fn normal_tensor(rng: &mut Rng, shape: [usize; 3], device: &Device) -> Tensor<3> {
    let n = shape.iter().product();
    Tensor::from_data(TensorData::new(rng.normals_f32(n), shape), device)
}

/// Known frames written back: where `known` holds, `x0`; elsewhere `x`. Exact (a select, not
/// arithmetic).
pub fn write_back(x: Tensor<3>, x0: &Tensor<3>, known: &Tensor<3, Bool>) -> Tensor<3> {
    x.mask_where(known.clone(), x0.clone())
}

/// The known-frame mask `[B, N]` (true = known) as a boolean tensor broadcast to `[B, C, N]`.
pub fn known_mask(
    known: &[bool],
    [b, c, n]: [usize; 3],
    device: &Device,
) -> Result<Tensor<3, Bool>> {
    if known.len() != b * n {
        return Err(Error::InputShape {
            what: "known-frame mask".to_string(),
            expected: vec![b, n],
            found: vec![known.len()],
        });
    }
    let mut data = Vec::with_capacity(b * c * n);
    for bi in 0..b {
        let row = &known[bi * n..(bi + 1) * n];
        for _ in 0..c {
            data.extend_from_slice(row);
        }
    }
    Ok(Tensor::from_data(TensorData::new(data, [b, c, n]), device))
}

/// Runs `sampler` from noise to a sample.
///
/// `denoise(x_t, t)` returns the network output for the state `x_t` at step `t` (the caller
/// assembles the network input and conditioning); `prediction` says whether that output is ε̂ or
/// `x̂_0` (converted to ε̂ at the step's ᾱ_t). The initial state is noise on generated
/// frames and `x0` on known frames; after every step known frames are set to `x0` again.
/// `on_step(i, &x)` sees the state after iteration `i` (after write-back).
///
/// # Shapes
/// - `x0`: `[B, C, N]`, the clean values (only known frames are read)
/// - `known`: `[B, C, N]` from [`known_mask`]
/// - output: `[B, C, N]`
pub fn sample(
    sampler: &dyn Sampler,
    prediction: Prediction,
    denoise: &mut dyn FnMut(Tensor<3>, usize) -> Tensor<3>,
    x0: &Tensor<3>,
    known: &Tensor<3, Bool>,
    noise: &mut Noise,
    on_step: &mut dyn FnMut(usize, &Tensor<3>),
) -> Result<Tensor<3>> {
    let shape = x0.dims();
    if known.dims() != shape {
        return Err(Error::InputShape {
            what: "known-frame mask".to_string(),
            expected: shape.to_vec(),
            found: known.dims().to_vec(),
        });
    }
    let device = x0.device();
    let mut x = write_back(noise.init(shape, &device)?, x0, known);
    let mut k = 0;
    for (i, &t) in sampler.timesteps().iter().enumerate() {
        let out = denoise(x.clone(), t);
        let eps = prediction.to_epsilon(out, x.clone(), sampler.schedule().alpha_bar()[t]);
        let z = if sampler.needs_noise(i) {
            k += 1;
            Some(noise.step(k - 1, shape, &device)?)
        } else {
            None
        };
        x = write_back(sampler.step(i, x, eps, z), x0, known);
        on_step(i, &x);
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::nets::weights::to_host;
    use crate::sampling::schedule::ScheduleConfig;

    #[test]
    fn sampler_names_round_trip() {
        for k in [
            SamplerKind::Ddpm,
            SamplerKind::Ddim { steps: 50 },
            SamplerKind::Ddim { steps: 7 },
        ] {
            assert_eq!(k.to_string().parse::<SamplerKind>().expect("parses"), k);
        }
        assert_eq!(
            "ddim".parse::<SamplerKind>().expect("ddim"),
            SamplerKind::default()
        );
        assert_eq!(
            "DDIM:20".parse::<SamplerKind>().expect("ddim:20"),
            SamplerKind::Ddim { steps: 20 }
        );
        for bad in ["ddim0", "ddimx", "euler", ""] {
            assert!(bad.parse::<SamplerKind>().is_err(), "{bad:?}");
        }
        assert_eq!(SamplerKind::Ddpm.with_steps(5), SamplerKind::Ddpm);
        assert_eq!(SamplerKind::Ddpm.steps(1000), 1000);
    }

    fn schedule(steps: usize) -> Schedule {
        Schedule::new(&ScheduleConfig {
            steps,
            ..ScheduleConfig::default()
        })
        .expect("valid")
    }

    #[test]
    fn ddim_timesteps_follow_the_contract() {
        assert_eq!(ddim_timesteps(1000, 4), vec![750, 500, 250, 0]);
        assert_eq!(ddim_timesteps(20, 3), vec![13, 6, 0]);
        assert_eq!(ddim_timesteps(10, 10), (0..10).rev().collect::<Vec<_>>());
        assert!(Ddim::new(schedule(10), 0).is_err());
        assert!(Ddim::new(schedule(10), 11).is_err());
    }

    #[test]
    fn a_checked_step_refuses_an_iteration_past_the_loop_and_mismatched_noise() {
        let device = Backend::Flex.device();
        let ddim = Ddim::new(schedule(10), 4).expect("valid");
        let x = Tensor::<3>::ones([1, 2, 3], &device);
        let eps = Tensor::<3>::zeros([1, 2, 3], &device);
        let checked = ddim
            .step_checked(3, x.clone(), eps.clone(), None)
            .expect("the last iteration");
        let plain = to_host(ddim.step(3, x.clone(), eps.clone(), None)).expect("f32");
        assert_eq!(to_host(checked).expect("f32").data, plain.data);
        assert!(ddim.step_checked(4, x.clone(), eps.clone(), None).is_err());
        let other = Tensor::<3>::zeros([1, 2, 4], &device);
        assert!(
            ddim.step_checked(0, x.clone(), other.clone(), None)
                .is_err()
        );
        assert!(ddim.step_checked(0, x, eps, Some(other)).is_err());
    }

    #[test]
    fn ddpm_consumes_noise_on_every_step_but_the_last() {
        let d = Ddpm::new(schedule(5));
        assert_eq!(d.timesteps(), &[4, 3, 2, 1, 0]);
        let noisy: Vec<bool> = (0..5).map(|i| d.needs_noise(i)).collect();
        assert_eq!(noisy, [true, true, true, true, false]);
    }

    /// With a perfect noise predictor (ε̂ = the true ε of x = √ᾱ x0 + √(1−ᾱ) ε), DDIM returns x0.
    #[test]
    fn ddim_recovers_x0_from_an_oracle() {
        let device = Backend::Flex.device();
        let s = schedule(100);
        let ddim = Ddim::new(s.clone(), 10).expect("valid");
        let target: Vec<f32> = (0..2 * 3 * 4).map(|i| (i as f32 * 0.37).sin()).collect();
        let x0 = Tensor::<3>::from_data(TensorData::new(target.clone(), [2, 3, 4]), &device);
        let known = known_mask(&[false; 8], [2, 3, 4], &device).expect("shape");
        let sched = s.clone();
        let x0c = x0.clone();
        let mut oracle = |x: Tensor<3>, t: usize| {
            let ab = sched.alpha_bar()[t];
            x.sub(x0c.clone().mul_scalar(ab.sqrt() as f32))
                .div_scalar((1.0 - ab).sqrt() as f32)
        };
        let zero = Tensor::<3>::zeros([2, 3, 4], &device);
        let out = sample(
            &ddim,
            Prediction::Epsilon,
            &mut oracle,
            &zero,
            &known,
            &mut Noise::seeded(1),
            &mut |_, _| {},
        )
        .expect("runs");
        let got = to_host(out).expect("read");
        let worst = got
            .data
            .iter()
            .zip(&target)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "{worst}");
    }

    #[test]
    fn known_frames_are_written_back_exactly_and_seeds_repeat() {
        let device = Backend::Flex.device();
        let s = schedule(8);
        let ddpm = Ddpm::new(s);
        let shape = [1, 2, 5];
        let vals: Vec<f32> = vec![0.1, 0.2, 0.3, 0.4, 0.5, -1.0, -2.0, -3.0, -4.0, -5.0];
        let x0 = Tensor::<3>::from_data(TensorData::new(vals.clone(), shape), &device);
        let known = known_mask(&[true, false, false, true, true], shape, &device).expect("shape");
        let run = |seed| {
            let mut eps = |x: Tensor<3>, _t: usize| x.mul_scalar(0.1);
            let out = sample(
                &ddpm,
                Prediction::Epsilon,
                &mut eps,
                &x0,
                &known,
                &mut Noise::seeded(seed),
                &mut |_, _| {},
            )
            .expect("runs");
            to_host(out).expect("read").data
        };
        let a = run(5);
        for (f, (&g, &w)) in a.iter().zip(&vals).enumerate() {
            if [0, 3, 4].contains(&(f % 5)) {
                assert_eq!(g.to_bits(), w.to_bits(), "known element {f}");
            } else {
                assert!(g.is_finite());
            }
        }
        assert_eq!(a, run(5));
        assert_ne!(a, run(6));
    }

    #[test]
    fn supplied_noise_must_fit() {
        let device = Backend::Flex.device();
        let ddpm = Ddpm::new(schedule(3));
        let x0 = Tensor::<3>::zeros([1, 2, 3], &device);
        let known = known_mask(&[false; 3], [1, 2, 3], &device).expect("shape");
        let mut noise = Noise::Supplied {
            init: Tensor::zeros([1, 2, 3], &device),
            steps: vec![Tensor::zeros([1, 2, 3], &device)],
        };
        let e = sample(
            &ddpm,
            Prediction::Epsilon,
            &mut |x, _| x,
            &x0,
            &known,
            &mut noise,
            &mut |_, _| {},
        )
        .expect_err("two noisy steps, one tensor");
        assert!(matches!(e, Error::NoiseExhausted { available: 1 }), "{e}");
    }
}
