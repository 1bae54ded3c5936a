//! Timing binary for `cargo xtask bench-vs-torch`: runs mib's networks and samplers on fixed,
//! seeded inputs and prints one JSON object per case on stdout (`case`, `backend`, `bundle`,
//! `times_ms`). The inputs mirror `weights_convert/bench_torch.py` exactly in shape and step
//! count, so the two sides time the same work. Everything runs through mib-model's public API
//! ([`Bundle::unet_forward`], [`Bundle::lstm_forward`], [`sampler::sample`],
//! [`Inbetweener::fill`]).
//!
//! `--check PATH` instead runs the UNet (`forward_b1`, `forward_b16`) and the LSTM (`lstm_b1`) on
//! the inputs stored by `bench_torch.py --dump PATH` on `--backend` with `--kernels` (the LSTM
//! too, unlike `lstm_b1`'s timing), and prints one JSON object per case with the largest
//! absolute difference from PyTorch's output (`vs_torch`) and from ONNX Runtime's (`vs_ort`,
//! null when the file has none), and the largest |PyTorch output| (`max_abs_torch`).
//!
//! `--profile` instead times the phases of the network part of a DDIM-50 fill that the public API
//! separates — the LSTM forward, input assembly, the UNet forwards, the sampler's arithmetic and
//! write-back, the host copy of the result — on each of [`Kernels::ALL`], and the largest
//! difference between the kernels' results. (It no longer times burn's ops layer by layer: that
//! needed a third copy of the UNet's forward pass. Profile inside a forward with `perf`, see
//! BENCHMARKS.md.)
//!
//! ```text
//! bench_fill [--bundle PATH] [--backend flex|ndarray] [--kernels mib|burn] [--reps N] [--warmup N]
//!            [--cases forward_b1,forward_b16,lstm_b1,ddim50,fill_ddim50,fill_ddpm1000] [--profile]
//!            [--check PATH]
//! ```
//! Threads: flex and ndarray run on rayon's global pool (`RAYON_NUM_THREADS`); ndarray's
//! matrixmultiply reads `MATMUL_NUM_THREADS`. The caller sets both.

use std::collections::BTreeMap;
use std::time::Instant;

