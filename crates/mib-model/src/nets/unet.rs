//! The rotation denoiser "SimpleUnet" of the report (REFERENCE.md, FORMATS.md §2): a 1-D U-Net
//! over frames that predicts the diffusion noise ε on the rotation channels, conditioned on the
//! diffusion step through a sinusoidal time embedding.
//!
//! Module paths equal the PyTorch state-dict names (`downs.0.conv1.weight`,
//! `ups.1.transform.bias`, `output_linear.weight`, …) except `time_mlp.1`, which is
//! `time_mlp.linear` here (see [`TimeEmbedding`]).
//!
//! This file is the configuration, the tensor list, the loader and the reference network on
//! burn's ops, layer by layer as the module tree describes it. mib's fast path
//! ([`Kernels::Mib`](crate::Kernels::Mib)) is `unet_packed.rs`, built from the loaded modules;
//! the choice between the two is made in [`Bundle::unet_forward`](crate::Bundle::unet_forward).

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::nn::conv::{Conv1d, ConvTranspose1d};
use burn::tensor::activation::mish;

use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::nets::time_embedding::TimeEmbedding;
use crate::nets::weights::Weights;

/// Which inputs the UNet sees besides the diffused rotations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum UnetVariant {
    /// Rotations only ("JustAngles" in the report): `C_in = J*6` (plus the residual channels).
    #[default]
    Angles,
    /// Translations X, then rotations ("cond"): `C_in = J*3 + J*6` (plus the residual channels).
    Cond,
}

impl UnetVariant {
    /// The name used in bundle metadata (`angles`, `cond`).
    pub fn name(self) -> &'static str {
        match self {
            UnetVariant::Angles => "angles",
            UnetVariant::Cond => "cond",
        }
    }
}

/// What the UNet's output means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Prediction {
    /// The noise ε on `x_t` (the report).
    #[default]
    Epsilon,
    /// The clean `x̂_0` (mib's default model); samplers convert it to
    /// `ε̂ = (x − √ᾱ_t x̂_0)/√(1−ᾱ_t)`.
    X0,
}

impl Prediction {
    /// The name used in bundle metadata (`epsilon`, `x0`).
    pub fn name(self) -> &'static str {
        match self {
            Prediction::Epsilon => "epsilon",
            Prediction::X0 => "x0",
        }
    }

    /// The network output `out` at state `x` and step with `ᾱ_t = alpha_bar`, as the predicted
    /// noise ε̂ (FORMATS.md "Sampling").
    pub fn to_epsilon(self, out: Tensor<3>, x: Tensor<3>, alpha_bar: f64) -> Tensor<3> {
        match self {
            Prediction::Epsilon => out,
            Prediction::X0 => x
                .sub(out.mul_scalar(alpha_bar.sqrt() as f32))
                .div_scalar((1.0 - alpha_bar).sqrt() as f32),
        }
    }
}

/// The rotations a residual UNet corrects (its `Q_interp`; FORMATS.md "Input assembly").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ResidualBase {
    /// SLERP between the keys ([`mib_core::baseline::interpolate`]): every model before v3c.
    #[default]
    Slerp,
    /// The velocity-aware cubic Hermite ([`mib_core::baseline::hermite`]).
    Hermite,
    /// The same, with the share of the keys' velocity falling with the square of the gap
    /// beyond the reach ([`mib_core::baseline::HermiteFalloff::Squared`]).
    Hermite2,
}

impl ResidualBase {
    /// The name used in bundle metadata (`slerp`, `hermite`, `hermite2`).
    pub fn name(self) -> &'static str {
        match self {
            ResidualBase::Slerp => "slerp",
            ResidualBase::Hermite => "hermite",
            ResidualBase::Hermite2 => "hermite2",
        }
    }
}

