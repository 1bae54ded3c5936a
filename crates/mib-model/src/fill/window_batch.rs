//! One batch of model windows, from motion to motion: each window is cut from the
//! interpolated clip and canonicalised exactly as `mib export` prepared the training windows
//! (FORMATS.md §1); the trajectory joint's translation on generated frames comes from the
//! position LSTM or from interpolation ([`RootSource`]); the UNet's input is assembled
//! (FORMATS.md "Input assembly") and sampled from seeded noise with known frames written back
//! after every step; the generated rotations are read back by Gram–Schmidt (unit quaternions by
//! construction) and the window is de-canonicalised.
//!
//! Tensors are channels-first `[B, C, N]`; on the host, element `(b, c, f)` is at
//! `(b·C + c)·N + f`.

use burn::tensor::{Tensor, TensorData};
use glam::DVec3;
use mib_core::rotation::{ortho6d_to_quat, quat_to_ortho6d};
use mib_core::window::{ResolvedCanonical, Rigid, apply_to_trajectory, canonicalize};
use mib_core::{KnownFrames, Motion, Skeleton, baseline};

use crate::error::Result;
use crate::fill::options::{FillOptions, RootSource};
use crate::fill::plan::Job;
use crate::model::bundle::Bundle;
use crate::nets::unet::{Prediction, ResidualBase, UnetVariant, assemble_input};
use crate::nets::weights::to_host;
use crate::sampling::sampler::{self, Noise, Sampler};

/// What every batch of one fill shares.
pub(crate) struct BatchContext<'a> {
    pub(crate) bundle: &'a Bundle,
    pub(crate) skeleton: &'a Skeleton,
    pub(crate) canonical: &'a ResolvedCanonical,
    pub(crate) sampler: &'a dyn Sampler,
    pub(crate) opts: &'a FillOptions,
}

/// The canonical windows of a batch.
struct Windows {
    /// Each window, canonicalised (generated frames interpolated).
    wins: Vec<Motion>,
    /// Each window's interpolation between its known frames.
    interps: Vec<Motion>,
    /// The transform that canonicalised each window.
    transforms: Vec<Rigid>,
    /// The windows' masks end to end, `[B·N]`.
    known: KnownFrames,
}

impl BatchContext<'_> {
    /// Generates the windows of `jobs` from `base` (the clip with every generated frame
    /// interpolated) and `known` (its mask). Returns each window: all `N` frames, world space,
    /// generated frames filled. `progress(step, steps)` follows the sampler.
    pub(crate) fn run(
        &self,
        base: &Motion,
        known: &KnownFrames,
        jobs: &[Job],
        noise: &mut Noise,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Motion>> {
        let windows = self.windows(base, known, jobs)?;
        // A UNet that does not read the translations (every variant but `cond`) samples while
        // the position LSTM runs on a second core, when the rayon pool has one and this fill is
        // not already one of the pool's parallel tasks (`fill_many`); otherwise one after the
        // other. Either way the same bits.
        let independent = self.bundle.unet().config().variant != UnetVariant::Cond;
        let spare_core =
            rayon::current_num_threads() > 1 && rayon::current_thread_index().is_none();
        let (xs, (out, qi6)) = if independent && spare_core {
            std::thread::scope(|s| {
                let (bundle, opts) = (self.bundle, self.opts);
                let traj = self.canonical.trajectory_joint;
                let windows = &windows;
                let lstm = s.spawn(move || translations(bundle, opts, traj, windows));
                let sampled = self.sample_rotations(windows, &[], noise, progress);
                let xs = lstm
                    .join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
                Ok::<_, crate::error::Error>((xs?, sampled?))
            })?
        } else {
            let xs = self.translations(&windows)?;
            let sampled = self.sample_rotations(&windows, &xs, noise, progress)?;
            (xs, sampled)
        };
        Ok(self.decode(windows, &xs, &out, &qi6))
    }

    /// Cuts, canonicalises and interpolates the windows of `jobs`.
    fn windows(&self, base: &Motion, known: &KnownFrames, jobs: &[Job]) -> Result<Windows> {
        let n = self.bundle.unet().config().window;
        let b = jobs.len();
        let mut wins = Vec::with_capacity(b);
        let mut interps = Vec::with_capacity(b);
        let mut transforms = Vec::with_capacity(b);
        let mut masks = Vec::with_capacity(b);
        for job in jobs {
            let mut win = base.slice(job.start..job.start + n)?;
            let t = canonicalize(self.skeleton, &mut win, self.canonical)?;
            let wk = known.slice(job.start..job.start + n);
            interps.push(match self.bundle.unet().config().base {
                ResidualBase::Slerp => baseline::interpolate(&win, &wk)?,
                ResidualBase::Hermite => baseline::hermite(&win, &wk)?,
                ResidualBase::Hermite2 => {
                    baseline::hermite_with(&win, &wk, baseline::HermiteFalloff::Squared)?
                }
            });
            masks.push(wk);
            wins.push(win);
            transforms.push(t);
        }
        Ok(Windows {
            wins,
            interps,
            transforms,
            known: KnownFrames::concat(&masks),
        })
    }

    /// Translations `[b][frame·J + joint]`: interpolated, with the trajectory joint's generated
    /// frames from the position LSTM when it is used.
    fn translations(&self, w: &Windows) -> Result<Vec<Vec<DVec3>>> {
        translations(self.bundle, self.opts, self.canonical.trajectory_joint, w)
    }
}

