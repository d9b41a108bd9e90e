//! The fixed-memory runtime's copy of an agent's parameters, read once from its candle store:
//! every dense weight stored `[in, out]` (the layout [`super::gemm::matmul`] reads), the
//! layer-norm scales, the positional embeddings and the input normalization folded into a scale
//! and a shift. Names follow the candle modules they mirror (`vit.rs`, `actor_critic.rs`,
//! `vae.rs`, `channel_vae.rs`).

use fsw::icd::NUM_CHANNELS;

use crate::agent::Agent;
use crate::config::PerceptionConfig;
use crate::encoder::EncoderNet;
use crate::error::{ModelError, Result};
use crate::params::ParamStore;

use super::gemm::{matmul, pack, packed_len, Operand, Panels};
use super::qgemm::{packed_bytes, qmatmul, quantize_weights, QPanels, MAX_DEPTH};
use super::WorkspaceError;

/// The step name a packing error reports.
const PACK: &str = "pack weights";

/// A parameter buffer's name, written only when shown: `[vit.layer<i>.]<base>[.<part>]`
/// (`vit.layer0.attn.qkv.weight_packed`, `obs_norm.scale`, `vit.pos_embed`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RegionName {
    layer: Option<usize>,
    base: &'static str,
    part: &'static str,
}

impl RegionName {
    fn top(base: &'static str) -> Self {
        RegionName {
            layer: None,
            base,
            part: "",
        }
    }

    fn layer(i: usize, base: &'static str) -> Self {
        RegionName {
            layer: Some(i),
            ..Self::top(base)
        }
    }

    fn part(self, part: &'static str) -> Self {
        RegionName { part, ..self }
    }
}

impl std::fmt::Display for RegionName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(i) = self.layer {
            write!(f, "vit.layer{i}.")?;
        }
        f.write_str(self.base)?;
        if !self.part.is_empty() {
            write!(f, ".{}", self.part)?;
        }
        Ok(())
    }
}

/// A parameter's elements, flattened row-major, with its shape.
fn read(store: &ParamStore, name: &str) -> Result<(Vec<f32>, Vec<usize>)> {
    let var = store.vars().get(name).ok_or_else(|| {
        ModelError::Config(format!("fixed-memory runtime: no parameter `{name}`"))
    })?;
    let t = var.as_tensor();
    Ok((t.flatten_all()?.to_vec1::<f32>()?, t.dims().to_vec()))
}

/// How a network's encoder layers hold their dense weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    /// f32, as trained ([`super::gemm`]).
    #[default]
    F32,
    /// int8 per output column, the activations quantized per row, summed in i32
    /// ([`super::qgemm`]): every encoder layer's QKV, output and MLP weights. The tokenizers
    /// stay f32: a raw patch mixes scales (a camera patch's depth runs to 50 m, its colours to
    /// 1), so one scale per row leaves the colours a few levels, and on the SIL's frames that
    /// moved actions by up to 2 of their ±1 range (docs/latency.md). The heads and the
    /// detectors stay f32 too.
    Int8,
}

impl Precision {
    /// The name on the command line and in reports.
    pub const fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Int8 => "int8",
        }
    }
}

/// A dense weight as the product reads it.
#[derive(Debug, Clone)]
enum Weights {
    /// Wᵀ `[k, o]` packed in f32 panels ([`Panels`]).
    F32(Vec<f32>),
    /// Wᵀ quantized ([`QPanels`]); the packed bytes are kept four to a word, so that the weight
    /// scrub digests (and an upset hits) them as it does every other buffer.
    Int8 {
        words: Vec<u32>,
        scale: Vec<f32>,
        colsum: Vec<i32>,
    },
}

/// `y = x Wᵀ + b` with Wᵀ `[k, o]` held packed.
#[derive(Debug, Clone)]
pub struct Linear {
    w: Weights,
    b: Vec<f32>,
    k: usize,
    o: usize,
}

