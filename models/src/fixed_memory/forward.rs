//! The decision's steps on the workspace, in the order and with the arithmetic of the candle
//! modules they mirror (`tokenizers.rs`, `vit.rs`, `actor_critic.rs`, `vae.rs`,
//! `channel_vae.rs`). Every buffer is taken at the length the step writes ([`take`]).

use fsw::icd::{ACTION_DIM, NUM_CHANNELS};

use crate::config::PerceptionConfig;
use crate::features::{imu_features, radiation_features, Observation};
use crate::kernels::gelu::gelu_in_place;
use crate::kernels::layer_norm::forward_rows;
use crate::kernels::softmax::softmax_rows;
use crate::vit::token_ranges;

use super::gemm::{self, matmul, pack, Operand, Panels};
use super::helper::Helper;
use super::net::{
    ChannelVaes, EncoderLayer, GroupLinear, Heads, InputNorm, Linear, Norm, Vae, Vit,
};
use super::{take, Workspace, WorkspaceError};

type Step<T = ()> = Result<T, WorkspaceError>;

/// `ObsNorm::apply` on one value of group `g` (0 the LiDAR, 1 + c camera channel c): the
/// affine map, then the clip as candle's `clamp` compares (a NaN stays NaN, and the decision
/// is then refused as non-finite, as the candle runtime refuses it).
#[inline(always)]
fn normalized(norm: Option<&InputNorm>, g: usize, v: f32) -> f32 {
    match norm {
        None => v,
        Some(n) => {
            let v = v * n.scale[g] + n.shift[g];
            let v = if v < -n.clip { -n.clip } else { v };
            if v > n.clip {
                n.clip
            } else {
                v
            }
        }
    }
}

/// The four modalities' tokens plus their positional embeddings into `ws.x` `[T, d]`.
pub fn tokens(vit: &Vit, obs: &Observation<'_>, ws: &mut Workspace) -> Step {
    let c = &vit.cfg;
    let d = c.d_model;
    let [la, ca, imu, rad] = token_ranges(c);
    let x = take("tokens", &mut ws.x, c.num_tokens() * d)?;
    let norm = vit.norm.as_ref();
    // LiDAR: `[X, Y, Z]` cut into patches, tokens x-major, each patch's cells x-major
    // (LidarTokenizer's reshape and permute).
    let [_, gy, gz] = c.lidar_grid;
    let [px, py, pz] = c.lidar_patch;
    let (ny, nz) = (gy / py, gz / pz);
    let plen = c.lidar_patch_len();
    let patches = take("lidar patches", &mut ws.patches, la.len() * plen)?;
    for (t, row) in patches.chunks_exact_mut(plen).enumerate() {
        let (ix, iy, iz) = (t / (ny * nz), (t / nz) % ny, t % nz);
        let mut e = 0;
        for dx in 0..px {
            for dy in 0..py {
                let base = ((ix * px + dx) * gy + iy * py + dy) * gz + iz * pz;
                // The observation holds X·Y·Z values (validate_observation).
                for &v in &obs.lidar[base..base + pz] {
                    row[e] = normalized(norm, 0, v);
                    e += 1;
                }
            }
        }
    }
    vit.lidar.forward(
        "lidar tokens",
        &mut x[la.start * d..la.end * d],
        patches,
        la.len(),
    )?;
    // RGB-D: p × p × C patches, row-major (CameraTokenizer's reshape and permute).
    let (w, p, ch) = (c.camera_res[0], c.camera_patch, c.camera_channels);
    let nw = w / p;
    let plen = c.camera_patch_len();
    let patches = take("camera patches", &mut ws.patches, ca.len() * plen)?;
    for (t, row) in patches.chunks_exact_mut(plen).enumerate() {
        let (ih, iw) = (t / nw, t % nw);
        for dy in 0..p {
            let base = ((ih * p + dy) * w + iw * p) * ch;
            let src = &obs.camera[base..base + p * ch];
            let dst = &mut row[dy * p * ch..(dy + 1) * p * ch];
            for (i, (o, &v)) in dst.iter_mut().zip(src).enumerate() {
                *o = normalized(norm, 1 + i % ch, v);
            }
        }
    }
    vit.camera.forward(
        "camera tokens",
        &mut x[ca.start * d..ca.end * d],
        patches,
        ca.len(),
    )?;
    // The vector tokens: fc1 → GELU → fc2, one row each.
    let hidden = take("vector token hidden", &mut ws.token_hidden, d)?;
    let imu_in = imu_features(&obs.imu, &obs.nav);
    vector_token(
        &vit.imu,
        &imu_in,
        hidden,
        &mut x[imu.start * d..imu.end * d],
    )?;
    let rad_in = radiation_features(&obs.radiation);
    vector_token(
        &vit.radiation,
        &rad_in,
        hidden,
        &mut x[rad.start * d..rad.end * d],
    )?;
    let pos =
        vit.pos
            .get(..x.len())
            .ok_or(WorkspaceError::new("positions", x.len(), vit.pos.len()))?;
    for (v, &p) in x.iter_mut().zip(pos) {
        *v += p;
    }
    Ok(())
}

