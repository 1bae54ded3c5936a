//! The fp32 throughput one core reaches on fused multiply-adds alone: 12 independent vector
//! accumulators (enough to cover the FMA latency of every current x86 and ARM core), the CPU's
//! widest vectors through macerator's run-time dispatch — the same dispatch mib's kernels use.
//! `BENCHMARKS.md` quotes the GFLOP/s of the networks against it, next to the nominal peak
//! (FMA units × lanes × 2 × clock) that `cargo xtask bench-vs-torch` prints.
//!
//! ```sh
//! cargo run --release -p mib-model --example fma_peak            # 5 runs of ~0.5 s each
//! ```

use std::time::Instant;

use macerator::{Scalar, Simd, Vector, WithSimd};

/// `iters` rounds of 12 FMAs on 12 accumulators; returns (lanes, a value that depends on every
/// accumulator, so the loop cannot be removed).
struct Fmas {
    iters: u64,
}

impl WithSimd for Fmas {
    type Output = (usize, f32);

    #[inline(always)]
    fn with_simd<S: Simd>(self) -> (usize, f32) {
        let b = 1.000_000_1f32.splat::<S>();
        let c = 1e-7f32.splat::<S>();
        let mut acc: [Vector<S, f32>; 12] = std::array::from_fn(|i| (i as f32).splat::<S>());
        for _ in 0..self.iters {
            for a in acc.iter_mut() {
                *a = a.mul_add(b, c);
            }
        }
        let sum = acc.iter().map(|a| a.reduce_add()).sum();
        (<f32 as Scalar>::lanes::<S>(), sum)
    }
}

fn main() {
    let iters = 200_000_000u64;
    let mut best = 0f64;
    for run in 1..=5 {
        let t0 = Instant::now();
        let (lanes, sink) = macerator::AutoArch::new().dispatch(Fmas { iters });
        let s = t0.elapsed().as_secs_f64();
        let gflops = iters as f64 * 12.0 * lanes as f64 * 2.0 / s / 1e9;
        best = best.max(gflops);
        println!("run {run}: {gflops:.1} GFLOP/s ({lanes} f32 lanes, {s:.3} s; {sink:e})");
    }
    println!("best: {best:.1} GFLOP/s on one core");
}