/// [`BatchContext::translations`], on what it reads of the context (so that it can run on
/// another thread than the sampler).
fn translations(
    bundle: &Bundle,
    opts: &FillOptions,
    traj: usize,
    w: &Windows,
) -> Result<Vec<Vec<DVec3>>> {
    {
        let mut xs: Vec<Vec<DVec3>> = w
            .interps
            .iter()
            .map(|m| m.translations().to_vec())
            .collect();
        let use_lstm = match opts.root {
            RootSource::Interpolation => false,
            RootSource::Lstm | RootSource::Auto => bundle.lstm().is_some(),
        };
        let Some(lstm) = bundle.lstm().filter(|_| use_lstm) else {
            return Ok(xs);
        };
        let cfg = bundle.unet().config();
        let (n, j, b) = (cfg.window, cfg.n_joints, w.wins.len());
        let residual = lstm.config().residual;
        let mut input = vec![0f32; b * 3 * j * n];
        for (bi, (win, qi)) in w.wins.iter().zip(&w.interps).enumerate() {
            for f in 0..n {
                let known_f = w.known.is_known(bi * n + f);
                for k in 0..j {
                    let v = if known_f {
                        win.translation(f, k)
                    } else if residual {
                        qi.translation(f, k)
                    } else {
                        DVec3::ZERO
                    };
                    for d in 0..3 {
                        input[(bi * 3 * j + 3 * k + d) * n + f] = v[d] as f32;
                    }
                }
            }
        }
        let device = opts.backend.device();
        let input = Tensor::<3>::from_data(TensorData::new(input, [b, 3 * j, n]), &device);
        let out = to_host(bundle.lstm_forward(input.clone(), opts.kernels)?)?;
        let base_in = to_host(input)?;
        for (bi, x) in xs.iter_mut().enumerate() {
            for f in 0..n {
                if w.known.is_known(bi * n + f) {
                    continue;
                }
                let mut v = DVec3::ZERO;
                for d in 0..3 {
                    let idx = (bi * 3 * j + 3 * traj + d) * n + f;
                    let base_v = if residual { base_in.data[idx] } else { 0.0 };
                    v[d] = (base_v + out.data[idx]) as f64;
                }
                x[f * j + traj] = v;
            }
        }
        Ok(xs)
    }
}