fn vector_token(fc: &[Linear; 2], input: &[f32], hidden: &mut [f32], out: &mut [f32]) -> Step {
    fc[0].forward("vector token fc1", hidden, input, 1)?;
    gelu_in_place(hidden);
    fc[1].forward("vector token fc2", out, hidden, 1)
}

fn layer_norm(op: &'static str, norm: &Norm, y: &mut [f32], x: &[f32]) -> Step {
    let d = norm.gamma.len();
    if y.len() != x.len() || d == 0 || !x.len().is_multiple_of(d) {
        return Err(WorkspaceError::new(op, x.len(), y.len()));
    }
    forward_rows(y, x, &norm.gamma, &norm.beta, norm.eps);
    Ok(())
}

/// One pre-norm layer on `ws.x`: x + MHSA(LN(x)), then x + MLP(LN(x)). Everything but
/// the attention's keys and values is row by row, so the tokens are split in two at `mid`
/// and the halves run side by side on `helper` (or one after the other without it): LN1 and
/// the QKV projection, then every head's keys and values packed once, then the attention of
/// each half's queries, the output projection, the residual, LN2, the MLP and its residual.
/// Each row is computed the same way in either half, so the split changes no bit.
pub fn encoder_layer(
    l: &EncoderLayer,
    c: &PerceptionConfig,
    ws: &mut Workspace,
    mut helper: Option<&mut Helper>,
) -> Step {
    let (t, d) = (c.num_tokens(), c.d_model);
    let mid = if helper.is_some() { t.div_ceil(2) } else { t };
    let x = take("residual", &mut ws.x, t * d)?;
    let h = take("layer norm", &mut ws.h, t * d)?;
    let qkv = take("qkv", &mut ws.qkv, t * 3 * d)?;
    {
        let ((x0, x1), (h0, h1)) = (x.split_at(mid * d), h.split_at_mut(mid * d));
        let (q0, q1) = qkv.split_at_mut(mid * 3 * d);
        join(
            helper.as_deref_mut(),
            || project_rows(l, x0, h0, q0, mid),
            || project_rows(l, x1, h1, q1, t - mid),
        )?;
    }
    let kv = take(
        "keys and values",
        &mut ws.kv,
        c.n_heads * 2 * head_packed_len(c),
    )?;
    pack_heads(c, qkv, kv)?;
    let a = take("sublayer out", &mut ws.a, t * d)?;
    let ctx = take("context", &mut ws.ctx, t * d)?;
    let ff = take("mlp hidden", &mut ws.ff, t * c.d_ff)?;
    let s0 = take("attention scores", &mut ws.scores, mid * t)?;
    let s1 = take("attention scores", &mut ws.scores_helper, (t - mid) * t)?;
    let (qkv, kv) = (&*qkv, &*kv);
    let (x0, x1) = x.split_at_mut(mid * d);
    let (h0, h1) = h.split_at_mut(mid * d);
    let (a0, a1) = a.split_at_mut(mid * d);
    let (c0, c1) = ctx.split_at_mut(mid * d);
    let (f0, f1) = ff.split_at_mut(mid * c.d_ff);
    let first = Rows {
        x: x0,
        h: h0,
        a: a0,
        ctx: c0,
        ff: f0,
        scores: s0,
    };
    let second = Rows {
        x: x1,
        h: h1,
        a: a1,
        ctx: c1,
        ff: f1,
        scores: s1,
    };
    join(
        helper,
        || finish_rows(l, c, 0, qkv, kv, first),
        || finish_rows(l, c, mid, qkv, kv, second),
    )
}

/// `a` here and `b` on the helper, or both here in turn.
fn join(
    helper: Option<&mut Helper>,
    a: impl FnOnce() -> Step,
    b: impl FnOnce() -> Step + Send,
) -> Step {
    match helper {
        Some(helper) => {
            let (ra, rb) = helper.join(a, b);
            ra.and(rb)
        }
        None => a().and_then(|()| b()),
    }
}

