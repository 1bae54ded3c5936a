//! Timing binary for `cargo xtask bench-vs-torch`: runs mib's networks and samplers on fixed,
//! seeded inputs and prints one JSON object per case on stdout (`case`, `backend`, `bundle`,
//! `times_ms`). The inputs mirror `weights_convert/bench_torch.py` exactly in shape and step
//! count, so the two sides time the same work. `--profile` instead times the phases of a DDIM
//! fill (input assembly, time conditioning, each layer kind of the UNet, sampler arithmetic, host
//! copies) with burn's ops, op by op, next to the same work on mib's fused kernels and the two
//! results' largest difference.
//!
//! ```text
//! bench_fill [--bundle PATH] [--backend flex|ndarray] [--kernels mib|burn] [--reps N] [--warmup N]
//!            [--cases forward_b1,forward_b16,lstm_b1,ddim50,fill_ddim50,fill_ddpm1000] [--profile]
//! ```
//! Threads: flex and ndarray run on rayon's global pool (`RAYON_NUM_THREADS`); ndarray's
//! matrixmultiply reads `MATMUL_NUM_THREADS`. The caller sets both.

use std::collections::BTreeMap;
use std::time::Instant;

use glam::{DQuat, DVec3};
use mib_core::{KnownFrames, Motion};
use mib_model::burn::tensor::activation::mish;
use mib_model::burn::tensor::{Bool, Device, Tensor, TensorData};
use mib_model::rng::Rng;
use mib_model::sampler::{self, Ddim, Noise, Sampler};
use mib_model::unet::{Block, SimpleUnet, TimeConditioning, assemble_input};
use mib_model::weights::to_host;
use mib_model::{Backend, Bundle, FillOptions, Inbetweener, Kernels, SamplerKind};

/// Window length, gap and gap start of every benchmark input (a centred 15-frame gap).
const WINDOW: usize = 50;
const GAP: usize = 15;
const GAP_START: usize = (WINDOW - GAP) / 2;
/// Diffusion step of the single-forward cases.
const FORWARD_T: f32 = 500.0;

struct Args {
    bundle: Option<String>,
    backend: Backend,
    kernels: Kernels,
    reps: usize,
    warmup: usize,
    cases: Vec<String>,
    profile: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        bundle: None,
        backend: Backend::Flex,
        kernels: Kernels::Mib,
        reps: 5,
        warmup: 1,
        cases: [
            "forward_b1",
            "forward_b16",
            "lstm_b1",
            "ddim50",
            "fill_ddim50",
        ]
        .map(String::from)
        .to_vec(),
        profile: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--bundle" => a.bundle = Some(value()?),
            "--backend" => a.backend = value()?.parse()?,
            "--kernels" => a.kernels = value()?.parse()?,
            "--reps" => a.reps = value()?.parse().map_err(|e| format!("--reps: {e}"))?,
            "--warmup" => a.warmup = value()?.parse().map_err(|e| format!("--warmup: {e}"))?,
            "--cases" => a.cases = value()?.split(',').map(String::from).collect(),
            "--profile" => a.profile = true,
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    Ok(a)
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("bench_fill: {e}");
            std::process::exit(2);
        }
    };
    if let Err(e) = run(&args) {
        eprintln!("bench_fill: {e}");
        std::process::exit(1);
    }
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let bytes: Vec<u8> = match &args.bundle {
        Some(p) => std::fs::read(p)?,
        None => mib_model::default_model::bytes().to_vec(),
    };
    let name = args.bundle.clone().unwrap_or_else(|| "default".into());
    let device = args.backend.device();
    let bundle = Bundle::from_bytes(&bytes, &device)?;
    if args.profile {
        return profile(&bundle, &device, args.reps.max(1));
    }
    let model = Inbetweener::from_bytes(bytes)?;
    let inputs = Inputs::new(&bundle, &device);
    for case in &args.cases {
        let mut f: Box<dyn FnMut() -> Result<(), Box<dyn std::error::Error>>> = match case.as_str()
        {
            "forward_b1" | "forward_b16" => {
                let b = if case == "forward_b1" { 1 } else { 16 };
                let x = inputs.unet_input(b, &device);
                let t = vec![FORWARD_T; b];
                let unet = &bundle.unet;
                let kernels = args.kernels;
                Box::new(move || {
                    to_host(unet.forward_kernels(x.clone(), &t, kernels))?;
                    Ok(())
                })
            }
            "lstm_b1" => {
                let Some(lstm) = &bundle.lstm else {
                    eprintln!("bench_fill: {name} has no LSTM; skipping lstm_b1");
                    continue;
                };
                let x = inputs.lstm_input.clone();
                Box::new(move || {
                    to_host(lstm.forward(x.clone()))?;
                    Ok(())
                })
            }
            "ddim50" => Box::new(|| {
                inputs.ddim(&bundle, 50, args.kernels)?;
                Ok(())
            }),
            "fill_ddim50" | "fill_ddpm1000" => {
                let sampler = if case == "fill_ddim50" {
                    SamplerKind::Ddim { steps: 50 }
                } else {
                    SamplerKind::Ddpm
                };
                let (motion, known) = window_motion(&model)?;
                let opts = FillOptions {
                    sampler,
                    seed: 7,
                    backend: args.backend,
                    kernels: args.kernels,
                    ..FillOptions::default()
                };
                let model = &model;
                Box::new(move || {
                    model.fill(&motion, &known, &opts)?;
                    Ok(())
                })
            }
            other => return Err(format!("unknown case {other:?}").into()),
        };
        for _ in 0..args.warmup {
            f()?;
        }
        let mut times = Vec::with_capacity(args.reps);
        for _ in 0..args.reps {
            let t0 = Instant::now();
            f()?;
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        let out = serde_json::json!({
            "side": "mib", "case": case, "backend": args.backend.name(),
            "kernels": args.kernels.name(), "bundle": name,
            "times_ms": times,
        });
        println!("{out}");
    }
    Ok(())
}

