//! Fixed-memory inference: the TA-PPO decision (tokenizers → ViT → z_perct → actor mean, LSTM
//! critic, VAE scores) on buffers sized once, at init, from the network's config, so a decision
//! performs no heap allocation (MOD-032) and the runtime's memory is known before the first one
//! ([`Footprint`]).
//!
//! It mirrors [`crate::InferenceRuntime`] layer for layer on a copy of the agent's parameters
//! ([`net::FixedNet`]). The row kernels are the training path's own (`kernels`: layer norm,
//! GELU, softmax, the same bits); the matrix products are [`gemm::matmul`], because the `gemm`
//! crate allocates on every blocked call. So the two runtimes agree within a tolerance, not bit
//! for bit (MOD-030), and the candle runtime stays the reference the trainers and the SIL fly.
//!
//! Only the ViT encoder is covered (the CNN baselines fly the candle runtime), on one thread or
//! with one helper thread ([`FixedRuntime::with_helper_thread`], the same bits), in f32 or with
//! the encoder's dense weights in int8 ([`Precision`], [`qgemm`]).
//! Every buffer a kernel writes is taken at its length through [`take`], so a workspace smaller
//! than the network needs is a [`WorkspaceError`] (in [`ModelError::Workspace`]) at the first
//! step it does not fit, before that step writes, never an out-of-bounds access.

mod forward;
pub mod gemm;
pub mod helper;
pub mod net;
pub mod qgemm;

use std::time::Instant;

use fsw::icd::{ActuatorCommand, AnomalyScores, ACTION_DIM, NUM_CHANNELS};

use crate::agent::Agent;
use crate::error::{ModelError, Result};
use crate::features::{validate_observation, Observation, IMU_FEATURES, RADIATION_FEATURES};
use crate::runtime::{Decision, ModuleTimes};

use helper::Helper;

pub use net::{FixedNet, Precision};

/// A kernel's output or operand that its buffer cannot hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("fixed-memory workspace: `{op}` needs {need} values, its buffer holds {have}")]
pub struct WorkspaceError {
    /// The step that asked.
    pub op: &'static str,
    /// Values it needs.
    pub need: usize,
    /// Values the buffer holds.
    pub have: usize,
}

impl WorkspaceError {
    pub(crate) fn new(op: &'static str, need: usize, have: usize) -> Self {
        WorkspaceError { op, need, have }
    }
}

/// The first `len` values of `buf`, or the error naming `op`.
pub(crate) fn take<'a>(
    op: &'static str,
    buf: &'a mut [f32],
    len: usize,
) -> std::result::Result<&'a mut [f32], WorkspaceError> {
    let have = buf.len();
    buf.get_mut(..len).ok_or(WorkspaceError::new(op, len, have))
}

/// Every activation buffer of one decision. Sized by [`Workspace::for_net`]; a decision only
/// takes slices of these.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    /// The residual stream `[T, d]`.
    pub(crate) x: Vec<f32>,
    /// A layer norm's output `[T, d]` (and the last layer's normalized tokens).
    pub(crate) h: Vec<f32>,
    /// A sublayer's output before the residual add `[T, d]`.
    pub(crate) a: Vec<f32>,
    /// The fused Q, K, V projection `[T, 3d]`.
    pub(crate) qkv: Vec<f32>,
    /// The heads' context, in the layout the output projection reads `[T, d]`.
    pub(crate) ctx: Vec<f32>,
    /// The MLP's hidden layer `[T, d_ff]`.
    pub(crate) ff: Vec<f32>,
    /// One head's attention weights for the caller's rows and for the helper's, `[rows, T]`.
    pub(crate) scores: Vec<f32>,
    pub(crate) scores_helper: Vec<f32>,
    /// Every head's keys transposed `[d_k, T]` and values `[T, d_k]`, packed.
    pub(crate) kv: Vec<f32>,
    /// A tokenizer's patches (the LiDAR's, then the camera's).
    pub(crate) patches: Vec<f32>,
    /// The vector tokenizers' hidden layer `[d]`.
    pub(crate) token_hidden: Vec<f32>,
    /// z_perct `[d]` and each channel's latent `[4, d]`.
    pub(crate) z: Vec<f32>,
    pub(crate) z_channel: Vec<f32>,
    /// The heads' activations: actor hidden, critic hidden, the LSTM's gates (twice: the input
    /// and the recurrent product), its next state, the value.
    pub(crate) actor_hidden: Vec<f32>,
    pub(crate) action: Vec<f32>,
    pub(crate) critic_hidden: Vec<f32>,
    pub(crate) gates: Vec<f32>,
    pub(crate) gates_hh: Vec<f32>,
    pub(crate) h_next: Vec<f32>,
    pub(crate) c_next: Vec<f32>,
    pub(crate) value: Vec<f32>,
    /// A VAE's layers: encoder hidden, μ, log σ², decoder hidden, reconstruction.
    pub(crate) vae_hidden: Vec<f32>,
    pub(crate) vae_mu: Vec<f32>,
    pub(crate) vae_logvar: Vec<f32>,
    pub(crate) vae_dec: Vec<f32>,
    pub(crate) vae_out: Vec<f32>,
}