/// LN1 of `n` rows of the residual stream and their QKV projection.
fn project_rows(l: &EncoderLayer, x: &[f32], h: &mut [f32], qkv: &mut [f32], n: usize) -> Step {
    if n == 0 {
        return Ok(());
    }
    layer_norm("ln1", &l.ln1, h, x)?;
    l.qkv.forward("qkv", qkv, h, n)
}

/// One head's packed Kᵀ `[d_k, T]` or V `[T, d_k]`: the larger of the two.
fn head_packed_len(c: &PerceptionConfig) -> usize {
    let (t, dk) = (c.num_tokens(), c.d_model / c.n_heads.max(1));
    gemm::packed_len(dk, t).max(gemm::packed_len(t, dk))
}

/// Every head's Kᵀ and V packed, head `h` at `2h · len` (keys) and `(2h + 1) · len` (values);
/// Q, K and V are the column blocks `[0, d)`, `[d, 2d)`, `[2d, 3d)` of `qkv`, head `h` at
/// `h·d_k` in each (the `(T, 3, heads, d_k)` layout of `kernels::attention`).
fn pack_heads(c: &PerceptionConfig, qkv: &[f32], kv: &mut [f32]) -> Step {
    let (t, d) = (c.num_tokens(), c.d_model);
    let dk = d / c.n_heads.max(1);
    let len = head_packed_len(c);
    for (head, pair) in kv.chunks_exact_mut(2 * len).enumerate() {
        let (keys, values) = pair.split_at_mut(len);
        let at = |col: usize| Operand {
            data: &qkv[col..],
            ld: 3 * d,
        };
        pack("keys", keys, at(d + head * dk), (dk, t), true)?;
        pack("values", values, at(2 * d + head * dk), (t, dk), false)?;
    }
    Ok(())
}

/// One half's rows of every buffer the second part of a layer writes.
struct Rows<'a> {
    x: &'a mut [f32],
    h: &'a mut [f32],
    a: &'a mut [f32],
    ctx: &'a mut [f32],
    ff: &'a mut [f32],
    scores: &'a mut [f32],
}

/// The rows from `r0` (as many as `rows.x` holds): each head's `softmax(Q Kᵀ / √d_k) V` for
/// these queries into their columns of `ctx`, then the output projection, the residual, LN2,
/// the MLP and its residual.
fn finish_rows(
    l: &EncoderLayer,
    c: &PerceptionConfig,
    r0: usize,
    qkv: &[f32],
    kv: &[f32],
    rows: Rows<'_>,
) -> Step {
    let (t, d) = (c.num_tokens(), c.d_model);
    let n = rows.x.len() / d.max(1);
    if n == 0 {
        return Ok(());
    }
    let dk = d / c.n_heads.max(1);
    let scale = 1.0 / (dk as f32).sqrt();
    let len = head_packed_len(c);
    for (head, pair) in kv.chunks_exact(2 * len).enumerate() {
        let (keys, values) = pair.split_at(len);
        let q = Operand {
            data: &qkv[r0 * 3 * d + head * dk..],
            ld: 3 * d,
        };
        let keys = Panels {
            data: keys,
            depth: dk,
            cols: t,
        };
        matmul("scores", n, rows.scores, t, q, keys, None)?;
        rows.scores.iter_mut().for_each(|s| *s *= scale);
        softmax_rows(rows.scores, t);
        let p = Operand {
            data: rows.scores,
            ld: t,
        };
        let values = Panels {
            data: values,
            depth: t,
            cols: dk,
        };
        matmul("context", n, &mut rows.ctx[head * dk..], d, p, values, None)?;
    }
    l.out.forward("attention out", rows.a, rows.ctx, n)?;
    rows.x
        .iter_mut()
        .zip(rows.a.iter())
        .for_each(|(v, &u)| *v += u);
    layer_norm("ln2", &l.ln2, rows.h, rows.x)?;
    l.fc1.forward("mlp fc1", rows.ff, rows.h, n)?;
    gelu_in_place(rows.ff);
    l.fc2.forward("mlp fc2", rows.a, rows.ff, n)?;
    rows.x
        .iter_mut()
        .zip(rows.a.iter())
        .for_each(|(v, &u)| *v += u);
    Ok(())
}