impl BatchContext<'_> {
    /// Runs the sampler on the UNet; returns its final state `[B, J·6, N]` on the host and the
    /// interpolated rotations as ortho6D in the same layout. With `FillOptions::samples` = S
    /// above 1, the network runs on `S·B` windows (sample `s` of window `b` at row `s·B + b`,
    /// each with its own noise) and the state returned is the mean of each window's S final
    /// states.
    fn sample_rotations(
        &self,
        w: &Windows,
        xs: &[Vec<DVec3>],
        noise: &mut Noise,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let cfg = self.bundle.unet().config();
        let (n, j, b) = (cfg.window, cfg.n_joints, w.wins.len());
        let device = self.opts.backend.device();
        let c6 = 6 * j;
        let mut x0 = vec![0f32; b * c6 * n];
        let mut qi6 = vec![0f32; b * c6 * n];
        for bi in 0..b {
            for f in 0..n {
                for k in 0..j {
                    let q = quat_to_ortho6d(w.wins[bi].rotation(f, k));
                    let qi = quat_to_ortho6d(w.interps[bi].rotation(f, k));
                    for d in 0..6 {
                        let idx = (bi * c6 + 6 * k + d) * n + f;
                        qi6[idx] = qi[d] as f32;
                        x0[idx] = if cfg.residual {
                            // Known frames: Q_interp is Q itself, the residual exactly 0.
                            0.0
                        } else {
                            q[d] as f32
                        };
                    }
                }
            }
        }
        // The S samples of every window, laid out batch after batch.
        let samples = self.opts.samples;
        let rows = samples * b;
        let cond_pre = (cfg.variant == UnetVariant::Cond).then(|| {
            let mut v = vec![0f32; b * 3 * j * n];
            for (bi, x) in xs.iter().enumerate() {
                for f in 0..n {
                    for k in 0..j {
                        for d in 0..3 {
                            v[(bi * 3 * j + 3 * k + d) * n + f] = x[f * j + k][d] as f32;
                        }
                    }
                }
            }
            Tensor::<3>::from_data(
                TensorData::new(v.repeat(samples), [rows, 3 * j, n]),
                &device,
            )
        });
        let known = w.known.as_slice().repeat(samples);
        let cond_post = cfg.residual.then(|| {
            let mut v = Vec::with_capacity(rows * (c6 + 1) * n);
            for bi in 0..rows {
                let bi = bi % b;
                v.extend_from_slice(&qi6[bi * c6 * n..(bi + 1) * c6 * n]);
                v.extend(
                    known[bi * n..(bi + 1) * n]
                        .iter()
                        .map(|&k| if k { 1.0f32 } else { 0.0 }),
                );
            }
            Tensor::<3>::from_data(TensorData::new(v, [rows, c6 + 1, n]), &device)
        });

        let x0_t =
            Tensor::<3>::from_data(TensorData::new(x0.repeat(samples), [rows, c6, n]), &device);
        let known_t = sampler::known_mask(&known, [rows, c6, n], &device)?;
        let steps = self.sampler.timesteps().len();
        let kernels = self.opts.kernels;
        let gain = self.opts.residual_gain;
        let schedule = self.sampler.schedule();
        let mut denoise = |x: Tensor<3>, t: usize| {
            let input = assemble_input(cond_pre.as_ref(), x.clone(), cond_post.as_ref());
            let out = self
                .bundle
                .unet_forward(input, &vec![t as f32; rows], kernels);
            guide_toward_zero(out, x, cfg.prediction, schedule.alpha_bar()[t], gain)
        };
        let out = sampler::sample(
            self.sampler,
            cfg.prediction,
            &mut denoise,
            &x0_t,
            &known_t,
            noise,
            &mut |i, _| progress(i + 1, steps),
        )?;
        Ok((mean_of_samples(to_host(out)?.data, samples), qi6))
    }

    /// Writes the generated frames into the windows and undoes the canonicalisation.
    fn decode(&self, w: Windows, xs: &[Vec<DVec3>], out: &[f32], qi6: &[f32]) -> Vec<Motion> {
        let cfg = self.bundle.unet().config();
        let (n, j) = (cfg.window, cfg.n_joints);
        let c6 = 6 * j;
        let scale = cfg.residual_scale;
        let mut result = Vec::with_capacity(w.wins.len());
        for (bi, (mut win, t)) in w.wins.into_iter().zip(w.transforms).enumerate() {
            for f in 0..n {
                if w.known.is_known(bi * n + f) {
                    continue;
                }
                for k in 0..j {
                    let mut v = [0f64; 6];
                    for (d, vd) in v.iter_mut().enumerate() {
                        let idx = (bi * c6 + 6 * k + d) * n + f;
                        let x = out[idx] as f64;
                        *vd = if cfg.residual {
                            qi6[idx] as f64 + x / scale
                        } else {
                            x
                        };
                    }
                    win.rotations_mut()[f * j + k] = ortho6d_to_quat(v);
                    win.translations_mut()[f * j + k] = xs[bi][f * j + k];
                }
            }
            apply_to_trajectory(
                self.skeleton,
                &mut win,
                self.canonical.trajectory_joint,
                t.inverse(),
            );
            result.push(win);
        }
        result
    }
}

/// The mean of `samples` equal blocks of `states` laid end to end (one block per sample, each
/// `[B, C, N]`); `states` itself, bit for bit, for one sample.
fn mean_of_samples(states: Vec<f32>, samples: usize) -> Vec<f32> {
    if samples <= 1 {
        return states;
    }
    let block = states.len() / samples;
    let mut mean = states[..block].to_vec();
    for s in states.chunks_exact(block).skip(1) {
        for (m, x) in mean.iter_mut().zip(s) {
            *m += x;
        }
    }
    let inv = 1.0 / samples as f32;
    mean.iter_mut().for_each(|m| *m *= inv);
    mean
}

