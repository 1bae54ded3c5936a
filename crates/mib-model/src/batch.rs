//! [`Inbetweener::fill_many`]: fills many motions at once, batching the windows of all of them
//! through the network — the fast path for evaluating a model on thousands of windows.

use mib_core::{KnownFrames, Motion, baseline};

use crate::bundle::Bundle;
use crate::error::{Error, Result};
use crate::inbetweener::{FillOptions, Inbetweener, Job};
use crate::sampler::Noise;

impl Inbetweener {
    /// Fills every motion of `motions` (generated frames: those not known in the matching entry
    /// of `knowns`). Motions of exactly one model window whose first and last frames are known
    /// are batched together, `max_batch` windows per network call, each window generating all
    /// of its gaps at once; any other motion is filled on its own with
    /// [`Inbetweener::fill`]. Known frames come back bit for bit. `progress` receives the number
    /// of motions finished so far. The result depends on the seed and on how motions are
    /// grouped into batches, deterministically.
    pub fn fill_many(
        &self,
        motions: &[Motion],
        knowns: &[KnownFrames],
        opts: &FillOptions,
        progress: &mut dyn FnMut(usize),
    ) -> Result<Vec<Motion>> {
        if motions.len() != knowns.len() {
            return Err(Error::Fill(format!(
                "{} motions but {} masks",
                motions.len(),
                knowns.len()
            )));
        }
        let n = self.window();
        let batchable = |m: &Motion, k: &KnownFrames| {
            m.frames() == n && k.len() == n && k.is_known(0) && k.is_known(n - 1)
        };
        let mut out: Vec<Option<Motion>> = vec![None; motions.len()];
        let mut done = 0;
        // Motions that do not fit the batched path, one by one.
        for (i, (m, k)) in motions.iter().zip(knowns).enumerate() {
            if !batchable(m, k) {
                out[i] = Some(self.fill(m, k, opts)?);
                done += 1;
                progress(done);
            }
        }
        let batch: Vec<usize> = (0..motions.len())
            .filter(|&i| batchable(&motions[i], &knowns[i]))
            .collect();
        if !batch.is_empty() {
            // Check every input exactly as `fill` does before doing any work.
            for &i in &batch {
                self.check_input(&motions[i], &knowns[i], opts)?;
            }
            self.with_bundle(opts.backend, |bundle| {
                let sampler = opts.sampler.build(&bundle.schedule)?;
                let mut noise = Noise::seeded(opts.seed);
                for chunk in batch.chunks(opts.max_batch) {
                    let windows = self.fill_chunk(
                        bundle,
                        sampler.as_ref(),
                        motions,
                        knowns,
                        chunk,
                        opts,
                        &mut noise,
                    )?;
                    for (&i, w) in chunk.iter().zip(windows) {
                        out[i] = Some(w);
                        done += 1;
                    }
                    progress(done);
                }
                Ok(())
            })?;
        }
        out.into_iter()
            .map(|m| m.ok_or_else(|| Error::Fill("a motion was not filled".into())))
            .collect()
    }

