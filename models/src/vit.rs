//! The Transformer Perception Module (TPM): tokenizers, learned positional embeddings, a pre-norm
//! ViT encoder and mean pooling to z_perct (SPEC §3).

use candle_core::Tensor;
use fsw::icd::NUM_CHANNELS;

use crate::config::PerceptionConfig;
use crate::error::Result;
use crate::kernels;
use crate::layers::{gelu, softmax_last, Dense, LayerNorm};
use crate::params::{Init, ParamStore};
use crate::tokenizers::{CameraTokenizer, LidarTokenizer, PerceptionInput, VectorTokenizer};

/// Multi-head self-attention with fused Q, K, V projection.
#[derive(Debug, Clone)]
pub struct MultiHeadAttention {
    qkv: Dense,
    out: Dense,
    n_heads: usize,
    d_k: usize,
}

impl MultiHeadAttention {
    fn new(store: &mut ParamStore, name: &str, d: usize, n_heads: usize) -> Result<Self> {
        Ok(MultiHeadAttention {
            qkv: Dense::new(store, &format!("{name}.qkv"), d, 3 * d)?,
            out: Dense::new(store, &format!("{name}.out"), d, d)?,
            n_heads,
            d_k: d / n_heads,
        })
    }

    /// `[B, T, d]` → (`[B, T, d]`, attention weights `[B, heads, T, T]` when `want_attn`).
    fn forward(&self, x: &Tensor, want_attn: bool) -> Result<(Tensor, Option<Tensor>)> {
        let (b, t, d) = x.dims3()?;
        let qkv = self.qkv.forward(x)?;
        if kernels::fused_enabled() {
            let ctx = kernels::attention(&qkv, self.n_heads)?;
            let attn = match want_attn {
                true => Some(kernels::attention_weights(&qkv, self.n_heads)?),
                false => None,
            };
            return Ok((self.out.forward(&ctx)?, attn));
        }
        let qkv = qkv
            .reshape((b, t, 3, self.n_heads, self.d_k))?
            .permute((2, 0, 3, 1, 4))?;
        let q = qkv.get(0)?.contiguous()?;
        let k = qkv.get(1)?.contiguous()?;
        let v = qkv.get(2)?.contiguous()?;
        let scores = (q.matmul(&k.t()?)? * (1.0 / (self.d_k as f64).sqrt()))?;
        let attn = softmax_last(&scores)?;
        let ctx = attn.matmul(&v)?.transpose(1, 2)?.reshape((b, t, d))?;
        Ok((self.out.forward(&ctx)?, want_attn.then_some(attn)))
    }
}

/// One pre-norm encoder layer: x + MHSA(LN(x)), then x + MLP(LN(x)) with GELU.
#[derive(Debug, Clone)]
pub struct EncoderLayer {
    ln1: LayerNorm,
    attn: MultiHeadAttention,
    ln2: LayerNorm,
    fc1: Dense,
    fc2: Dense,
}

impl EncoderLayer {
    fn new(store: &mut ParamStore, name: &str, cfg: &PerceptionConfig) -> Result<Self> {
        let d = cfg.d_model;
        Ok(EncoderLayer {
            ln1: LayerNorm::new(store, &format!("{name}.ln1"), d, cfg.ln_eps)?,
            attn: MultiHeadAttention::new(store, &format!("{name}.attn"), d, cfg.n_heads)?,
            ln2: LayerNorm::new(store, &format!("{name}.ln2"), d, cfg.ln_eps)?,
            fc1: Dense::new(store, &format!("{name}.mlp.fc1"), d, cfg.d_ff)?,
            fc2: Dense::new(store, &format!("{name}.mlp.fc2"), cfg.d_ff, d)?,
        })
    }