/// The network output `out` at state `x` (step with `ᾱ_t = alpha_bar`) with its predicted clean
/// residual `x̂_0` scaled by `gain`: a guidance toward `x̂_0 = 0`, the interpolation, which a
/// residual model's known frames already hold (`FillOptions::residual_gain`). `gain = 1` returns
/// `out` as it is.
fn guide_toward_zero(
    out: Tensor<3>,
    x: Tensor<3>,
    prediction: Prediction,
    alpha_bar: f64,
    gain: f32,
) -> Tensor<3> {
    if gain == 1.0 {
        return out;
    }
    match prediction {
        Prediction::X0 => out.mul_scalar(gain),
        Prediction::Epsilon => {
            // x̂_0 = (x − √(1−ᾱ) ε̂)/√ᾱ; scaled; back to ε̂ = (x − √ᾱ x̂_0')/√(1−ᾱ).
            let (a, s) = (alpha_bar.sqrt() as f32, (1.0 - alpha_bar).sqrt() as f32);
            let x0 = x.clone().sub(out.mul_scalar(s)).div_scalar(a);
            x.sub(x0.mul_scalar(gain * a)).div_scalar(s)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::model::bundle::tests::{small_bundle_bytes, small_meta};
    use crate::rng::Rng;
    use crate::sampling::sampler::SamplerKind;
    use glam::DQuat;

    /// A three-joint clip of the small test bundle's skeleton.
    fn clip(n: usize) -> Motion {
        let mut rot = Vec::new();
        let mut pos = Vec::new();
        for f in 0..n {
            let a = 0.07 * f as f64;
            rot.extend([
                DQuat::from_rotation_y(a),
                DQuat::from_rotation_x(0.4 * a.sin()),
                DQuat::from_rotation_z(0.3 * a.cos()),
            ]);
            pos.extend([
                DVec3::new(8.0 * a, 90.0, 2.0 * f as f64),
                DVec3::Y,
                DVec3::Y,
            ]);
        }
        Motion::new(3, 1.0 / 30.0, rot, pos).expect("valid")
    }

    /// S samples of a window in one batch give the mean of the S single samples drawn from the
    /// same noise (DDIM: the initial noise is all the noise there is).
    #[test]
    fn samples_are_the_mean_of_single_samples_from_the_same_noise() {
        let device = Backend::default().device();
        let bundle = Bundle::from_bytes(&small_bundle_bytes(&small_meta(false)), &device)
            .expect("valid bundle");
        let skeleton = bundle.meta().skeleton.clone().expect("skeleton");
        let canonical = bundle.meta().canonical.expect("canonical");
        let cfg = bundle.unet().config();
        let (n, c) = (cfg.window, 6 * cfg.n_joints);
        let m = clip(n);
        let known = KnownFrames::from_gaps(n, &[4..12, 30..40]).expect("valid");
        let base = baseline::interpolate(&m, &known).expect("interpolates");
        let jobs = [Job {
            start: 0,
            accept: 0..n,
        }];
        let mut rng = Rng::new(7);
        let noises: Vec<Vec<f32>> = (0..3).map(|_| rng.normals_f32(c * n)).collect();
        let sample = |inits: &[Vec<f32>]| {
            let opts = FillOptions {
                sampler: SamplerKind::Ddim { steps: 3 },
                samples: inits.len(),
                ..FillOptions::default()
            };
            let sampler = opts.sampler.build(bundle.schedule()).expect("sampler");
            let ctx = BatchContext {
                bundle: &bundle,
                skeleton: &skeleton,
                canonical: &canonical,
                sampler: sampler.as_ref(),
                opts: &opts,
            };
            let w = ctx.windows(&base, &known, &jobs).expect("windows");
            let init = TensorData::new(inits.concat(), [inits.len(), c, n]);
            let mut noise = Noise::Supplied {
                init: Tensor::<3>::from_data(init, &device),
                steps: Vec::new(),
            };
            let (out, _) = ctx
                .sample_rotations(&w, &[], &mut noise, &mut |_, _| {})
                .expect("samples");
            out
        };
        let singles: Vec<Vec<f32>> = noises
            .iter()
            .map(|z| sample(std::slice::from_ref(z)))
            .collect();
        let mean = sample(&noises);
        assert_eq!(mean.len(), c * n);
        assert_ne!(singles[0], singles[1], "the noise reaches the sample");
        for (i, &got) in mean.iter().enumerate() {
            let want = singles.iter().map(|s| s[i]).sum::<f32>() / 3.0;
            assert!(
                (got - want).abs() <= 1e-5 * (1.0 + want.abs()),
                "{i}: {got} vs {want}"
            );
        }
    }
}