    /// One batch of window-length motions, laid end to end so that the ordinary window
    /// machinery ([`Inbetweener::run_batch`]) sees one window per motion.
    #[allow(clippy::too_many_arguments)]
    fn fill_chunk(
        &self,
        bundle: &Bundle,
        sampler: &dyn crate::sampler::Sampler,
        motions: &[Motion],
        knowns: &[KnownFrames],
        chunk: &[usize],
        opts: &FillOptions,
        noise: &mut Noise,
    ) -> Result<Vec<Motion>> {
        let n = self.window();
        let j = motions[chunk[0]].joints();
        let mut rot = Vec::with_capacity(chunk.len() * n * j);
        let mut pos = Vec::with_capacity(chunk.len() * n * j);
        let mut mask = Vec::with_capacity(chunk.len() * n);
        let mut jobs = Vec::with_capacity(chunk.len());
        for (slot, &i) in chunk.iter().enumerate() {
            // Each window's gaps lie strictly inside it, so interpolating window by window is
            // the same as interpolating the concatenation.
            let interp = baseline::interpolate(&motions[i], &knowns[i])?;
            rot.extend_from_slice(interp.rotations());
            pos.extend_from_slice(interp.translations());
            mask.extend_from_slice(knowns[i].as_slice());
            jobs.push(Job {
                start: slot * n,
                accept: 0..n,
            });
        }
        let base = Motion::new(j, motions[chunk[0]].frame_time(), rot, pos)?;
        let windows = self.run_batch(
            bundle,
            sampler,
            &base,
            &mask,
            &jobs,
            opts,
            noise,
            &mut |_, _| {},
        )?;
        let mut result = Vec::with_capacity(chunk.len());
        for (&i, win) in chunk.iter().zip(&windows) {
            let (m, k) = (&motions[i], &knowns[i]);
            let mut filled = m.clone();
            for f in 0..n {
                if k.is_known(f) {
                    continue;
                }
                filled.copy_frame_from(f, win, f);
                for joint in 0..j {
                    let prev = filled.rotation(f - 1, joint);
                    let q = &mut filled.rotations_mut()[f * j + joint];
                    if prev.dot(*q) < 0.0 {
                        *q = -*q;
                    }
                }
            }
            result.push(filled);
        }
        Ok(result)
    }
}

#[cfg(test)]
mod tests {
    use crate::bundle::tests::{small_bundle_bytes, small_meta};
    use crate::{FillOptions, Inbetweener, SamplerKind};
    use glam::{DQuat, DVec3};
    use mib_core::{KnownFrames, Motion};

    fn window(n: usize, phase: f64) -> Motion {
        let mut rot = Vec::new();
        let mut pos = Vec::new();
        for f in 0..n {
            let a = phase + 0.05 * f as f64;
            rot.extend([
                DQuat::from_rotation_y(a),
                DQuat::from_rotation_x(0.3 * a.sin()),
                DQuat::from_rotation_z(0.2 * a.cos()),
            ]);
            pos.extend([
                DVec3::new(10.0 * a, 90.0, 3.0 * f as f64),
                DVec3::Y,
                DVec3::Y,
            ]);
        }
        Motion::new(3, 1.0 / 30.0, rot, pos).expect("valid")
    }

    #[test]
    fn fill_many_keeps_known_frames_and_fills_every_motion() {
        let inb = Inbetweener::from_bytes(small_bundle_bytes(&small_meta(true))).expect("bundle");
        let n = inb.window();
        let motions: Vec<Motion> = (0..5).map(|i| window(n, i as f64)).collect();
        let mut knowns: Vec<KnownFrames> = (0..4)
            .map(|i| KnownFrames::from_gaps(n, &[10 + i..20 + i]).expect("gap"))
            .collect();
        // One motion takes the unbatched path: its last frame is generated.
        knowns.push(KnownFrames::from_gaps(n, &[n - 5..n]).expect("gap"));
        let opts = FillOptions {
            sampler: SamplerKind::Ddim { steps: 3 },
            max_batch: 3,
            ..FillOptions::default()
        };
        let mut calls = Vec::new();
        let out = inb
            .fill_many(&motions, &knowns, &opts, &mut |d| calls.push(d))
            .expect("fills");
        assert_eq!(out.len(), 5);
        assert_eq!(calls.last(), Some(&5));
        for ((m, k), o) in motions.iter().zip(&knowns).zip(&out) {
            for f in 0..n {
                if k.is_known(f) {
                    assert_eq!(m.frame_rotations(f), o.frame_rotations(f));
                    assert_eq!(m.frame_translations(f), o.frame_translations(f));
                } else {
                    for q in o.frame_rotations(f) {
                        assert!((q.length() - 1.0).abs() < 1e-9);
                    }
                }
            }
            assert_ne!(m, o);
        }
        // Deterministic.
        let again = inb
            .fill_many(&motions, &knowns, &opts, &mut |_| {})
            .expect("fills");
        assert_eq!(out, again);
    }
}