/// Architecture of the rotation UNet. Defaults are the report's training configuration.
#[derive(Config, Debug, PartialEq)]
pub struct UnetConfig {
    /// Input variant: rotations only (`angles`, the report's model) or translations then
    /// rotations (`cond`).
    #[config(default = "UnetVariant::Angles")]
    pub variant: UnetVariant,
    /// Joints of the skeleton, `J` (22 for LaFAN1 and Bandai).
    #[config(default = 22)]
    pub n_joints: usize,
    /// Frames per window, `N`.
    #[config(default = 50)]
    pub window: usize,
    /// Width of the sinusoidal time embedding and of `time_mlp`'s Linear; must be even and ≥ 4.
    #[config(default = 32)]
    pub time_emb_dim: usize,
    /// Channels of `conv0` and of each down level; the up path uses them reversed. The report:
    /// `[256, 512, 1024]`.
    #[config(default = "vec![256, 512, 1024]")]
    pub down_channels: Vec<usize>,
    /// Kernel of every convolution except the 1×1 head and the ×2 transposed convolutions; odd.
    #[config(default = 5)]
    pub kernel_size: usize,
    /// mib's option (not in the report): diffuse `Q − Q_interp` and append `Q_interp` and the
    /// known-frame mask to the input (FORMATS.md "Input assembly").
    #[config(default = false)]
    pub residual: bool,
    /// `residual` only: `x_0 = residual_scale · (Q − Q_interp)`, so that the diffused quantity is
    /// comparable to unit noise (32 in mib's default model); generated rotations are
    /// `Q_interp + x / residual_scale`. Positive and finite.
    #[config(default = 1.0)]
    pub residual_scale: f64,
    /// What the output is: the noise ε (`epsilon`, the report) or the clean `x̂_0` (`x0`).
    #[config(default = "Prediction::Epsilon")]
    pub prediction: Prediction,
    /// `residual` only: the rotations `Q_interp` is (SLERP unless the bundle says `hermite` or
    /// `hermite2`).
    #[config(default = "ResidualBase::Slerp")]
    pub base: ResidualBase,
}

impl UnetConfig {
    /// Input channels placed before `x_t`: `J*3` for `cond`, else 0.
    pub fn cond_pre_channels(&self) -> usize {
        match self.variant {
            UnetVariant::Cond => 3 * self.n_joints,
            UnetVariant::Angles => 0,
        }
    }

    /// Input channels placed after `x_t`: `J*6 + 1` (`Q_interp`, mask) when `residual`, else 0.
    pub fn cond_post_channels(&self) -> usize {
        if self.residual {
            6 * self.n_joints + 1
        } else {
            0
        }
    }

    /// Channels of the diffused quantity `x_t` and of the output ε: `J*6`.
    pub fn x_channels(&self) -> usize {
        6 * self.n_joints
    }

    /// Channels of the assembled input `[B, C_in, N]`.
    pub fn in_channels(&self) -> usize {
        self.cond_pre_channels() + self.x_channels() + self.cond_post_channels()
    }

    /// Frame count after every level for an input of `n` frames: `conv0`, each down block, each
    /// up block (after cropping and the ×2 transposed convolution).
    pub fn lengths(&self, n: usize) -> Vec<usize> {
        let pad = self.kernel_size / 2;
        let k = self.kernel_size;
        let mut lens = vec![n];
        let mut len = n;
        let mut stack = Vec::new();
        for _ in 1..self.down_channels.len() {
            len = (len + 2 * pad).saturating_sub(k) / 2 + 1;
            stack.push(len);
            lens.push(len);
        }
        for _ in 1..self.down_channels.len() {
            let skip = stack.pop().unwrap_or(len);
            let cropped = len.min(skip);
            // conv1 keeps the length (stride 1, padding k/2, odd k); ConvTranspose1d(4, 2, 1)
            // doubles it.
            len = 2 * cropped;
            lens.push(len);
        }
        lens
    }

    /// Checks that the configuration describes a network that can run and returns `window`
    /// frames.
    pub fn validate(&self) -> Result<()> {
        let err = |message: String| {
            Err(Error::Config {
                what: "unet",
                message,
            })
        };
        if self.n_joints == 0 || self.window == 0 {
            return err(format!(
                "n_joints ({}) and window ({}) must be positive",
                self.n_joints, self.window
            ));
        }
        if self.time_emb_dim < 4 || !self.time_emb_dim.is_multiple_of(2) {
            return err(format!(
                "time_emb_dim must be even and at least 4, got {}",
                self.time_emb_dim
            ));
        }
        if self.down_channels.is_empty() || self.down_channels.contains(&0) {
            return err(format!(
                "down_channels must be non-empty and positive, got {:?}",
                self.down_channels
            ));
        }
        if !(self.residual_scale.is_finite() && self.residual_scale > 0.0) {
            return err(format!(
                "residual_scale must be positive and finite, got {}",
                self.residual_scale
            ));
        }
        if self.base != ResidualBase::Slerp && !self.residual {
            return err(format!(
                "base {} needs a residual UNet (residual is false)",
                self.base.name()
            ));
        }
        if self.kernel_size.is_multiple_of(2) {
            return err(format!("kernel_size must be odd, got {}", self.kernel_size));
        }
        let out = self.lengths(self.window).last().copied().unwrap_or(0);
        if out != self.window {
            return err(format!(
                "a {}-frame window comes out of {} levels as {out} frames; use a window the \
                 U-Net maps to itself (e.g. 50 for 3 levels)",
                self.window,
                self.down_channels.len()
            ));
        }
        Ok(())
    }

