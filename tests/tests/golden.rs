//! Golden tests: mib-model against tensors written by the seeded PyTorch reference
//! (`weights_convert/golden.py`, FORMATS.md §3), on both burn backends.
//!
//! - UNet forward (`unet_angles`, `unet_cond`, `unet_residual`, `unet_long`, `unet_hermite`): the
//!   time embedding, every intermediate and the output within 1e-4 max abs, with mib's fused
//!   kernels and with burn's own ops.
//! - The Hermite residual bases (`unet_hermite`'s, and `base_hermite2` alone) within 1e-5.
//! - LSTM forward within 1e-4, and every wrong gate order detected.
//! - DDPM and DDIM with the supplied noise: the first step and the final sample within 1e-3.
//!
//! Run with `cargo test -p mib-tests --test golden -- --nocapture` to see every max difference.

use glam::DVec3;
use mib_core::baseline::HermiteFalloff;
use mib_core::rotation::{ortho6d_to_quat, quat_to_ortho6d};
use mib_core::{KnownFrames, Motion, baseline};
use mib_model::burn::tensor::Tensor;
use mib_model::lstm::{Gate, GateOrder, TORCH_GATE_ORDER};
use mib_model::sampler::{self, Noise, SamplerKind};
use mib_model::unet::assemble_input;
use mib_model::{Backend, Kernels, ResidualBase};
use mib_tests::{Golden, assert_close, compare, host};

const FORWARD_ATOL: f32 = 1e-4;
const SAMPLER_ATOL: f32 = 1e-3;

fn unet_case(name: &str) {
    let g = Golden::open(name);
    for backend in Backend::ALL {
        let device = backend.device();
        let bundle = g
            .bundle(&device)
            .unwrap_or_else(|e| panic!("{name}: bundle does not load: {e}"));
        let cfg = bundle.unet().config().clone();
        let input: Tensor<3> = g.tensor("input", &device);
        assert_eq!(input.dims()[1], cfg.in_channels(), "{name}: input channels");
        let t = g.host("t").data;
        for kernels in Kernels::ALL {
            let tr = bundle.unet_trace(input.clone(), &t, kernels);
            let mut checks: Vec<(String, mib_model::weights::HostTensor)> = vec![
                ("time_emb".into(), host(tr.time_emb)),
                ("conv0".into(), host(tr.conv0)),
            ];
            for (i, d) in tr.downs.into_iter().enumerate() {
                checks.push((format!("downs.{i}"), host(d)));
            }
            for (i, u) in tr.ups.into_iter().enumerate() {
                checks.push((format!("ups.{i}"), host(u)));
            }
            checks.push(("output_conv".into(), host(tr.output_conv)));
            checks.push(("output".into(), host(tr.output)));
            for (key, got) in &checks {
                let want = g.host(key);
                let d = assert_close(
                    &format!("{name}/{backend}/{kernels}/{key}"),
                    got,
                    &want,
                    FORWARD_ATOL,
                );
                eprintln!("{name:<14} {backend:<8} {kernels:<5} {key:<12} max abs diff {d:.3e}");
            }
        }
    }
}

#[test]
fn unet_angles_forward_matches_pytorch() {
    unet_case("unet_angles");
}

#[test]
fn unet_cond_forward_matches_pytorch() {
    unet_case("unet_cond");
}

#[test]
fn unet_residual_forward_matches_pytorch() {
    unet_case("unet_residual");
}

/// A UNet trained on the Hermite base: its config reads, its forward matches, and
/// `mib_core::baseline::hermite` gives the base the Python reference assembled its input from.
#[test]
fn unet_hermite_base_and_forward_match_pytorch() {
    unet_case("unet_hermite");
    let g = Golden::open("unet_hermite");
    let bundle = g
        .bundle(&Backend::Flex.device())
        .expect("unet_hermite loads");
    assert_eq!(bundle.unet().config().base, ResidualBase::Hermite);
    base_matches(&g, HermiteFalloff::Linear);
}

/// The `hermite2` base alone (its network's forward is `unet_hermite`'s): the share of the keys'
/// velocity falls with the square of the gap, and the golden masks have a 30-frame and a
/// 26-frame gap, where it differs from `hermite`.
#[test]
fn hermite2_base_matches_pytorch() {
    base_matches(&Golden::open("base_hermite2"), HermiteFalloff::Squared);
}