use glam::{DQuat, DVec3};
use mib_core::{KnownFrames, Motion};
use mib_model::burn::tensor::{Bool, Device, Tensor, TensorData};
use mib_model::rng::Rng;
use mib_model::sampler::{self, Ddim, Noise};
use mib_model::unet::assemble_input;
use mib_model::weights::{HostTensor, Weights, to_host};
use mib_model::{Backend, Bundle, FillOptions, Inbetweener, Kernels, SamplerKind, Target};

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
    check: Option<String>,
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
        check: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--bundle" => a.bundle = Some(value()?),
            "--backend" => {
                a.backend = value()?
                    .parse()
                    .map_err(|e: mib_model::Error| e.to_string())?
            }
            "--kernels" => {
                a.kernels = value()?
                    .parse()
                    .map_err(|e: mib_model::Error| e.to_string())?
            }
            "--reps" => a.reps = value()?.parse().map_err(|e| format!("--reps: {e}"))?,
            "--warmup" => a.warmup = value()?.parse().map_err(|e| format!("--warmup: {e}"))?,
            "--cases" => a.cases = value()?.split(',').map(String::from).collect(),
            "--profile" => a.profile = true,
            "--check" => a.check = Some(value()?),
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
    if let Some(path) = &args.check {
        return check(&bundle, &device, path, &name, args);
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
                let bundle = &bundle;
                let kernels = args.kernels;
                Box::new(move || {
                    to_host(bundle.unet_forward(x.clone(), &t, kernels))?;
                    Ok(())
                })
            }
            "lstm_b1" => {
                if bundle.lstm().is_none() {
                    eprintln!("bench_fill: {name} has no LSTM; skipping lstm_b1");
                    continue;
                }
                let x = inputs.lstm_input.clone();
                let bundle = &bundle;
                Box::new(move || {
                    // The default kernels whatever `--kernels` says, as this case has always
                    // been measured (BENCHMARKS.md).
                    to_host(bundle.lstm_forward(x.clone(), Kernels::default())?)?;
                    Ok(())
                })
            }
            "ddim50" => Box::new(|| {
                inputs.ddim(&bundle, 50, args.kernels, &mut Phases::default())?;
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
                    model.fill(&Target::Model, &motion, &known, &opts)?;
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
        let cfg = bundle.unet().config();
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
    /// sampler arithmetic and write-back, then the result copied to the host; the UNet on
    /// `kernels` (the LSTM on the default kernels, as `lstm_b1`). Each phase's time is added to
    /// `phases`.
    fn ddim(
        &self,
        bundle: &Bundle,
        steps: usize,
        kernels: Kernels,
        phases: &mut Phases,
    ) -> mib_model::Result<Vec<f32>> {
        if bundle.lstm().is_some() {
            phases.time("lstm forward + host copy", || {
                to_host(bundle.lstm_forward(self.lstm_input.clone(), Kernels::default())?)
            })?;
        }
        let ddim = Ddim::new(bundle.schedule().clone(), steps)?;
        let network = |p: &Phases| p.get("input assembly (cat)") + p.get("unet forward");
        let network_before = network(phases);
        let t0 = Instant::now();
        let mut denoise = |x: Tensor<3>, t: usize| {
            let input = phases.time("input assembly (cat)", || {
                assemble_input(self.cond_pre.as_ref(), x, self.cond_post.as_ref())
            });
            phases.time("unet forward", || {
                bundle.unet_forward(input, &[t as f32], kernels)
            })
        };
        let out = sampler::sample(
            &ddim,
            bundle.unet().config().prediction,
            &mut denoise,
            &self.x0,
            &self.known,
            &mut Noise::seeded(3),
            &mut |_, _| {},
        )?;
        // What the sampler spent outside the denoiser.
        let sampling = t0.elapsed().as_secs_f64() * 1e3;
        let outside = sampling - (network(phases) - network_before);
        phases.add("sampler arithmetic + write-back", outside);
        Ok(phases
            .time("host copy of the result", || to_host(out))?
            .data)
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

/// `--check`: mib's outputs on the inputs of a `bench_torch.py --dump` file against the PyTorch
/// (`CASE.torch`) and ONNX Runtime (`CASE.ort`, optional) outputs stored beside them. Prints one
/// JSON object per case; shapes are checked against the bundle's config (a dump of another
/// bundle fails, naming the tensor).
fn check(
    bundle: &Bundle,
    device: &Device,
    path: &str,
    name: &str,
    args: &Args,
) -> Result<(), Box<dyn std::error::Error>> {
    let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    let mut file = Weights::from_bytes(&bytes, device)?;
    let cfg = bundle.unet().config();
    let (c_in, c6, c3) = (cfg.in_channels(), cfg.x_channels(), 3 * cfg.n_joints);
    let mut cases: Vec<(&str, HostTensor, [usize; 3])> = Vec::new();
    for (case, b) in [("forward_b1", 1), ("forward_b16", 16)] {
        let x = file.tensor(&format!("{case}.x"), [b, c_in, WINDOW])?;
        let t = file.take(&format!("{case}.t"), &[b])?.data.clone();
        cases.push((
            case,
            to_host(bundle.unet_forward(x, &t, args.kernels))?,
            [b, c6, WINDOW],
        ));
    }
    if bundle.lstm().is_some() && file.names().any(|n| n == "lstm_b1.x") {
        let x = file.tensor("lstm_b1.x", [1, c3, WINDOW])?;
        cases.push((
            "lstm_b1",
            to_host(bundle.lstm_forward(x, args.kernels)?)?,
            [1, c3, WINDOW],
        ));
    }
    for (case, mib, shape) in cases {
        if mib.shape != shape {
            return Err(format!(
                "{case}: mib's output is {:?}, expected {shape:?}",
                mib.shape
            )
            .into());
        }
        let torch = file.take(&format!("{case}.torch"), &shape)?.data.clone();
        let ort_key = format!("{case}.ort");
        let ort = if file.names().any(|n| n == ort_key) {
            Some(max_abs_diff(&mib.data, &file.take(&ort_key, &shape)?.data))
        } else {
            None
        };
        let out = serde_json::json!({
            "check": "mib", "case": case, "backend": args.backend.name(),
            "kernels": args.kernels.name(), "bundle": name,
            "vs_torch": max_abs_diff(&mib.data, &torch), "vs_ort": ort,
            "max_abs_torch": torch.iter().map(|v| f64::from(v.abs())).fold(0.0, f64::max),
        });
        println!("{out}");
    }
    Ok(())
}

/// The largest `|a - b|` over two equally long slices, in f64.
fn max_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .fold(0.0, f64::max)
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

    fn get(&self, name: &'static str) -> f64 {
        self.0.get(name).copied().unwrap_or(0.0)
    }

    fn add(&mut self, name: &'static str, ms: f64) {
        *self.0.entry(name).or_default() += ms;
    }
}

/// `--profile`: `reps` DDIM-50 runs of the network part of a fill ([`Inputs::ddim`]) after one
/// warm-up, on each of [`Kernels::ALL`]: the median total and the mean time per phase, and the
/// largest difference between the kernels' results. Prints one JSON object.
fn profile(
    bundle: &Bundle,
    device: &Device,
    reps: usize,
) -> Result<(), Box<dyn std::error::Error>> {
    let inputs = Inputs::new(bundle, device);
    let mut results = serde_json::Map::new();
    let mut outputs: Vec<Vec<f32>> = Vec::new();
    for kernels in Kernels::ALL {
        let mut mean = Phases::default();
        let mut totals = Vec::with_capacity(reps);
        let mut out = Vec::new();
        for rep in 0..=reps {
            let mut phases = Phases::default();
            let t0 = Instant::now();
            out = inputs.ddim(bundle, 50, kernels, &mut phases)?;
            let total = t0.elapsed().as_secs_f64() * 1e3;
            if rep > 0 {
                // rep 0 warms up
                totals.push(total);
                for (k, v) in phases.0 {
                    *mean.0.entry(k).or_default() += v / reps as f64;
                }
            }
        }
        totals.sort_by(f64::total_cmp);
        results.insert(
            kernels.name().to_string(),
            serde_json::json!({
                "median_total_ms": totals[totals.len() / 2],
                "phases_ms_per_fill": mean.0,
            }),
        );
        outputs.push(out);
    }
    let d = outputs
        .windows(2)
        .flat_map(|w| w[0].iter().zip(&w[1]).map(|(a, b)| (a - b).abs()))
        .fold(0f32, f32::max);
    results.insert(
        "max_abs_diff_between_kernels_after_50_steps".to_string(),
        serde_json::json!(d),
    );
    println!("{}", serde_json::Value::Object(results));
    Ok(())
}