    /// The PyTorch state-dict names (without the `unet.` prefix) and shapes of every tensor of
    /// this network, in a stable order.
    pub fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut v: Vec<(String, Vec<usize>)> = Vec::new();
        let mut push = |name: String, shape: Vec<usize>| v.push((name, shape));
        let t = self.time_emb_dim;
        let k = self.kernel_size;
        let down = &self.down_channels;
        let up: Vec<usize> = down.iter().rev().copied().collect();
        push("time_mlp.1.weight".into(), vec![t, t]);
        push("time_mlp.1.bias".into(), vec![t]);
        push("conv0.weight".into(), vec![down[0], self.in_channels(), k]);
        push("conv0.bias".into(), vec![down[0]]);
        let mut block = |p: String, c_in: usize, c_out: usize, is_up: bool| {
            push(format!("{p}.time_mlp.weight"), vec![c_out, t]);
            push(format!("{p}.time_mlp.bias"), vec![c_out]);
            let c1_in = if is_up { 2 * c_in } else { c_in };
            push(format!("{p}.conv1.weight"), vec![c_out, c1_in, k]);
            push(format!("{p}.conv1.bias"), vec![c_out]);
            push(format!("{p}.conv2.weight"), vec![c_out, c_out, k]);
            push(format!("{p}.conv2.bias"), vec![c_out]);
            for bn in ["bnorm1", "bnorm2"] {
                for field in ["weight", "bias", "running_mean", "running_var"] {
                    push(format!("{p}.{bn}.{field}"), vec![c_out]);
                }
            }
            if is_up {
                push(format!("{p}.transform.weight"), vec![c_out, c_out, 4]);
                push(format!("{p}.transform.bias"), vec![c_out]);
            }
        };
        for i in 0..down.len() - 1 {
            block(format!("downs.{i}"), down[i], down[i + 1], false);
        }
        for i in 0..up.len() - 1 {
            block(format!("ups.{i}"), up[i], up[i + 1], true);
        }
        let j6 = self.x_channels();
        let last = up[up.len() - 1];
        v.push(("output.weight".into(), vec![j6, last, 1]));
        v.push(("output.bias".into(), vec![j6]));
        v.push(("output_linear.weight".into(), vec![j6, j6]));
        v.push(("output_linear.bias".into(), vec![j6]));
        v
    }

    /// Builds the network from the tensors `{prefix}{name}` of `weights` (PyTorch names, e.g.
    /// prefix `unet.`). Fails on an invalid configuration or a missing or misshapen tensor,
    /// naming it.
    pub fn load(&self, weights: &mut Weights, prefix: &str) -> Result<SimpleUnet> {
        self.validate()?;
        let t = self.time_emb_dim;
        let k = self.kernel_size;
        let pad = k / 2;
        let down = &self.down_channels;
        let up: Vec<usize> = down.iter().rev().copied().collect();
        let time_mlp = TimeEmbedding {
            linear: weights.linear(&format!("{prefix}time_mlp.1"), t, t)?,
            dim: t,
        };
        let conv0 = weights.conv1d(
            &format!("{prefix}conv0"),
            [self.in_channels(), down[0], k],
            1,
            pad,
        )?;
        let mut downs = Vec::new();
        for i in 0..down.len() - 1 {
            let p = format!("{prefix}downs.{i}");
            downs.push(Block::load(weights, &p, down[i], down[i + 1], t, k, false)?);
        }
        let mut ups = Vec::new();
        for i in 0..up.len() - 1 {
            let p = format!("{prefix}ups.{i}");
            ups.push(Block::load(weights, &p, up[i], up[i + 1], t, k, true)?);
        }
        let j6 = self.x_channels();
        let last = up[up.len() - 1];
        let output = weights.conv1d(&format!("{prefix}output"), [last, j6, 1], 1, 0)?;
        let output_linear = weights.linear(&format!("{prefix}output_linear"), j6, j6)?;
        Ok(SimpleUnet {
            time_mlp,
            conv0,
            downs,
            ups,
            output,
            output_linear,
            config: self.clone(),
        })
    }
}