/// Seeded inputs of the network-level cases, the same shapes as `bench_torch.py`.
struct Inputs {
    /// Generated-frame residual target (zero on known frames), `[1, 6J, N]`.
    x0: Tensor<3>,
    /// Conditioning after `x_t` (interpolated 6D rotations and the known mask) or none.
    cond_post: Option<Tensor<3>>,
    /// Conditioning before `x_t` (translations, `cond` variant) or none.
    cond_pre: Option<Tensor<3>>,
    /// Known-frame mask broadcast to `[1, 6J, N]`.
    known: Tensor<3, Bool>,
    /// LSTM input `[1, 3J, N]`.
    lstm_input: Tensor<3>,
}

impl Inputs {
    fn new(bundle: &Bundle, device: &Device) -> Self {
        let cfg = bundle.unet.config();
        let j = cfg.n_joints;
        let c6 = cfg.x_channels();
        let known_frames: Vec<bool> = (0..WINDOW)
            .map(|f| !(GAP_START..GAP_START + GAP).contains(&f))
            .collect();
        let mut rng = Rng::new(11);
        let rand = |rng: &mut Rng, c: usize| {
            Tensor::<3>::from_data(
                TensorData::new(rng.normals_f32(c * WINDOW), [1, c, WINDOW]),
                device,
            )
        };
        let x0 = rand(&mut rng, c6).mul_scalar(0.1);
        let cond_post = cfg.residual.then(|| {
            let mut v = rng.normals_f32(c6 * WINDOW);
            v.extend(known_frames.iter().map(|&k| if k { 1.0f32 } else { 0.0 }));
            Tensor::<3>::from_data(TensorData::new(v, [1, c6 + 1, WINDOW]), device)
        });
        let cond_pre = (cfg.cond_pre_channels() > 0).then(|| rand(&mut rng, 3 * j));
        let known = sampler::known_mask(&known_frames, [1, c6, WINDOW], device)
            .expect("the mask has one entry per frame");
        let lstm_input = rand(&mut rng, 3 * j).mul_scalar(20.0);
        Self {
            x0,
            cond_post,
            cond_pre,
            known,
            lstm_input,
        }
    }

    /// A full UNet input `[b, C_in, N]` (x_t random, conditioning of the window repeated).
    fn unet_input(&self, b: usize, device: &Device) -> Tensor<3> {
        let c6 = self.x0.dims()[1];
        let x = Tensor::<3>::from_data(
            TensorData::new(Rng::new(12).normals_f32(b * c6 * WINDOW), [b, c6, WINDOW]),
            device,
        );
        let rep = |t: &Option<Tensor<3>>| t.as_ref().map(|t| t.clone().repeat_dim(0, b));
        assemble_input(
            rep(&self.cond_pre).as_ref(),
            x,
            rep(&self.cond_post).as_ref(),
        )
    }