/// `mib_core::baseline::hermite_with` on `golden.q` and `golden.known` against `golden.base`.
fn base_matches(g: &Golden, falloff: HermiteFalloff) {
    let (q, known, want) = (g.host("q"), g.host("known"), g.host("base"));
    let [b, n, j, _] = q.shape[..] else {
        panic!("golden.q is [B, N, J, 6], got {:?}", q.shape)
    };
    let six = |t: &mib_model::weights::HostTensor, i: usize| -> [f64; 6] {
        std::array::from_fn(|d| t.data[6 * i + d] as f64)
    };
    let mut got = mib_model::weights::HostTensor {
        shape: want.shape.clone(),
        data: vec![0.0; want.data.len()],
    };
    for bi in 0..b {
        let rot = (0..n * j)
            .map(|i| ortho6d_to_quat(six(&q, bi * n * j + i)))
            .collect();
        let motion = Motion::new(j, 1.0 / 30.0, rot, vec![DVec3::ZERO; n * j]).expect("motion");
        let mask: Vec<bool> = known.data[bi * n..(bi + 1) * n]
            .iter()
            .map(|&k| k > 0.5)
            .collect();
        let out = baseline::hermite_with(&motion, &KnownFrames::from_mask(mask), falloff)
            .expect("hermite");
        for i in 0..n * j {
            let v = quat_to_ortho6d(out.rotations()[i]);
            for d in 0..6 {
                got.data[6 * (bi * n * j + i) + d] = v[d] as f32;
            }
        }
    }
    let d = assert_close(&format!("{}/base", g.name), &got, &want, 1e-5);
    eprintln!(
        "{} base (hermite_with, {falloff:?}) max abs diff {d:.3e}",
        g.name
    );
}

/// Model v2's shape: four levels over a 128-frame window. Also each window alone, which mib's
/// kernels run on their one-window (panel) path rather than the batch GEMM.
#[test]
fn unet_long_forward_matches_pytorch() {
    unet_case("unet_long");
    let g = Golden::open("unet_long");
    let want = g.host("output");
    let t = g.host("t").data;
    let per_item = want.data.len() / want.shape[0];
    for backend in Backend::ALL {
        let device = backend.device();
        let bundle = g.bundle(&device).expect("unet_long loads");
        let input: Tensor<3> = g.tensor("input", &device);
        for kernels in Kernels::ALL {
            for b in 0..want.shape[0] {
                let one = input.clone().slice([b..b + 1]);
                let tr = bundle.unet_trace(one, &t[b..b + 1], kernels);
                let item = mib_model::weights::HostTensor {
                    shape: vec![1, want.shape[1], want.shape[2]],
                    data: want.data[b * per_item..(b + 1) * per_item].to_vec(),
                };
                let d = assert_close(
                    &format!("unet_long/{backend}/{kernels}/window {b} alone/output"),
                    &host(tr.output),
                    &item,
                    FORWARD_ATOL,
                );
                eprintln!(
                    "unet_long      {backend:<8} {kernels:<5} window {b} alone max abs diff {d:.3e}"
                );
            }
        }
    }
}

#[test]
fn lstm_forward_matches_pytorch() {
    let g = Golden::open("lstm");
    for backend in Backend::ALL {
        let device = backend.device();
        let bundle = g.bundle(&device).expect("lstm fixture loads");
        for kernels in Kernels::ALL {
            let out = bundle
                .lstm_forward(g.tensor("input", &device), kernels)
                .expect("the lstm fixture has an LSTM");
            let d = assert_close(
                &format!("lstm/{backend}/{kernels}/output"),
                &host(out),
                &g.host("output"),
                FORWARD_ATOL,
            );
            eprintln!("lstm           {backend:<8} {kernels:<5} output       max abs diff {d:.3e}");
        }
    }
}

/// Every one of the 23 wrong gate orders loads and runs, and the golden comparison rejects it:
/// the test above would catch a gate-layout bug.
#[test]
fn every_wrong_lstm_gate_order_fails_the_golden_comparison() {
    let g = Golden::open("lstm");
    let device = Backend::Flex.device();
    let want = g.host("output");
    let gates = [Gate::Input, Gate::Forget, Gate::Cell, Gate::Output];
    let mut wrong = 0;
    for a in gates {
        for b in gates {
            for c in gates {
                for d in gates {
                    let Some(order) = GateOrder::new([a, b, c, d]) else {
                        continue;
                    };
                    if order == TORCH_GATE_ORDER {
                        continue;
                    }
                    let bundle = g
                        .bundle(&device)
                        .expect("lstm fixture loads")
                        .with_lstm_gate_order(order)
                        .expect("has an LSTM");
                    for kernels in Kernels::ALL {
                        let got = host(
                            bundle
                                .lstm_forward(g.tensor("input", &device), kernels)
                                .expect("has an LSTM"),
                        );
                        let cmp = compare(&got, &want).expect("same shape");
                        assert!(
                            cmp.max_abs > FORWARD_ATOL,
                            "gate order {:?} passes the golden comparison with {kernels} kernels \
                             ({cmp})",
                            order.gates()
                        );
                    }
                    wrong += 1;
                }
            }
        }
    }
    assert_eq!(wrong, 23);
}