/// PyTorch `nn.BatchNorm1d` in inference mode: `y = (x − running_mean)/√(running_var + ε) ·
/// weight + bias` per channel, `ε = 1e-5`. Field names are PyTorch's.
#[derive(Module, Debug)]
pub struct BatchNorm1d {
    /// γ, `[C]`.
    pub weight: Param<Tensor<1>>,
    /// β, `[C]`.
    pub bias: Param<Tensor<1>>,
    /// Running mean, `[C]`.
    pub running_mean: Param<Tensor<1>>,
    /// Running variance, `[C]`.
    pub running_var: Param<Tensor<1>>,
    /// ε added to the variance (PyTorch's default 1e-5).
    pub eps: f64,
}

impl BatchNorm1d {
    /// Takes `{prefix}.{weight,bias,running_mean,running_var}`, each `[channels]`.
    pub fn load(weights: &mut Weights, prefix: &str, channels: usize) -> Result<Self> {
        Ok(Self {
            weight: weights.param(&format!("{prefix}.weight"), [channels])?,
            bias: weights.param(&format!("{prefix}.bias"), [channels])?,
            running_mean: weights.param(&format!("{prefix}.running_mean"), [channels])?,
            running_var: weights.param(&format!("{prefix}.running_var"), [channels])?,
            eps: 1e-5,
        })
    }

    /// The per-channel affine map `(scale, shift)` the norm reduces to, each `[C]`, as PyTorch's
    /// CPU kernel computes it: `scale = weight/√(var + ε)`, `shift = bias − mean·scale`. (It is
    /// also what folding the norm into a neighbouring layer needs.)
    pub fn affine(&self) -> (Tensor<1>, Tensor<1>) {
        let scale = self
            .weight
            .val()
            .div(self.running_var.val().add_scalar(self.eps).sqrt());
        let shift = self
            .bias
            .val()
            .sub(self.running_mean.val().mul(scale.clone()));
        (scale, shift)
    }

    /// # Shapes
    /// - input: `[B, C, N]`
    /// - output: `[B, C, N]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let (scale, shift) = self.affine();
        let c = scale.dims()[0];
        x.mul(scale.reshape([1, c, 1]))
            .add(shift.reshape([1, c, 1]))
    }
}

/// One U-Net level: `h = bnorm1(mish(conv1(x)))`, `h += mish(time_mlp(t_emb))` per channel,
/// `h = bnorm2(mish(conv2(h)))`, then `transform(h)`.
///
/// Down blocks: `conv1` has stride 2, no transform. Up blocks: `conv1` takes the concatenated
/// (current, skip) channels, `transform` is `ConvTranspose1d(out, out, 4, stride 2, padding 1)`.
#[derive(Module, Debug)]
pub struct Block {
    /// `Linear(time_emb_dim, out)`.
    pub time_mlp: Linear,
    /// First convolution (stride 2 in down blocks; `2*in` input channels in up blocks).
    pub conv1: Conv1d,
    /// Second convolution, `out → out`, stride 1.
    pub conv2: Conv1d,
    /// Norm after `mish(conv1)`.
    pub bnorm1: BatchNorm1d,
    /// Norm after `mish(conv2)`.
    pub bnorm2: BatchNorm1d,
    /// ×2 upsampling of up blocks; `None` (identity) in down blocks.
    pub transform: Option<ConvTranspose1d>,
}

impl Block {
    fn load(
        weights: &mut Weights,
        p: &str,
        c_in: usize,
        c_out: usize,
        t: usize,
        k: usize,
        up: bool,
    ) -> Result<Self> {
        let pad = k / 2;
        let time_mlp = weights.linear(&format!("{p}.time_mlp"), t, c_out)?;
        let conv1 = if up {
            weights.conv1d(&format!("{p}.conv1"), [2 * c_in, c_out, k], 1, pad)?
        } else {
            weights.conv1d(&format!("{p}.conv1"), [c_in, c_out, k], 2, pad)?
        };
        let conv2 = weights.conv1d(&format!("{p}.conv2"), [c_out, c_out, k], 1, pad)?;
        let bnorm1 = BatchNorm1d::load(weights, &format!("{p}.bnorm1"), c_out)?;
        let bnorm2 = BatchNorm1d::load(weights, &format!("{p}.bnorm2"), c_out)?;
        let transform = if up {
            Some(weights.conv_transpose1d(&format!("{p}.transform"), [c_out, c_out, 4], 2, 1)?)
        } else {
            None
        };
        Ok(Self {
            time_mlp,
            conv1,
            conv2,
            bnorm1,
            bnorm2,
            transform,
        })
    }