impl Workspace {
    /// The buffers `net` needs, each at the length its layers write.
    pub fn for_net(net: &FixedNet) -> Self {
        let c = &net.vit.cfg;
        let (t, d) = (c.num_tokens(), c.d_model);
        let dk = d / c.n_heads.max(1);
        let h = &net.heads;
        let lstm = h.lstm.as_ref().map_or(0, |(ih, _)| ih.out_dim());
        let (vae_hidden, vae_latent, vae_z) = h.vae.as_ref().map_or((0, 0, 0), |v| {
            (v.enc.out_dim(), v.mu.out_dim(), v.dec2.out_dim())
        });
        let (ch_hidden, ch_latent, ch_z) = h.channel_vaes.as_ref().map_or((0, 0, 0), |v| {
            (v.enc.out_dim(), v.mu.out_dim(), v.dec2.out_dim())
        });
        let zeros = |n: usize| vec![0.0f32; n];
        Workspace {
            x: zeros(t * d),
            h: zeros(t * d),
            a: zeros(t * d),
            qkv: zeros(t * 3 * d),
            ctx: zeros(t * d),
            ff: zeros(t * c.d_ff),
            scores: zeros(t * t),
            scores_helper: zeros(t.div_ceil(2) * t),
            kv: zeros(2 * c.n_heads * gemm::packed_len(dk, t).max(gemm::packed_len(t, dk))),
            patches: zeros(
                (c.lidar_tokens() * c.lidar_patch_len())
                    .max(c.camera_tokens() * c.camera_patch_len()),
            ),
            token_hidden: zeros(d),
            z: zeros(d),
            z_channel: zeros(NUM_CHANNELS * d),
            actor_hidden: zeros(h.actor_fc.out_dim()),
            action: zeros(h.actor_mean.out_dim()),
            critic_hidden: zeros(h.critic_fc.out_dim()),
            gates: zeros(lstm),
            gates_hh: zeros(lstm),
            h_next: zeros(lstm / 4),
            c_next: zeros(lstm / 4),
            value: zeros(h.critic_head.out_dim()),
            vae_hidden: zeros(vae_hidden.max(ch_hidden)),
            vae_mu: zeros(vae_latent.max(ch_latent)),
            vae_logvar: zeros(vae_latent.max(ch_latent)),
            vae_dec: zeros(vae_hidden.max(ch_hidden)),
            vae_out: zeros(vae_z.max(ch_z)),
        }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        let all = [
            &self.x,
            &self.h,
            &self.a,
            &self.qkv,
            &self.ctx,
            &self.ff,
            &self.scores,
            &self.scores_helper,
            &self.kv,
            &self.patches,
            &self.token_hidden,
            &self.z,
            &self.z_channel,
            &self.actor_hidden,
            &self.action,
            &self.critic_hidden,
            &self.gates,
            &self.gates_hh,
            &self.h_next,
            &self.c_next,
            &self.value,
            &self.vae_hidden,
            &self.vae_mu,
            &self.vae_logvar,
            &self.vae_dec,
            &self.vae_out,
        ];
        4 * all.iter().map(|b| b.len()).sum::<usize>()
    }
}

/// What a runtime holds after init: nothing else is allocated by a decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Footprint {
    /// The parameters' bytes.
    pub weights: usize,
    /// The activation buffers' bytes.
    pub workspace: usize,
    /// The recurrent state's bytes.
    pub state: usize,
}

impl Footprint {
    /// All of it.
    pub fn total(&self) -> usize {
        self.weights + self.workspace + self.state
    }
}

/// The fixed-memory decision runtime (see the module docs).
#[derive(Debug)]
pub struct FixedRuntime {
    net: FixedNet,
    ws: Workspace,
    /// The second thread the encoder layers split their rows with, if started.
    helper: Option<Helper>,
    /// The critic's LSTM state `(h, c)`, carried between decisions.
    state_h: Vec<f32>,
    state_c: Vec<f32>,
    lidar_len: usize,
    camera_len: usize,
    channel_scores: bool,
    /// The workspace holds a frame [`FixedRuntime::perceive`] encoded, until [`FixedRuntime::act`].
    perceived: bool,
}