impl Linear {
    /// `{name}.weight` `[o, k]` and `{name}.bias` `[o]`, in f32.
    pub fn read(store: &ParamStore, name: &str) -> Result<Self> {
        Self::read_as(store, name, Precision::F32)
    }

    /// [`Linear::read`] held at `precision` (a layer deeper than the 8-bit product's
    /// [`MAX_DEPTH`] stays f32).
    pub fn read_as(store: &ParamStore, name: &str, precision: Precision) -> Result<Self> {
        let (w, dims) = read(store, &format!("{name}.weight"))?;
        let (b, _) = read(store, &format!("{name}.bias"))?;
        let [o, k] = dims[..] else {
            return Err(ModelError::Config(format!(
                "`{name}.weight` has shape {dims:?}"
            )));
        };
        if b.len() != o {
            return Err(ModelError::Config(format!(
                "`{name}.bias` has {} values, not {o}",
                b.len()
            )));
        }
        let w = if precision == Precision::Int8 && k <= MAX_DEPTH {
            // W `[o, k]` is exactly the transposed layout the quantizer reads.
            let mut words = vec![0u32; packed_bytes(k, o).div_ceil(4)];
            let (mut scale, mut colsum) = (vec![0.0; o], vec![0; o]);
            let data: &mut [i8] = bytemuck::cast_slice_mut(&mut words);
            quantize_weights(PACK, &w, (k, o), data, &mut scale, &mut colsum)?;
            Weights::Int8 {
                words,
                scale,
                colsum,
            }
        } else {
            // W `[o, k]` is Wᵀ `[k, o]` read transposed.
            let mut wt = vec![0.0; packed_len(k, o)];
            pack(PACK, &mut wt, Operand { data: &w, ld: k }, (k, o), true)?;
            Weights::F32(wt)
        };
        Ok(Linear { w, b, k, o })
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.o
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.k
    }

    /// `y[.. n·o] = x[.. n·k] Wᵀ + b` over `n` contiguous rows.
    pub fn forward(
        &self,
        op: &'static str,
        y: &mut [f32],
        x: &[f32],
        n: usize,
    ) -> std::result::Result<(), WorkspaceError> {
        let (k, o) = (self.k, self.o);
        match &self.w {
            Weights::F32(wt) => {
                let w = Panels {
                    data: wt,
                    depth: k,
                    cols: o,
                };
                matmul(op, n, y, o, Operand { data: x, ld: k }, w, Some(&self.b))
            }
            Weights::Int8 {
                words,
                scale,
                colsum,
            } => {
                let w = QPanels {
                    data: bytemuck::cast_slice(words),
                    scale,
                    colsum,
                    depth: k,
                    cols: o,
                };
                qmatmul(op, n, y, o, x, k, w, &self.b)
            }
        }
    }

    /// The weight's buffers, then the bias: what the scrub digests (names `base.<part>`).
    fn visit<'a>(&'a mut self, name: RegionName, f: &mut dyn FnMut(RegionName, &'a mut [f32])) {
        match &mut self.w {
            Weights::F32(wt) => f(name.part("weight_packed"), wt),
            Weights::Int8 {
                words,
                scale,
                colsum,
            } => {
                f(name.part("weight_int8"), bytemuck::cast_slice_mut(words));
                f(name.part("weight_scale"), scale);
                f(name.part("weight_colsum"), bytemuck::cast_slice_mut(colsum));
            }
        }
        f(name.part("bias"), &mut self.b);
    }

    fn bytes(&self) -> usize {
        let w = match &self.w {
            Weights::F32(wt) => 4 * wt.len(),
            Weights::Int8 {
                words,
                scale,
                colsum,
            } => 4 * (words.len() + scale.len() + colsum.len()),
        };
        w + 4 * self.b.len()
    }
}

/// Layer normalization's γ, β and ε.
#[derive(Debug, Clone)]
pub struct Norm {
    pub(crate) gamma: Vec<f32>,
    pub(crate) beta: Vec<f32>,
    pub(crate) eps: f32,
}