    /// The time term `mish(time_mlp(t_emb))` as `[B, out, 1]`; it depends only on the step, so a
    /// sampler can compute it once per step for every window.
    pub fn time_term(&self, t_emb: Tensor<2>) -> Tensor<3> {
        time_term(&self.time_mlp, t_emb)
    }

    /// # Shapes
    /// - `x`: `[B, in, L]` (down) or `[B, 2*in, L]` (up)
    /// - `time`: `[B, out, 1]` from [`Block::time_term`]
    /// - output: `[B, out, ⌈L/2⌉]` (down) or `[B, out, 2L]` (up)
    pub fn forward(&self, x: Tensor<3>, time: Tensor<3>) -> Tensor<3> {
        let h = self.bnorm1.forward(mish(self.conv1.forward(x)));
        let h = h.add(time);
        let h = self.bnorm2.forward(mish(self.conv2.forward(h)));
        match &self.transform {
            Some(t) => t.forward(h),
            None => h,
        }
    }
}

/// A block's time term `mish(time_mlp(t_emb))` as `[B, out, 1]` ([`Block::time_term`]; mib's
/// packed UNet calls it with its copies of the blocks' time MLPs).
pub(crate) fn time_term(time_mlp: &Linear, t_emb: Tensor<2>) -> Tensor<3> {
    mish(time_mlp.forward(t_emb)).unsqueeze_dim(2)
}

/// The step-dependent part of a forward pass: the time embedding and every block's time term,
/// from [`SimpleUnet::condition`]. It depends on the steps only; mib's packed UNet keeps it per
/// step for the next call.
#[derive(Debug, Clone)]
pub struct TimeConditioning {
    /// `time_mlp(t)`, `[B, time_emb_dim]`.
    pub emb: Tensor<2>,
    /// Time term of each down block, `[B, C, 1]`.
    pub downs: Vec<Tensor<3>>,
    /// Time term of each up block, `[B, C, 1]`.
    pub ups: Vec<Tensor<3>>,
}

/// Every intermediate activation of one forward pass, named as the golden fixtures name them
/// (FORMATS.md §3).
#[derive(Debug, Clone)]
pub struct UnetTrace {
    /// `golden.time_emb`, `[B, time_emb_dim]`.
    pub time_emb: Tensor<2>,
    /// `golden.conv0`, `[B, C0, N]`.
    pub conv0: Tensor<3>,
    /// `golden.downs.{i}`.
    pub downs: Vec<Tensor<3>>,
    /// `golden.ups.{i}`.
    pub ups: Vec<Tensor<3>>,
    /// `golden.output_conv`, after the 1×1 convolution.
    pub output_conv: Tensor<3>,
    /// `golden.output`, `[B, J*6, N]`.
    pub output: Tensor<3>,
}

impl UnetTrace {
    /// A trace of embedding `time_emb` whose activations are still to be recorded (placeholders
    /// `x`, overwritten by the forward pass).
    pub(crate) fn empty(time_emb: Tensor<2>, x: &Tensor<3>) -> Self {
        Self {
            time_emb,
            conv0: x.clone(),
            downs: Vec::new(),
            ups: Vec::new(),
            output_conv: x.clone(),
            output: x.clone(),
        }
    }
}

/// The rotation denoiser. Build it with [`UnetConfig::load`] (or through a bundle).
#[derive(Module, Debug)]
pub struct SimpleUnet {
    /// PyTorch `time_mlp` (its Linear is `time_mlp.1`).
    pub time_mlp: TimeEmbedding,
    /// `Conv1d(C_in, down[0], k, padding k/2)`.
    pub conv0: Conv1d,
    /// Down blocks `down[i] → down[i+1]`.
    pub downs: Vec<Block>,
    /// Up blocks `up[i] → up[i+1]`, `up = reversed(down)`.
    pub ups: Vec<Block>,
    /// 1×1 head `Conv1d(up[-1], J*6, 1)`.
    pub output: Conv1d,
    /// `Linear(J*6, J*6)` applied per frame.
    pub output_linear: Linear,
    /// The configuration the network was built from.
    #[module(skip)]
    pub config: UnetConfig,
}

impl SimpleUnet {
    /// The configuration.
    pub fn config(&self) -> &UnetConfig {
        &self.config
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.conv0.weight.val().device()
    }