impl FixedRuntime {
    /// Copies `agent`'s parameters and sizes the workspace for them.
    pub fn new(agent: &Agent) -> Result<Self> {
        Self::with_precision(agent, Precision::F32)
    }

    /// [`FixedRuntime::new`] with the encoder held at `precision` ([`Precision::Int8`]: the
    /// paper's INT8 row, within its measured error of f32, docs/latency.md).
    pub fn with_precision(agent: &Agent, precision: Precision) -> Result<Self> {
        let net = FixedNet::read_as(agent, precision)?;
        let ws = Workspace::for_net(&net);
        Self::with_workspace(net, ws)
    }

    /// A runtime over `net` with the workspace given (a decision that needs more than it holds
    /// fails with [`ModelError::Workspace`]).
    pub fn with_workspace(net: FixedNet, ws: Workspace) -> Result<Self> {
        net.validate()?;
        let c = &net.vit.cfg;
        if c.imu_features != IMU_FEATURES || c.radiation_features != RADIATION_FEATURES {
            return Err(ModelError::Config(format!(
                "encoder expects IMU/radiation widths {}/{}, features are {IMU_FEATURES}/{RADIATION_FEATURES}",
                c.imu_features, c.radiation_features
            )));
        }
        if net.heads.actor_mean.out_dim() != ACTION_DIM || net.heads.critic_head.out_dim() != 1 {
            return Err(ModelError::Config(
                "policy head output has the wrong width".into(),
            ));
        }
        let hidden = net.heads.lstm.as_ref().map_or(0, |(_, hh)| hh.in_dim());
        let lidar_len = c.lidar_grid.iter().product();
        let camera_len = c.camera_res[0] * c.camera_res[1] * c.camera_channels;
        Ok(FixedRuntime {
            net,
            ws,
            helper: None,
            state_h: vec![0.0; hidden],
            state_c: vec![0.0; hidden],
            lidar_len,
            camera_len,
            channel_scores: true,
            perceived: false,
        })
    }

    /// Starts a helper thread (which runs `on_start` first: pin it, set its priority) and from
    /// then on splits each encoder layer's tokens with it: the same bits, in about 60 % of the
    /// one-thread time at the paper preset (docs/latency.md). Worth it only for large
    /// networks: the small preset's products are too small to split.
    pub fn with_helper_thread(mut self, on_start: fn()) -> Result<Self> {
        let helper = Helper::spawn(on_start)
            .map_err(|e| ModelError::Config(format!("fixed-memory helper thread: {e}")))?;
        self.helper = Some(helper);
        Ok(self)
    }

    /// A runtime over a copy of these weights whose recurrent state starts as this one's, on
    /// one thread (a helper is not forked): from here on it decides exactly as this one would.
    /// Unlike the candle runtime's fork it does not share the weights, so a later upset of one
    /// copy is not seen by the other.
    pub fn fork(&self) -> Self {
        FixedRuntime {
            net: self.net.clone(),
            ws: self.ws.clone(),
            helper: None,
            state_h: self.state_h.clone(),
            state_c: self.state_c.clone(),
            lidar_len: self.lidar_len,
            camera_len: self.camera_len,
            channel_scores: self.channel_scores,
            perceived: self.perceived,
        }
    }

    /// Every parameter buffer a decision reads, by name ([`FixedNet::regions_mut`]).
    pub fn regions_mut(&mut self) -> Vec<(String, &mut [f32])> {
        self.net.regions_mut()
    }

    /// The same buffers visited in order without allocating ([`FixedNet::visit_regions`]).
    pub fn visit_regions<'a>(&'a mut self, f: &mut dyn FnMut(net::RegionName, &'a mut [f32])) {
        self.net.visit_regions(f)
    }

    /// Whether the agent carries the VAE detector.
    pub fn has_detector(&self) -> bool {
        self.net.heads.vae.is_some()
    }

    /// Threads a decision runs on.
    pub fn threads(&self) -> usize {
        1 + usize::from(self.helper.is_some())
    }

    /// The parameters, workspace and state held (all of the runtime's memory after init).
    pub fn footprint(&self) -> Footprint {
        Footprint {
            weights: self.net.bytes(),
            workspace: self.ws.bytes(),
            state: 4 * (self.state_h.len() + self.state_c.len()),
        }
    }

    /// As [`crate::InferenceRuntime::set_channel_scores`].
    pub fn set_channel_scores(&mut self, on: bool) {
        self.channel_scores = on;
    }

    /// Values the LiDAR grid must hold.
    pub fn lidar_len(&self) -> usize {
        self.lidar_len
    }

    /// Values the camera frame must hold.
    pub fn camera_len(&self) -> usize {
        self.camera_len
    }