impl Norm {
    fn read(store: &ParamStore, name: &str, eps: f64) -> Result<Self> {
        Ok(Norm {
            gamma: read(store, &format!("{name}.weight"))?.0,
            beta: read(store, &format!("{name}.bias"))?.0,
            // The fused layer norm's ε (kernels::layer_norm takes it as f32 too).
            eps: eps as f32,
        })
    }

    fn bytes(&self) -> usize {
        4 * (self.gamma.len() + self.beta.len())
    }

    fn visit<'a>(&'a mut self, name: RegionName, f: &mut dyn FnMut(RegionName, &'a mut [f32])) {
        f(name.part("weight"), &mut self.gamma);
        f(name.part("bias"), &mut self.beta);
    }
}

/// One pre-norm encoder layer.
#[derive(Debug, Clone)]
pub struct EncoderLayer {
    pub(crate) ln1: Norm,
    pub(crate) qkv: Linear,
    pub(crate) out: Linear,
    pub(crate) ln2: Norm,
    pub(crate) fc1: Linear,
    pub(crate) fc2: Linear,
}

/// The input normalization as `clamp(x · scale + shift, ±clip)`, per group (LiDAR, then each
/// camera channel); `None` where the statistics have no observation behind them, which leaves
/// the input as it is (`ObsNorm::apply`).
#[derive(Debug, Clone)]
pub struct InputNorm {
    pub(crate) scale: Vec<f32>,
    pub(crate) shift: Vec<f32>,
    pub(crate) clip: f32,
}

/// The TPM: tokenizers, positional embeddings, encoder layers, final norm.
#[derive(Debug, Clone)]
pub struct Vit {
    pub(crate) cfg: PerceptionConfig,
    pub(crate) norm: Option<InputNorm>,
    pub(crate) lidar: Linear,
    pub(crate) camera: Linear,
    pub(crate) imu: [Linear; 2],
    pub(crate) radiation: [Linear; 2],
    /// `[T, d]`.
    pub(crate) pos: Vec<f32>,
    pub(crate) layers: Vec<EncoderLayer>,
    pub(crate) ln_f: Norm,
}

/// The paper VAE's five layers.
#[derive(Debug, Clone)]
pub struct Vae {
    pub(crate) enc: Linear,
    pub(crate) mu: Linear,
    pub(crate) logvar: Linear,
    pub(crate) dec1: Linear,
    pub(crate) dec2: Linear,
}

/// One grouped layer of the channel VAEs: `NUM_CHANNELS` independent `[in, out]` weights.
#[derive(Debug, Clone)]
pub struct GroupLinear {
    w: Vec<f32>,
    b: Vec<f32>,
    k: usize,
    o: usize,
}

impl GroupLinear {
    fn read(store: &ParamStore, name: &str) -> Result<Self> {
        let (w, dims) = read(store, &format!("{name}.weight"))?;
        let (b, _) = read(store, &format!("{name}.bias"))?;
        let [NUM_CHANNELS, k, o] = dims[..] else {
            return Err(ModelError::Config(format!(
                "`{name}.weight` has shape {dims:?}"
            )));
        };
        if b.len() != NUM_CHANNELS * o {
            return Err(ModelError::Config(format!(
                "`{name}.bias` has {} values",
                b.len()
            )));
        }
        let per = packed_len(k, o);
        let mut packed = vec![0.0; NUM_CHANNELS * per];
        for (g, dst) in packed.chunks_exact_mut(per.max(1)).enumerate() {
            let src = Operand {
                data: &w[g * k * o..(g + 1) * k * o],
                ld: o,
            };
            pack(PACK, dst, src, (k, o), false)?;
        }
        Ok(GroupLinear { w: packed, b, k, o })
    }

    /// Output width of each group.
    pub fn out_dim(&self) -> usize {
        self.o
    }