    /// The network part of one fill: one LSTM forward, then DDIM with input assembly, the
    /// sampler arithmetic and write-back, then the result copied to the host.
    fn ddim(&self, bundle: &Bundle, steps: usize, kernels: Kernels) -> mib_model::Result<Vec<f32>> {
        if let Some(lstm) = &bundle.lstm {
            to_host(lstm.forward(self.lstm_input.clone()))?;
        }
        let ddim = Ddim::new(bundle.schedule.clone(), steps)?;
        let unet = &bundle.unet;
        let mut denoise = |x: Tensor<3>, t: usize| {
            let input = assemble_input(self.cond_pre.as_ref(), x, self.cond_post.as_ref());
            unet.forward_kernels(input, &[t as f32], kernels)
        };
        let out = sampler::sample(
            &ddim,
            unet.config().prediction,
            &mut denoise,
            &self.x0,
            &self.known,
            &mut Noise::seeded(3),
            &mut |_, _| {},
        )?;
        Ok(to_host(out)?.data)
    }
}

/// A 50-frame motion of the model's skeleton (slow swaying rotations, the trajectory joint
/// walking along X) with a centred 15-frame gap.
fn window_motion(model: &Inbetweener) -> Result<(Motion, KnownFrames), Box<dyn std::error::Error>> {
    let sk = model.skeleton();
    let j = sk.len();
    let mut rot = Vec::with_capacity(WINDOW * j);
    let mut tr = Vec::with_capacity(WINDOW * j);
    for f in 0..WINDOW {
        for k in 0..j {
            let a = 0.2 * ((f as f64) * 0.15 + k as f64).sin();
            rot.push(DQuat::from_rotation_y(a) * DQuat::from_rotation_x(0.5 * a));
            let off = sk.offsets()[k];
            tr.push(if sk.parents()[k].is_none() || k == 1 {
                off + DVec3::new(2.0 * f as f64, 0.0, 0.5 * (f as f64 * 0.1).sin())
            } else {
                off
            });
        }
    }
    let motion = Motion::new(j, 1.0 / 30.0, rot, tr)?;
    let known = KnownFrames::from_gaps(WINDOW, &[GAP_START..GAP_START + GAP])?;
    Ok((motion, known))
}