/// The final norm into `ws.h`, z_perct its mean over the tokens and, when asked, each
/// modality's latent the mean over its own tokens (`PerceptionModule::pooled_from_tokens`).
pub fn pool(vit: &Vit, ws: &mut Workspace, channels: bool) -> Step {
    let c = &vit.cfg;
    let (t, d) = (c.num_tokens(), c.d_model);
    let x = take("residual", &mut ws.x, t * d)?;
    let h = take("final norm", &mut ws.h, t * d)?;
    layer_norm("ln_f", &vit.ln_f, h, x)?;
    mean_rows(h, d, 0..t, take("z_perct", &mut ws.z, d)?);
    if channels {
        let zc = take("channel latents", &mut ws.z_channel, NUM_CHANNELS * d)?;
        for (r, out) in token_ranges(c).into_iter().zip(zc.chunks_exact_mut(d)) {
            mean_rows(h, d, r, out);
        }
    }
    Ok(())
}

/// `out = (Σ_rows h[r]) · (1/n)`: candle's `mean`, a sum scaled by the reciprocal count.
fn mean_rows(h: &[f32], d: usize, rows: std::ops::Range<usize>, out: &mut [f32]) {
    let inv = (1.0 / rows.len().max(1) as f64) as f32;
    out.fill(0.0);
    for row in h[rows.start * d..rows.end * d].chunks_exact(d) {
        out.iter_mut().zip(row).for_each(|(o, &v)| *o += v);
    }
    out.iter_mut().for_each(|o| *o *= inv);
}

fn sigmoid(v: f32) -> f32 {
    // candle_nn::ops::sigmoid's form.
    1.0 / ((-v).exp() + 1.0)
}

/// `tanh(x Wᵀ + b)` of one row into the first `out_dim` values of `buf`.
fn dense_tanh<'a>(
    op: &'static str,
    l: &Linear,
    buf: &'a mut [f32],
    x: &[f32],
) -> Step<&'a mut [f32]> {
    let y = take(op, buf, l.out_dim())?;
    l.forward(op, y, x, 1)?;
    y.iter_mut().for_each(|v| *v = v.tanh());
    Ok(y)
}

/// The actor's mean clipped to ±1 and the critic's value; the LSTM's next state is left in
/// `ws.h_next`, `ws.c_next` (the caller keeps it once the decision succeeds).
pub fn policy(
    heads: &Heads,
    ws: &mut Workspace,
    state_h: &[f32],
    state_c: &[f32],
) -> Step<([f32; ACTION_DIM], f32)> {
    let z = &ws.z[..];
    let ah = dense_tanh("actor fc", &heads.actor_fc, &mut ws.actor_hidden, z)?;
    let mean = take("action", &mut ws.action, ACTION_DIM)?;
    heads.actor_mean.forward("actor mean", mean, ah, 1)?;
    let mut action = [0.0; ACTION_DIM];
    for (a, &m) in action.iter_mut().zip(mean.iter()) {
        *a = m.clamp(-1.0, 1.0);
    }
    let ch = dense_tanh("critic fc", &heads.critic_fc, &mut ws.critic_hidden, z)?;
    let value = take("value", &mut ws.value, 1)?;
    match &heads.lstm {
        None => heads.critic_head.forward("critic head", value, ch, 1)?,
        Some((ih, hh)) => {
            let n = hh.in_dim();
            let g = take("lstm gates", &mut ws.gates, 4 * n)?;
            let g2 = take("lstm recurrent gates", &mut ws.gates_hh, 4 * n)?;
            ih.forward("lstm ih", g, ch, 1)?;
            hh.forward("lstm hh", g2, state_h, 1)?;
            g.iter_mut().zip(g2.iter()).for_each(|(a, &b)| *a += b);
            let h_next = take("lstm h", &mut ws.h_next, n)?;
            let c_next = take("lstm c", &mut ws.c_next, n)?;
            if state_c.len() != n {
                return Err(WorkspaceError::new("lstm state", n, state_c.len()));
            }
            for j in 0..n {
                let (i, f) = (sigmoid(g[j]), sigmoid(g[n + j]));
                let (cand, o) = (g[2 * n + j].tanh(), sigmoid(g[3 * n + j]));
                let c = f * state_c[j] + i * cand;
                c_next[j] = c;
                h_next[j] = o * c.tanh();
            }
            heads.critic_head.forward("critic head", value, h_next, 1)?;
        }
    }
    Ok((action, value[0]))
}

/// One layer of a VAE as its score runs it: `y` from one row `x`.
type Layer<'a> = &'a dyn Fn(&'static str, &mut [f32], &[f32]) -> Step;

/// The workspace buffers a VAE's score writes.
struct VaeBuffers<'a> {
    hidden: &'a mut [f32],
    mu: &'a mut [f32],
    logvar: &'a mut [f32],
    dec: &'a mut [f32],
    out: &'a mut [f32],
}