    /// Group `g`'s `y[.. o] = x[.. k] W_g + b_g` (one row).
    pub fn forward(
        &self,
        op: &'static str,
        g: usize,
        y: &mut [f32],
        x: &[f32],
    ) -> std::result::Result<(), WorkspaceError> {
        let (k, o, per) = (self.k, self.o, packed_len(self.k, self.o));
        let w = self.w.get(g * per..(g + 1) * per).unwrap_or(&[]);
        let b = self.b.get(g * o..(g + 1) * o).unwrap_or(&[]);
        let w = Panels {
            data: w,
            depth: k,
            cols: o,
        };
        matmul(op, 1, y, o, Operand { data: x, ld: k }, w, Some(b))
    }

    fn bytes(&self) -> usize {
        4 * (self.w.len() + self.b.len())
    }
}

/// The four channel VAEs.
#[derive(Debug, Clone)]
pub struct ChannelVaes {
    pub(crate) enc: GroupLinear,
    pub(crate) mu: GroupLinear,
    pub(crate) logvar: GroupLinear,
    pub(crate) dec1: GroupLinear,
    pub(crate) dec2: GroupLinear,
}

/// The actor's mean, the critic (with its LSTM cell if it has one) and the detectors.
#[derive(Debug, Clone)]
pub struct Heads {
    pub(crate) actor_fc: Linear,
    pub(crate) actor_mean: Linear,
    pub(crate) critic_fc: Linear,
    /// `(ih, hh)` of the LSTM cell.
    pub(crate) lstm: Option<(Linear, Linear)>,
    pub(crate) critic_head: Linear,
    pub(crate) vae: Option<Vae>,
    pub(crate) channel_vaes: Option<ChannelVaes>,
}

/// An agent's parameters, as the fixed-memory runtime reads them.
#[derive(Debug, Clone)]
pub struct FixedNet {
    pub(crate) vit: Vit,
    pub(crate) heads: Heads,
}

impl FixedNet {
    /// Copies `agent`'s parameters in f32. Only the ViT encoder is covered: the CNN baselines
    /// fly the candle runtime.
    pub fn read(agent: &Agent) -> Result<Self> {
        Self::read_as(agent, Precision::F32)
    }