    /// Zeroes the critic's recurrent state (call at episode start).
    pub fn reset_episode(&mut self) {
        self.state_h.fill(0.0);
        self.state_c.fill(0.0);
    }

    /// One decision: [`Self::perceive`] then [`Self::act`] in one call.
    pub fn decide(&mut self, obs: &Observation<'_>) -> Result<Decision> {
        Ok(self.decide_timed(obs)?.0)
    }

    /// One decision with the time each module took. The recurrent state moves only when the
    /// decision succeeds.
    pub fn decide_timed(&mut self, obs: &Observation<'_>) -> Result<(Decision, ModuleTimes)> {
        let t0 = Instant::now();
        self.encode(obs)?;
        let t1 = Instant::now();
        let (action, value) = self.heads()?;
        let t2 = Instant::now();
        let scores = self.detect()?;
        let t3 = Instant::now();
        self.commit_state()?;
        Ok((
            Decision {
                action,
                value,
                scores,
            },
            ModuleTimes {
                perception: t1 - t0,
                policy: t2 - t1,
                detector: t3 - t2,
            },
        ))
    }

    /// The perception half of a decision, as [`crate::InferenceRuntime::perceive`]: z_perct
    /// (and the channel latents) stay in the workspace for [`Self::act`].
    pub fn perceive(&mut self, obs: &Observation<'_>) -> Result<Option<AnomalyScores>> {
        self.perceived = false;
        self.encode(obs)?;
        let scores = self.detect()?;
        self.perceived = true;
        Ok(scores)
    }

    /// The policy half, as [`crate::InferenceRuntime::act`].
    pub fn act(&mut self) -> Result<(ActuatorCommand, f32)> {
        if !std::mem::take(&mut self.perceived) {
            return Err(ModelError::NotPerceived);
        }
        let (action, value) = self.heads()?;
        self.commit_state()?;
        Ok((action, value))
    }

    /// Tokenizers, encoder layers and pooling: z_perct (and the channel latents where they are
    /// scored) in the workspace.
    fn encode(&mut self, obs: &Observation<'_>) -> Result<()> {
        validate_observation(obs, self.lidar_len, self.camera_len)?;
        let channels = scored_channels(self.channel_scores, &self.net.heads).is_some();
        let (net, ws) = (&self.net, &mut self.ws);
        forward::tokens(&net.vit, obs, ws)?;
        for layer in &net.vit.layers {
            forward::encoder_layer(layer, &net.vit.cfg, ws, self.helper.as_mut())?;
        }
        forward::pool(&net.vit, ws, channels)?;
        Ok(())
    }

    /// Actor mean and critic value from the workspace's z_perct, checked finite (the LSTM's next
    /// state left in the workspace for [`Self::commit_state`]).
    fn heads(&mut self) -> Result<(ActuatorCommand, f32)> {
        let (action, value) =
            forward::policy(&self.net.heads, &mut self.ws, &self.state_h, &self.state_c)?;
        if !(action.iter().all(|v| v.is_finite()) && value.is_finite()) {
            return Err(ModelError::Input {
                name: "decision",
                reason: "network produced a non-finite action or value".into(),
            });
        }
        Ok((ActuatorCommand::from_array(action), value))
    }

    /// The VAE's scores of the workspace's latents (`None` without a detector). Reads z_perct and
    /// writes only the VAE's own buffers, so it may run before or after [`Self::heads`].
    fn detect(&mut self) -> Result<Option<AnomalyScores>> {
        let Some(vae) = &self.net.heads.vae else {
            return Ok(None);
        };
        let mut s = AnomalyScores {
            overall: forward::vae_score(vae, &mut self.ws)?,
            channel: [0.0; NUM_CHANNELS],
        };
        if let Some(ch) = scored_channels(self.channel_scores, &self.net.heads) {
            s.channel = forward::channel_scores(ch, &mut self.ws)?;
        }
        Ok(Some(s))
    }

    /// Carries the LSTM state [`Self::heads`] computed into the next decision.
    fn commit_state(&mut self) -> Result<()> {
        if self.net.heads.lstm.is_some() {
            let n = self.state_h.len();
            let ws = &mut self.ws;
            self.state_h
                .copy_from_slice(take("lstm h", &mut ws.h_next, n)?);
            self.state_c
                .copy_from_slice(take("lstm c", &mut ws.c_next, n)?);
        }
        Ok(())
    }
}

/// The channel VAEs a decision scores with, if any (channel scores on, and a detector).
fn scored_channels(on: bool, heads: &net::Heads) -> Option<&net::ChannelVaes> {
    match (on, &heads.vae) {
        (true, Some(_)) => heads.channel_vaes.as_ref(),
        _ => None,
    }
}