    /// Computes the step-dependent tensors for steps `t` (`[B]`, the integer step as f32).
    pub fn condition(&self, t: &[f32]) -> TimeConditioning {
        let emb = self.time_mlp.forward(t, &self.device());
        TimeConditioning {
            downs: self
                .downs
                .iter()
                .map(|b| b.time_term(emb.clone()))
                .collect(),
            ups: self.ups.iter().map(|b| b.time_term(emb.clone())).collect(),
            emb,
        }
    }

    /// Predicts the noise ε, on burn's ops (the reference;
    /// [`Bundle::unet_forward`](crate::Bundle::unet_forward) chooses between this and mib's
    /// kernels).
    ///
    /// # Shapes
    /// - `x`: `[B, C_in, N]`, the assembled input (see [`assemble_input`]), `C_in =
    ///   config.in_channels()`, `N = config.window`
    /// - `t`: `B` diffusion steps
    /// - output: `[B, J*6, N]`
    ///
    /// # Panics
    /// If `x` does not have `C_in` channels or `t.len() != B` (burn's shape checks).
    pub fn forward(&self, x: Tensor<3>, t: &[f32]) -> Tensor<3> {
        self.run(x, &self.condition(t), None)
    }

    /// A forward pass that also returns every intermediate activation (golden tests).
    ///
    /// # Shapes
    /// As [`SimpleUnet::forward`].
    pub fn forward_trace(&self, x: Tensor<3>, t: &[f32]) -> UnetTrace {
        let cond = self.condition(t);
        let mut trace = UnetTrace::empty(cond.emb.clone(), &x);
        trace.output = self.run(x, &cond, Some(&mut trace));
        trace
    }

    fn run(
        &self,
        x: Tensor<3>,
        cond: &TimeConditioning,
        trace: Option<&mut UnetTrace>,
    ) -> Tensor<3> {
        walk(self, &x, &cond.downs, &cond.ups, trace)
    }
}

/// The operations one forward pass of the UNet is made of, on one implementation: the
/// reference on burn's ops ([`SimpleUnet`]) and mib's two host paths (`unet_packed.rs`: panel
/// convolutions for one window, GEMMs for batches). [`walk`] runs them in the network's order,
/// so the order of levels, skips and the trace is written once.
pub(crate) trait UnetExecutor {
    /// One activation (`[B, C, L]` in the implementation's own layout).
    type Act: Clone;
    /// One down or up block.
    type Block;
    /// A block's time term for every window of the batch.
    type Time;
    /// `conv0`.
    fn conv0(&self, x: &Self::Act) -> Self::Act;
    /// The down blocks, first to last.
    fn downs(&self) -> &[Self::Block];
    /// The up blocks, first to last.
    fn ups(&self) -> &[Self::Block];
    /// One block ([`Block::forward`]).
    fn block(&self, block: &Self::Block, x: &Self::Act, time: &Self::Time) -> Self::Act;
    /// The first `min(len h, len skip)` frames of `h` and of `skip`, concatenated on channels
    /// (`h` first): an up block's input.
    fn join(&self, h: &Self::Act, skip: &Self::Act) -> Self::Act;
    /// The 1×1 convolution `output`.
    fn output(&self, h: &Self::Act) -> Self::Act;
    /// The per-frame `output_linear`.
    fn output_linear(&self, h: &Self::Act) -> Self::Act;
    /// `output_linear ∘ output` (the fast paths fold the two into one convolution).
    fn head(&self, h: &Self::Act) -> Self::Act {
        self.output_linear(&self.output(h))
    }
    /// `a` as a burn tensor `[B, C, L]` (the trace and the result).
    fn record(&self, a: &Self::Act) -> Tensor<3>;
}