impl<'a> VaeBuffers<'a> {
    fn of(
        hidden: &'a mut Vec<f32>,
        mu: &'a mut Vec<f32>,
        logvar: &'a mut Vec<f32>,
        dec: &'a mut Vec<f32>,
        out: &'a mut Vec<f32>,
    ) -> Self {
        VaeBuffers {
            hidden,
            mu,
            logvar,
            dec,
            out,
        }
    }
}

fn relu(v: &mut [f32]) {
    v.iter_mut().for_each(|v| *v = v.max(0.0));
}

/// One VAE's score of `z` through its five layers (encoder, μ, log σ², decoder hidden,
/// reconstruction) of widths `(hidden, latent, z)`: reconstruction error plus KL at w = μ
/// (`vae::recon_and_kl` without noise).
fn score(
    [enc, mu, logvar, dec1, dec2]: [Layer<'_>; 5],
    (hidden, latent, zdim): (usize, usize, usize),
    z: &[f32],
    b: VaeBuffers<'_>,
) -> Step<f32> {
    let h = take("vae hidden", b.hidden, hidden)?;
    enc("vae enc", h, z)?;
    relu(h);
    let m = take("vae mu", b.mu, latent)?;
    mu("vae mu", m, h)?;
    let lv = take("vae logvar", b.logvar, latent)?;
    logvar("vae logvar", lv, h)?;
    let d = take("vae dec", b.dec, hidden)?;
    dec1("vae dec1", d, m)?;
    relu(d);
    let out = take("vae out", b.out, zdim)?;
    dec2("vae dec2", out, d)?;
    let err: f32 = z
        .iter()
        .zip(out.iter())
        .map(|(&a, &r)| (a - r) * (a - r))
        .sum();
    let kl: f32 = m
        .iter()
        .zip(lv.iter())
        .map(|(&m, &lv)| (m * m + lv.exp()) - 1.0 - lv)
        .sum();
    Ok(err + kl * 0.5)
}

/// A dense layer applied to one row.
fn row(l: &Linear) -> impl Fn(&'static str, &mut [f32], &[f32]) -> Step + '_ {
    move |op, y, x| l.forward(op, y, x, 1)
}

/// Group `g` of a grouped layer applied to one row.
fn group(l: &GroupLinear, g: usize) -> impl Fn(&'static str, &mut [f32], &[f32]) -> Step + '_ {
    move |op, y, x| l.forward(op, g, y, x)
}

/// The paper VAE's score of `ws.z`.
pub fn vae_score(vae: &Vae, ws: &mut Workspace) -> Step<f32> {
    let dims = (vae.enc.out_dim(), vae.mu.out_dim(), vae.dec2.out_dim());
    let z =
        ws.z.get(..dims.2)
            .ok_or(WorkspaceError::new("z_perct", dims.2, ws.z.len()))?;
    let (enc, mu, logvar) = (row(&vae.enc), row(&vae.mu), row(&vae.logvar));
    let (dec1, dec2) = (row(&vae.dec1), row(&vae.dec2));
    let b = VaeBuffers::of(
        &mut ws.vae_hidden,
        &mut ws.vae_mu,
        &mut ws.vae_logvar,
        &mut ws.vae_dec,
        &mut ws.vae_out,
    );
    score([&enc, &mu, &logvar, &dec1, &dec2], dims, z, b)
}

/// Each channel VAE's score of its latent in `ws.z_channel`.
pub fn channel_scores(v: &ChannelVaes, ws: &mut Workspace) -> Step<[f32; NUM_CHANNELS]> {
    let dims = (v.enc.out_dim(), v.mu.out_dim(), v.dec2.out_dim());
    let n = NUM_CHANNELS * dims.2;
    let have = ws.z_channel.len();
    let zc = ws
        .z_channel
        .get(..n)
        .ok_or(WorkspaceError::new("channel latents", n, have))?;
    let mut out = [0.0; NUM_CHANNELS];
    for ((g, s), z) in out
        .iter_mut()
        .enumerate()
        .zip(zc.chunks_exact(dims.2.max(1)))
    {
        let (enc, mu, logvar) = (group(&v.enc, g), group(&v.mu, g), group(&v.logvar, g));
        let (dec1, dec2) = (group(&v.dec1, g), group(&v.dec2, g));
        let b = VaeBuffers::of(
            &mut ws.vae_hidden,
            &mut ws.vae_mu,
            &mut ws.vae_logvar,
            &mut ws.vae_dec,
            &mut ws.vae_out,
        );
        *s = score([&enc, &mu, &logvar, &dec1, &dec2], dims, z, b)?;
    }
    Ok(out)
}