    fn forward(&self, x: &Tensor, want_attn: bool) -> Result<(Tensor, Option<Tensor>)> {
        let (a, attn) = self.attn.forward(&self.ln1.forward(x)?, want_attn)?;
        let x = (x + a)?;
        let h = gelu(&self.fc1.forward(&self.ln2.forward(&x)?)?)?;
        Ok(((&x + self.fc2.forward(&h)?)?, attn))
    }
}

/// Token index ranges of each modality in the full sequence, in [`Channel`] order.
pub fn token_ranges(cfg: &PerceptionConfig) -> [std::ops::Range<usize>; NUM_CHANNELS] {
    let l = cfg.lidar_tokens();
    let c = cfg.camera_tokens();
    [0..l, l..l + c, l + c..l + c + 1, l + c + 1..l + c + 2]
}

/// Share of attention each modality receives, per sample: the layer's weights `[B, H, T, T]`
/// averaged over heads and query tokens, summed over each modality's key tokens. Each row sums
/// to 1 (the "which sensor is the network looking at" view of the attention maps).
pub fn modality_attention(
    cfg: &PerceptionConfig,
    attn: &Tensor,
) -> Result<Vec<[f32; NUM_CHANNELS]>> {
    let (b, _, t, t2) = attn.dims4()?;
    if t != cfg.num_tokens() || t2 != t {
        return Err(crate::error::ModelError::Input {
            name: "attention",
            reason: format!("{t}x{t2} weights for a {}-token sequence", cfg.num_tokens()),
        });
    }
    // [B, T] attention received by each key token.
    let received = attn.mean(1)?.mean(1)?.to_vec2::<f32>()?;
    Ok(received
        .iter()
        .take(b)
        .map(|row| {
            let mut share = [0.0; NUM_CHANNELS];
            for (c, r) in token_ranges(cfg).into_iter().enumerate() {
                share[c] = row[r].iter().sum();
            }
            share
        })
        .collect())
}

/// The TPM. Parameters live under `vit.`.
#[derive(Debug, Clone)]
pub struct PerceptionModule {
    cfg: PerceptionConfig,
    lidar: LidarTokenizer,
    camera: CameraTokenizer,
    imu: VectorTokenizer,
    radiation: VectorTokenizer,
    pos: Tensor,
    layers: Vec<EncoderLayer>,
    ln_f: LayerNorm,
}