/// Accumulated wall time per phase name, in milliseconds.
#[derive(Default)]
struct Phases(BTreeMap<&'static str, f64>);

impl Phases {
    fn time<T>(&mut self, name: &'static str, f: impl FnOnce() -> T) -> T {
        let t0 = Instant::now();
        let out = f();
        *self.0.entry(name).or_default() += t0.elapsed().as_secs_f64() * 1e3;
        out
    }
}

/// A UNet block run op by op with burn's ops ([`Kernels::Burn`]), each op timed (the CPU
/// backends run eagerly, so each op's time is spent when it returns).
fn block_timed(
    p: &mut Phases,
    block: &Block,
    x: Tensor<3>,
    time: Tensor<3>,
    up: bool,
) -> Tensor<3> {
    let conv1 = if up {
        "conv1 (up)"
    } else {
        "conv1 (down, stride 2)"
    };
    let h = p.time(conv1, || block.conv1.forward(x));
    let h = p.time("mish", || mish(h));
    let h = p.time("batchnorm", || block.bnorm1.forward(h));
    let h = p.time("time add", || h.add(time));
    let h = p.time("conv2", || block.conv2.forward(h));
    let h = p.time("mish", || mish(h));
    let h = p.time("batchnorm", || block.bnorm2.forward(h));
    match &block.transform {
        Some(t) => p.time("conv_transpose", || t.forward(h)),
        None => h,
    }
}

/// The UNet forward of `SimpleUnet::run` (burn's ops), op by op and timed.
fn unet_timed(
    p: &mut Phases,
    unet: &SimpleUnet,
    x: Tensor<3>,
    cond: &TimeConditioning,
) -> Tensor<3> {
    let mut h = p.time("conv0", || unet.conv0.forward(x));
    let mut skips = Vec::new();
    for (block, time) in unet.downs.iter().zip(&cond.downs) {
        h = block_timed(p, block, h, time.clone(), false);
        skips.push(h.clone());
    }
    for (block, time) in unet.ups.iter().zip(&cond.ups) {
        let skip = skips.pop().unwrap_or_else(|| h.clone());
        let n = h.dims()[2].min(skip.dims()[2]);
        let joined = p.time("narrow+cat", || {
            Tensor::cat(vec![h.narrow(2, 0, n), skip.narrow(2, 0, n)], 1)
        });
        h = block_timed(p, block, joined, time.clone(), true);
    }
    let h = p.time("output conv 1x1", || unet.output.forward(h));
    p.time("output linear (+2 swaps)", || {
        unet.output_linear
            .forward(h.swap_dims(1, 2))
            .swap_dims(1, 2)
    })
}

/// `--profile`: the phases of `reps` DDIM-50 runs of the network part of a fill with burn's ops,
/// op by op, then the same work on mib's kernels (total only: they fuse those phases; profile
/// them with `perf`, see BENCHMARKS.md) and the two results' largest difference. Prints one JSON
/// object.
fn profile(
    bundle: &Bundle,
    device: &Device,
    reps: usize,
) -> Result<(), Box<dyn std::error::Error>> {
    let inputs = Inputs::new(bundle, device);
    let unet = &bundle.unet;
    let cfg = unet.config().clone();
    let ddim = Ddim::new(bundle.schedule.clone(), 50)?;
    let mut results = serde_json::Map::new();
    let mut p = Phases::default();
    let mut totals = Vec::new();
    let mut burn_out = Vec::new();
    for rep in 0..=reps {
        let mut ph = Phases::default();
        let t0 = Instant::now();
        if let Some(lstm) = &bundle.lstm {
            ph.time("lstm forward + host copy", || {
                to_host(lstm.forward_kernels(inputs.lstm_input.clone(), Kernels::Burn))
            })?;
        }
        let shape = inputs.x0.dims();
        let mut noise = Rng::new(3);
        let mut x = ph.time("sampler arithmetic + write-back", || {
            let z = Tensor::<3>::from_data(
                TensorData::new(noise.normals_f32(shape.iter().product()), shape),
                device,
            );
            sampler::write_back(z, &inputs.x0, &inputs.known)
        });
        for (i, &t) in ddim.timesteps().iter().enumerate() {
            let input = ph.time("input assembly (cat)", || {
                assemble_input(
                    inputs.cond_pre.as_ref(),
                    x.clone(),
                    inputs.cond_post.as_ref(),
                )
            });
            let cond = ph.time("time conditioning", || unet.condition(&[t as f32]));
            let out = unet_timed(&mut ph, unet, input, &cond);
            x = ph.time("sampler arithmetic + write-back", || {
                let eps = cfg
                    .prediction
                    .to_epsilon(out, x.clone(), ddim.schedule().alpha_bar[t]);
                sampler::write_back(ddim.step(i, x, eps, None), &inputs.x0, &inputs.known)
            });
        }
        let host = ph.time("host copy of the result", || to_host(x.clone()))?;
        let total = t0.elapsed().as_secs_f64() * 1e3;
        if rep > 0 {
            // rep 0 warms up
            totals.push(total);
            for (k, v) in ph.0 {
                *p.0.entry(k).or_default() += v / reps as f64;
            }
        }
        burn_out = host.data;
    }
    totals.sort_by(f64::total_cmp);
    results.insert(
        "burn".to_string(),
        serde_json::json!({
            "median_total_ms": totals[totals.len() / 2],
            "phases_ms_per_fill": p.0,
        }),
    );
    let mut mib_totals = Vec::new();
    let mut mib_out = Vec::new();
    for rep in 0..=reps {
        let t0 = Instant::now();
        mib_out = inputs.ddim(bundle, 50, Kernels::Mib)?;
        if rep > 0 {
            mib_totals.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    mib_totals.sort_by(f64::total_cmp);
    let d = mib_out
        .iter()
        .zip(&burn_out)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    results.insert(
        "mib".to_string(),
        serde_json::json!({
            "median_total_ms": mib_totals[mib_totals.len() / 2],
            "max_abs_diff_vs_burn_after_50_steps": d,
        }),
    );
    println!("{}", serde_json::Value::Object(results));
    Ok(())
}