/// The UNet's forward pass on executor `e`: `conv0`, the down blocks (each output kept as a
/// skip), the up blocks (each on the current activation joined with the last skip not yet
/// used; the first one's skip is the current activation itself), then the head. With `trace`,
/// every level's output is recorded, and the head runs unfolded so that the 1×1
/// convolution's output is recorded too. Returns the output as a tensor `[B, J*6, N]`.
pub(crate) fn walk<E: UnetExecutor>(
    e: &E,
    x: &E::Act,
    time_downs: &[E::Time],
    time_ups: &[E::Time],
    mut trace: Option<&mut UnetTrace>,
) -> Tensor<3> {
    let mut h = e.conv0(x);
    if let Some(tr) = trace.as_deref_mut() {
        tr.conv0 = e.record(&h);
    }
    let mut skips = Vec::with_capacity(e.downs().len());
    for (block, time) in e.downs().iter().zip(time_downs) {
        h = e.block(block, &h, time);
        if let Some(tr) = trace.as_deref_mut() {
            tr.downs.push(e.record(&h));
        }
        skips.push(h.clone());
    }
    for (block, time) in e.ups().iter().zip(time_ups) {
        let skip = skips.pop();
        let joined = e.join(&h, skip.as_ref().unwrap_or(&h));
        h = e.block(block, &joined, time);
        if let Some(tr) = trace.as_deref_mut() {
            tr.ups.push(e.record(&h));
        }
    }
    let y = match trace {
        Some(tr) => {
            let out = e.output(&h);
            tr.output_conv = e.record(&out);
            e.output_linear(&out)
        }
        None => e.head(&h),
    };
    e.record(&y)
}

/// The reference: every operation on burn's ops, channels-first.
impl UnetExecutor for SimpleUnet {
    type Act = Tensor<3>;
    type Block = Block;
    type Time = Tensor<3>;

    fn conv0(&self, x: &Tensor<3>) -> Tensor<3> {
        self.conv0.forward(x.clone())
    }

    fn downs(&self) -> &[Block] {
        &self.downs
    }

    fn ups(&self) -> &[Block] {
        &self.ups
    }

    fn block(&self, block: &Block, x: &Tensor<3>, time: &Tensor<3>) -> Tensor<3> {
        block.forward(x.clone(), time.clone())
    }

    fn join(&self, h: &Tensor<3>, skip: &Tensor<3>) -> Tensor<3> {
        let n = h.dims()[2].min(skip.dims()[2]);
        Tensor::cat(
            vec![h.clone().narrow(2, 0, n), skip.clone().narrow(2, 0, n)],
            1,
        )
    }

    fn output(&self, h: &Tensor<3>) -> Tensor<3> {
        self.output.forward(h.clone())
    }

    fn output_linear(&self, h: &Tensor<3>) -> Tensor<3> {
        // [B, C, N] → [B, N, C] → Linear → [B, C, N].
        self.output_linear
            .forward(h.clone().swap_dims(1, 2))
            .swap_dims(1, 2)
    }

    fn record(&self, a: &Tensor<3>) -> Tensor<3> {
        a.clone()
    }
}