impl PerceptionModule {
    /// Builds the TPM with parameters registered in `store` under `vit.`.
    pub fn new(store: &mut ParamStore, cfg: &PerceptionConfig) -> Result<Self> {
        cfg.validate()?;
        let d = cfg.d_model;
        let lidar = LidarTokenizer::new(store, "vit.tok_lidar", cfg)?;
        let camera = CameraTokenizer::new(store, "vit.tok_rgbd", cfg)?;
        let imu = VectorTokenizer::new(store, "vit.tok_imu", cfg.imu_features, d)?;
        let radiation =
            VectorTokenizer::new(store, "vit.tok_radiation", cfg.radiation_features, d)?;
        let pos = store.param(
            "vit.pos_embed",
            &[1, cfg.num_tokens(), d],
            Init::Normal(0.02),
        )?;
        let layers = (0..cfg.n_layers)
            .map(|i| EncoderLayer::new(store, &format!("vit.layer{i}"), cfg))
            .collect::<Result<Vec<_>>>()?;
        let ln_f = LayerNorm::new(store, "vit.ln_f", d, cfg.ln_eps)?;
        Ok(PerceptionModule {
            cfg: cfg.clone(),
            lidar,
            camera,
            imu,
            radiation,
            pos,
            layers,
            ln_f,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PerceptionConfig {
        &self.cfg
    }

    /// The tokens of each modality with their positional embeddings, `[B, T_c, d]` each.
    pub fn tokens(&self, input: &PerceptionInput) -> Result<[Tensor; NUM_CHANNELS]> {
        let c = &self.cfg;
        input.check(
            c.lidar_grid,
            c.camera_res,
            c.camera_channels,
            c.imu_features,
            c.radiation_features,
        )?;
        let raw = [
            self.lidar.forward(&input.lidar)?,
            self.camera.forward(&input.camera)?,
            self.imu.forward(&input.imu)?,
            self.radiation.forward(&input.radiation)?,
        ];
        let ranges = token_ranges(c);
        let mut out = Vec::with_capacity(NUM_CHANNELS);
        for (tok, r) in raw.into_iter().zip(ranges) {
            let pos = self.pos.narrow(1, r.start, r.len())?;
            out.push(tok.broadcast_add(&pos)?);
        }
        // Exactly NUM_CHANNELS tensors were pushed above.
        out.try_into()
            .map_err(|_| crate::error::ModelError::Config("token count".into()))
    }

    /// Encodes a token sequence `[B, T, d]` → (z `[B, d]`, per-layer attention `[B, H, T, T]`).
    pub fn encode(&self, tokens: &Tensor) -> Result<(Tensor, Vec<Tensor>)> {
        self.encode_with(tokens, true)
    }

    /// z `[B, d]` of a token sequence, without the attention maps (what training needs).
    pub fn encode_z(&self, tokens: &Tensor) -> Result<Tensor> {
        Ok(self.encode_with(tokens, false)?.0)
    }

    fn encode_with(&self, tokens: &Tensor, want_attn: bool) -> Result<(Tensor, Vec<Tensor>)> {
        let (h, attn) = self.hidden_with(tokens, want_attn)?;
        Ok((h.mean(1)?, attn))
    }

    /// The last layer's normalized tokens `[B, T, d]`, which z_perct pools.
    pub fn hidden(&self, tokens: &Tensor) -> Result<Tensor> {
        Ok(self.hidden_with(tokens, false)?.0)
    }

    fn hidden_with(&self, tokens: &Tensor, want_attn: bool) -> Result<(Tensor, Vec<Tensor>)> {
        let mut x = tokens.clone();
        let mut attn = Vec::with_capacity(self.layers.len());
        for layer in &self.layers {
            let (y, a) = layer.forward(&x, want_attn)?;
            x = y;
            attn.extend(a);
        }
        Ok((self.ln_f.forward(&x)?, attn))
    }

    /// z_perct `[B, d]` from all 186 (paper) tokens.
    pub fn forward(&self, input: &PerceptionInput) -> Result<Tensor> {
        self.z_from_tokens(&self.tokens(input)?)
    }

    /// z_perct from [`Self::tokens`]' output.
    pub fn z_from_tokens(&self, toks: &[Tensor; NUM_CHANNELS]) -> Result<Tensor> {
        self.encode_z(&Tensor::cat(toks, 1)?)
    }

    /// z_perct plus every layer's attention weights `[B, H, T, T]` (rows sum to 1), for
    /// attention maps; tokens are in [`token_ranges`] order.
    pub fn forward_with_attention(&self, input: &PerceptionInput) -> Result<(Tensor, Vec<Tensor>)> {
        let toks = self.tokens(input)?;
        let all = Tensor::cat(&toks, 1)?;
        self.encode(&all)
    }

    /// z_perct and each modality's latent `z_c` from one pass over [`Self::tokens`]' output:
    /// the last layer's tokens pooled over the whole sequence and over each modality's own tokens
    /// ([`token_ranges`]). An IMU or radiation latent is its one token, which has attended to
    /// every other modality on the way up; z_perct is the token-count-weighted mean of the four.
    pub fn pooled_from_tokens(
        &self,
        toks: &[Tensor; NUM_CHANNELS],
    ) -> Result<(Tensor, [Tensor; NUM_CHANNELS])> {
        let h = self.hidden(&Tensor::cat(toks, 1)?)?;
        let [a, b, c, d] = token_ranges(&self.cfg);
        let pool = |r: std::ops::Range<usize>| h.narrow(1, r.start, r.len())?.mean(1);
        Ok((h.mean(1)?, [pool(a)?, pool(b)?, pool(c)?, pool(d)?]))
    }
}