fn sampler_case(name: &str, ddim: bool) {
    let g = Golden::open(name);
    for backend in Backend::ALL {
        let device = backend.device();
        let bundle = g.bundle(&device).expect("sampler fixture loads");
        let x0: Tensor<3> = g.tensor("x0", &device);
        let [b, c, n] = x0.dims();
        let known_frames: Vec<bool> = g.host("known").data.iter().map(|v| *v > 0.5).collect();
        assert_eq!(known_frames.len(), n);
        let known_bn: Vec<bool> = (0..b).flat_map(|_| known_frames.iter().copied()).collect();
        let known = sampler::known_mask(&known_bn, [b, c, n], &device).expect("mask fits");
        let pre: Option<Tensor<3>> = g.has("cond_pre").then(|| g.tensor("cond_pre", &device));
        let post: Option<Tensor<3>> = g.has("cond_post").then(|| g.tensor("cond_post", &device));
        let cfg = bundle.unet().config().clone();
        assert_eq!(
            pre.is_some(),
            cfg.cond_pre_channels() > 0,
            "{name}: cond_pre"
        );
        assert_eq!(
            post.is_some(),
            cfg.cond_post_channels() > 0,
            "{name}: cond_post"
        );
        let steps = if ddim {
            Vec::new()
        } else {
            let z: Tensor<4> = g.tensor("z_steps", &device);
            let s = z.dims()[0];
            (0..s)
                .map(|k| z.clone().narrow(0, k, 1).reshape([b, c, n]))
                .collect()
        };
        let mut noise = Noise::Supplied {
            init: g.tensor("z_init", &device),
            steps,
        };
        let kind = if ddim {
            let s = g.scalar_i64("ddim_steps");
            SamplerKind::Ddim {
                steps: usize::try_from(s).expect("positive step count"),
            }
        } else {
            SamplerKind::Ddpm
        };
        let sampler = kind.build(bundle.schedule()).expect("valid sampler");
        let mut denoise = |x: Tensor<3>, t: usize| {
            let input = assemble_input(pre.as_ref(), x, post.as_ref());
            bundle.unet_forward(input, &vec![t as f32; b], Kernels::default())
        };
        let mut first = None;
        let out = sampler::sample(
            sampler.as_ref(),
            cfg.prediction,
            &mut denoise,
            &x0,
            &known,
            &mut noise,
            &mut |i, x| {
                if i == 0 {
                    first = Some(x.clone());
                }
            },
        )
        .expect("sampling runs");
        let d1 = assert_close(
            &format!("{name}/{backend}/x_after_1"),
            &host(first.expect("at least one step")),
            &g.host("x_after_1"),
            SAMPLER_ATOL,
        );
        let d = assert_close(
            &format!("{name}/{backend}/final"),
            &host(out),
            &g.host("final"),
            SAMPLER_ATOL,
        );
        eprintln!("{name:<14} {backend:<8} x_after_1    max abs diff {d1:.3e}");
        eprintln!("{name:<14} {backend:<8} final        max abs diff {d:.3e}");
    }
}

#[test]
fn ddpm_with_supplied_noise_matches_pytorch() {
    sampler_case("sampler_ddpm", false);
}

#[test]
fn ddim_with_supplied_noise_matches_pytorch() {
    sampler_case("sampler_ddim", true);
}

/// The fixtures themselves carry what the tests assume: every UNet case's config matches its
/// input, and the golden bundles load strictly (no tensor besides `golden.*` left over).
#[test]
fn golden_bundles_are_complete() {
    let device = Backend::Flex.device();
    for name in [
        "unet_angles",
        "unet_cond",
        "unet_residual",
        "unet_long",
        "lstm",
        "sampler_ddpm",
        "sampler_ddim",
    ] {
        let g = Golden::open(name);
        g.bundle(&device).unwrap_or_else(|e| panic!("{name}: {e}"));
        // Without the `golden.*` allowance the same file is rejected, naming a case tensor.
        let e = mib_model::Bundle::from_bytes(g.bytes(), &device)
            .expect_err("golden tensors are not bundle tensors");
        assert!(e.to_string().contains("golden."), "{name}: {e}");
    }
}