/// Concatenates the network input `[cond_pre, x_t, cond_post]` on channels (FORMATS.md "Input
/// assembly"); absent parts have zero channels.
///
/// # Shapes
/// - `cond_pre`: `[B, J*3, N]` (`cond`) or `None`
/// - `x_t`: `[B, J*6, N]`
/// - `cond_post`: `[B, J*6 + 1, N]` (`residual`) or `None`
/// - output: `[B, C_in, N]`
pub fn assemble_input(
    cond_pre: Option<&Tensor<3>>,
    x_t: Tensor<3>,
    cond_post: Option<&Tensor<3>>,
) -> Tensor<3> {
    if cond_pre.is_none() && cond_post.is_none() {
        return x_t;
    }
    let mut parts = Vec::with_capacity(3);
    if let Some(c) = cond_pre {
        parts.push(c.clone());
    }
    parts.push(x_t);
    if let Some(c) = cond_post {
        parts.push(c.clone());
    }
    Tensor::cat(parts, 1)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::nets::weights::synthetic_tensors;
    use std::collections::HashMap;

    pub(crate) fn small(variant: UnetVariant, residual: bool) -> UnetConfig {
        UnetConfig::new()
            .with_variant(variant)
            .with_n_joints(3)
            .with_down_channels(vec![8, 16, 32])
            .with_time_emb_dim(8)
            .with_residual(residual)
    }

    pub(crate) fn weights_for(cfg: &UnetConfig, device: &Device) -> Weights {
        let shapes: Vec<_> = cfg
            .tensor_shapes()
            .into_iter()
            .map(|(n, s)| (format!("unet.{n}"), s))
            .collect();
        Weights::from_tensors(synthetic_tensors(&shapes, 1, 0.3), HashMap::new(), device)
    }

    #[test]
    fn defaults_are_the_report_config() {
        let c = UnetConfig::new();
        assert_eq!(c.variant, UnetVariant::Angles);
        assert_eq!(
            (c.n_joints, c.window, c.time_emb_dim, c.kernel_size),
            (22, 50, 32, 5)
        );
        assert_eq!(c.down_channels, vec![256, 512, 1024]);
        assert!(!c.residual);
        assert_eq!(c.in_channels(), 132);
        assert_eq!(c.lengths(50), vec![50, 25, 13, 26, 50]);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn input_channels_per_variant() {
        assert_eq!(small(UnetVariant::Angles, false).in_channels(), 18);
        assert_eq!(small(UnetVariant::Cond, false).in_channels(), 27);
        assert_eq!(small(UnetVariant::Cond, true).in_channels(), 27 + 19);
        assert_eq!(small(UnetVariant::Angles, true).in_channels(), 18 + 19);
    }

    #[test]
    fn bad_configs_are_rejected() {
        assert!(UnetConfig::new().with_window(49).validate().is_err());
        assert!(UnetConfig::new().with_kernel_size(4).validate().is_err());
        assert!(UnetConfig::new().with_time_emb_dim(7).validate().is_err());
        assert!(
            UnetConfig::new()
                .with_down_channels(vec![])
                .validate()
                .is_err()
        );
    }

    #[test]
    fn forward_shapes_and_trace_on_both_backends() {
        for backend in Backend::ALL {
            let device = backend.device();
            for (variant, residual) in [
                (UnetVariant::Angles, false),
                (UnetVariant::Cond, false),
                (UnetVariant::Cond, true),
            ] {
                let cfg = small(variant, residual);
                let mut w = weights_for(&cfg, &device);
                let net = cfg.load(&mut w, "unet.").expect("synthetic weights fit");
                assert!(w.finish(|_| false).is_ok());
                let x = Tensor::<3>::ones([2, cfg.in_channels(), 50], &device);
                let tr = net.forward_trace(x.clone(), &[3.0, 700.0]);
                assert_eq!(tr.time_emb.dims(), [2, 8]);
                assert_eq!(tr.conv0.dims(), [2, 8, 50]);
                assert_eq!(tr.downs[0].dims(), [2, 16, 25]);
                assert_eq!(tr.downs[1].dims(), [2, 32, 13]);
                assert_eq!(tr.ups[0].dims(), [2, 16, 26]);
                assert_eq!(tr.ups[1].dims(), [2, 8, 50]);
                assert_eq!(tr.output.dims(), [2, 18, 50]);
                // The traced pass computes the forward pass.
                let out = net.forward(x, &[3.0, 700.0]);
                let diff = out.sub(tr.output).abs().max().into_scalar::<f32>();
                assert!(diff < 1e-5, "{diff}");
            }
        }
    }

    #[test]
    fn loading_names_the_missing_misshapen_and_unused_tensor() {
        let device = Backend::Flex.device();
        let cfg = small(UnetVariant::Angles, false);
        let shapes: Vec<_> = cfg
            .tensor_shapes()
            .into_iter()
            .map(|(n, s)| (format!("unet.{n}"), s))
            .collect();
        let mut tensors = synthetic_tensors(&shapes, 1, 0.3);

        let mut missing = tensors.clone();
        missing.retain(|(n, _)| n != "unet.ups.1.bnorm2.running_var");
        let mut w = Weights::from_tensors(missing, HashMap::new(), &device);
        let e = cfg.load(&mut w, "unet.").expect_err("a tensor is missing");
        assert!(
            matches!(&e, Error::MissingTensor { name, .. } if name == "unet.ups.1.bnorm2.running_var"),
            "{e}"
        );

        let mut bad = tensors.clone();
        for (n, t) in &mut bad {
            if n == "unet.downs.0.conv1.weight" {
                t.shape = vec![16, 8, 3];
                t.data.truncate(16 * 8 * 3);
            }
        }
        let mut w = Weights::from_tensors(bad, HashMap::new(), &device);
        let e = cfg
            .load(&mut w, "unet.")
            .expect_err("a tensor is misshapen");
        assert!(
            matches!(&e, Error::TensorShape { name, found, .. } if name == "unet.downs.0.conv1.weight" && found == &[16, 8, 3]),
            "{e}"
        );

        tensors.extend(synthetic_tensors(
            &[("unet.extra.weight".to_string(), vec![2])],
            2,
            1.0,
        ));
        let mut w = Weights::from_tensors(tensors, HashMap::new(), &device);
        cfg.load(&mut w, "unet.")
            .expect("all needed tensors present");
        let e = w.finish(|_| false).expect_err("one tensor is unused");
        assert!(e.to_string().contains("unet.extra.weight"), "{e}");
    }
}