    /// [`FixedNet::read`] with the encoder layers' dense weights at `precision`.
    pub fn read_as(agent: &Agent, precision: Precision) -> Result<Self> {
        agent.check_flyable()?;
        let EncoderNet::Vit(vit) = agent.encoder.net() else {
            return Err(ModelError::Config(
                "fixed-memory inference covers the ViT encoder; a CNN agent flies InferenceRuntime"
                    .into(),
            ));
        };
        let (s, cfg) = (agent.store(), vit.config().clone());
        let norm = match agent.encoder.obs_norm() {
            None => None,
            Some(n) => {
                let stats = n.stats()?;
                // ObsNorm::apply leaves the input as it is while no observation was counted
                // (`count <= 0`; a NaN count normalizes there, so it does here).
                let counted = stats.first().is_some_and(|r| r[0] > 0.0 || r[0].is_nan());
                counted.then(|| {
                    let (scale, shift) = stats
                        .iter()
                        .map(|r| {
                            let s = 1.0 / (r[2] + n.config().eps).sqrt();
                            (s, -r[1] * s)
                        })
                        .unzip();
                    InputNorm {
                        scale,
                        shift,
                        clip: n.config().clip,
                    }
                })
            }
        };
        let dense = |name: &str| Linear::read(s, name);
        let encoder = |name: &str| Linear::read_as(s, name, precision);
        let layers = (0..cfg.n_layers)
            .map(|i| {
                let p = format!("vit.layer{i}");
                Ok(EncoderLayer {
                    ln1: Norm::read(s, &format!("{p}.ln1"), cfg.ln_eps)?,
                    qkv: encoder(&format!("{p}.attn.qkv"))?,
                    out: encoder(&format!("{p}.attn.out"))?,
                    ln2: Norm::read(s, &format!("{p}.ln2"), cfg.ln_eps)?,
                    fc1: encoder(&format!("{p}.mlp.fc1"))?,
                    fc2: encoder(&format!("{p}.mlp.fc2"))?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let vit = Vit {
            norm,
            lidar: dense("vit.tok_lidar.proj")?,
            camera: dense("vit.tok_rgbd.proj")?,
            imu: [dense("vit.tok_imu.fc1")?, dense("vit.tok_imu.fc2")?],
            radiation: [
                dense("vit.tok_radiation.fc1")?,
                dense("vit.tok_radiation.fc2")?,
            ],
            pos: read(s, "vit.pos_embed")?.0,
            layers,
            ln_f: Norm::read(s, "vit.ln_f", cfg.ln_eps)?,
            cfg,
        };
        let vae = match agent.vae {
            None => None,
            Some(_) => Some(Vae {
                enc: dense("vae.enc")?,
                mu: dense("vae.mu")?,
                logvar: dense("vae.logvar")?,
                dec1: dense("vae.dec1")?,
                dec2: dense("vae.dec2")?,
            }),
        };
        let channel_vaes = match agent.channel_vaes {
            None => None,
            Some(_) => {
                let g = |part: &str| GroupLinear::read(s, &format!("channel_vae.{part}"));
                Some(ChannelVaes {
                    enc: g("enc")?,
                    mu: g("mu")?,
                    logvar: g("logvar")?,
                    dec1: g("dec1")?,
                    dec2: g("dec2")?,
                })
            }
        };
        let lstm = match agent.critic.has_lstm() {
            true => Some((dense("critic.lstm.ih")?, dense("critic.lstm.hh")?)),
            false => None,
        };
        let heads = Heads {
            actor_fc: dense("actor.fc")?,
            actor_mean: dense("actor.mean")?,
            critic_fc: dense("critic.fc")?,
            lstm,
            critic_head: dense("critic.head")?,
            vae,
            channel_vaes,
        };
        Ok(FixedNet { vit, heads })
    }

    /// Refuses a network whose config cannot describe it or whose small buffers do not have
    /// the widths the layers read (the config's own checks, the input normalization's groups,
    /// each norm's γ and β).
    pub fn validate(&self) -> Result<()> {
        let v = &self.vit;
        v.cfg.validate()?;
        let groups = 1 + v.cfg.camera_channels;
        if let Some(n) = &v.norm {
            if n.scale.len() != groups || n.shift.len() != groups {
                return Err(ModelError::Config(format!(
                    "fixed-memory input normalization: {} / {} values for {groups} groups",
                    n.scale.len(),
                    n.shift.len()
                )));
            }
        }
        let norms = v
            .layers
            .iter()
            .flat_map(|l| [&l.ln1, &l.ln2])
            .chain([&v.ln_f]);
        for n in norms {
            if n.gamma.len() != v.cfg.d_model || n.beta.len() != v.cfg.d_model {
                return Err(ModelError::Config("fixed-memory layer norm width".into()));
            }
        }
        Ok(())
    }

    /// Every parameter buffer, by name (a dense weight is its packed `[in, out]` copy,
    /// `<name>.weight_packed`, or its int8 words, scales and sums): what a weight scrub digests
    /// and a radiation upset can hit. Collected from [`FixedNet::visit_regions`].
    pub fn regions_mut(&mut self) -> Vec<(String, &mut [f32])> {
        let mut out = Vec::new();
        self.visit_regions(&mut |name, r| out.push((name.to_string(), r)));
        out
    }

    /// Visits every parameter buffer in one fixed order with its name, allocating nothing (the
    /// housekeeping scrub's walk; names are formatted only where they are shown).
    pub fn visit_regions<'a>(&'a mut self, f: &mut dyn FnMut(RegionName, &'a mut [f32])) {
        let top = RegionName::top;
        let FixedNet { vit, heads } = self;
        if let Some(n) = &mut vit.norm {
            f(top("obs_norm").part("scale"), &mut n.scale[..]);
            f(top("obs_norm").part("shift"), &mut n.shift[..]);
        }
        vit.lidar.visit(top("vit.tok_lidar.proj"), f);
        vit.camera.visit(top("vit.tok_rgbd.proj"), f);
        let [imu1, imu2] = &mut vit.imu;
        imu1.visit(top("vit.tok_imu.fc1"), f);
        imu2.visit(top("vit.tok_imu.fc2"), f);
        let [rad1, rad2] = &mut vit.radiation;
        rad1.visit(top("vit.tok_radiation.fc1"), f);
        rad2.visit(top("vit.tok_radiation.fc2"), f);
        f(top("vit.pos_embed"), &mut vit.pos[..]);
        for (i, l) in vit.layers.iter_mut().enumerate() {
            let at = |base| RegionName::layer(i, base);
            l.ln1.visit(at("ln1"), f);
            l.qkv.visit(at("attn.qkv"), f);
            l.out.visit(at("attn.out"), f);
            l.ln2.visit(at("ln2"), f);
            l.fc1.visit(at("mlp.fc1"), f);
            l.fc2.visit(at("mlp.fc2"), f);
        }
        vit.ln_f.visit(top("vit.ln_f"), f);
        heads.actor_fc.visit(top("actor.fc"), f);
        heads.actor_mean.visit(top("actor.mean"), f);
        heads.critic_fc.visit(top("critic.fc"), f);
        if let Some((ih, hh)) = &mut heads.lstm {
            ih.visit(top("critic.lstm.ih"), f);
            hh.visit(top("critic.lstm.hh"), f);
        }
        heads.critic_head.visit(top("critic.head"), f);
        if let Some(v) = &mut heads.vae {
            for (name, l) in [
                ("vae.enc", &mut v.enc),
                ("vae.mu", &mut v.mu),
                ("vae.logvar", &mut v.logvar),
                ("vae.dec1", &mut v.dec1),
                ("vae.dec2", &mut v.dec2),
            ] {
                l.visit(top(name), f);
            }
        }
        if let Some(v) = &mut heads.channel_vaes {
            for (name, l) in [
                ("channel_vae.enc", &mut v.enc),
                ("channel_vae.mu", &mut v.mu),
                ("channel_vae.logvar", &mut v.logvar),
                ("channel_vae.dec1", &mut v.dec1),
                ("channel_vae.dec2", &mut v.dec2),
            ] {
                f(top(name).part("weight_packed"), &mut l.w);
                f(top(name).part("bias"), &mut l.b);
            }
        }
    }

    /// Bytes of parameters held.
    pub fn bytes(&self) -> usize {
        let v = &self.vit;
        let norm = v
            .norm
            .as_ref()
            .map_or(0, |n| 4 * (n.scale.len() + n.shift.len()));
        let layers: usize = v
            .layers
            .iter()
            .map(|l| {
                l.ln1.bytes()
                    + l.qkv.bytes()
                    + l.out.bytes()
                    + l.ln2.bytes()
                    + l.fc1.bytes()
                    + l.fc2.bytes()
            })
            .sum();
        let vit = norm
            + v.lidar.bytes()
            + v.camera.bytes()
            + v.imu
                .iter()
                .chain(&v.radiation)
                .map(Linear::bytes)
                .sum::<usize>()
            + 4 * v.pos.len()
            + layers
            + v.ln_f.bytes();
        let h = &self.heads;
        let vae = h.vae.as_ref().map_or(0, |v| {
            [&v.enc, &v.mu, &v.logvar, &v.dec1, &v.dec2]
                .iter()
                .map(|l| l.bytes())
                .sum()
        });
        let channel = h.channel_vaes.as_ref().map_or(0, |v| {
            [&v.enc, &v.mu, &v.logvar, &v.dec1, &v.dec2]
                .iter()
                .map(|l| l.bytes())
                .sum()
        });
        let lstm = h.lstm.as_ref().map_or(0, |(a, b)| a.bytes() + b.bytes());
        vit + h.actor_fc.bytes()
            + h.actor_mean.bytes()
            + h.critic_fc.bytes()
            + lstm
            + h.critic_head.bytes()
            + vae
            + channel
    }
}
