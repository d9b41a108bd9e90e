//! Fig. 4's episode: a scripted multi-fault flight (blackout, bias, RGB-D noise with a radiation
//! spike) flown afresh on every run, never read from the store.

use super::*;

/// Start and goal of the Fig. 4 scenario, `I`, m: 165 m apart, so that at the MPC's cruise
/// (λ·carrot = 1.5 m/s) the vehicle is still under way at the third fault (ours).
pub const FIG4_START_M: [f32; 3] = [-80.0, -20.0, 0.0];
/// See [`FIG4_START_M`].
pub const FIG4_GOAL_M: [f32; 3] = [80.0, 20.0, 0.0];
/// Length of the transient faults of Fig. 4, s (inside SPEC §4's U(2, 6)).
pub const FIG4_DURATION_S: f32 = 4.0;
/// RGB-D noise σ of Fig. 4's third fault (the middle of the noise range).
pub const FIG4_RGBD_SIGMA: f32 = 0.5;
/// The bias jump of Fig. 4's second fault, °/s (the paper's 0.3 °/s), about the body z axis.
pub const FIG4_BIAS_DPS: f32 = 0.3;

/// The paper's Fig. 4 fault sequence as a schedule, at `onsets_s` ([`FIG4_ONSETS_S`] for the
/// paper's; tests use earlier ones).
pub fn fig4_faults(seed: u64, onsets_s: [f32; 3]) -> Vec<sim_harness::faults::FaultEvent> {
    use fsw::icd::Channel;
    use sim_harness::faults::{FaultComponent, FaultEffect, FaultEvent, FaultKind};
    use sim_harness::sensors::radiation::Dosimeter;
    let [t1, t2, t3] = onsets_s;
    let gain = Dosimeter::fault_gain(&mut sim_harness::rng::SimRng::new(
        seed,
        sim_harness::rng::Stream::FaultSchedule,
    ));
    vec![
        FaultEvent {
            kind: FaultKind::Blackout,
            onset_s: t1,
            components: vec![FaultComponent {
                channel: Channel::Lidar,
                effect: FaultEffect::Blackout,
                clear_s: Some(t1 + FIG4_DURATION_S),
            }],
        },
        FaultEvent {
            kind: FaultKind::Bias,
            onset_s: t2,
            components: vec![FaultComponent {
                channel: Channel::Imu,
                effect: FaultEffect::GyroBias([0.0, 0.0, FIG4_BIAS_DPS.to_radians()]),
                clear_s: None,
            }],
        },
        FaultEvent {
            kind: FaultKind::Multi,
            onset_s: t3,
            components: vec![
                FaultComponent {
                    channel: Channel::Rgbd,
                    effect: FaultEffect::Noise(FIG4_RGBD_SIGMA),
                    clear_s: Some(t3 + FIG4_DURATION_S),
                },
                FaultComponent {
                    channel: Channel::Radiation,
                    effect: FaultEffect::RadiationSpike(gain),
                    clear_s: Some(t3 + FIG4_DURATION_S),
                },
            ],
        },
    ]
}

/// Flies the Fig. 4 scenario: the debris field of `seed` drawn along [`FIG4_START_M`] →
/// [`FIG4_GOAL_M`], the three scripted faults at `onsets_s`, the configuration's episode length.
pub fn fig4_episode(
    method: Method,
    sil: &sim_harness::sil::executive::SilConfig,
    seed: u64,
    onsets_s: [f32; 3],
) -> Result<EpisodeResult, SilError> {
    let mut cfg = sil.clone();
    cfg.record_figures = true;
    let debris = sim_harness::debris::generate(
        &cfg.env.world,
        FIG4_START_M,
        FIG4_GOAL_M,
        &mut sim_harness::rng::SimRng::new(seed, sim_harness::rng::Stream::Debris),
    );
    let scenario = sim_harness::env::Scenario {
        start_m: FIG4_START_M,
        goal_m: FIG4_GOAL_M,
        att_q_bi: None,
        debris,
    };
    let mut env = sim_harness::env::Env::new(cfg.env.clone())?;
    let (mut obs, reset) =
        env.reset_scenario_with_faults(seed, &scenario, fig4_faults(seed, onsets_s))?;
    sim_harness::sil::executive::fly(method, &cfg, &mut env, &mut obs, reset, seed)
}

/// The method Fig. 4 shows: ta-ppo if it flew, else mpc-fdir (both have a fault module).
pub fn fig4_method(result: &CampaignResult) -> Option<Method> {
    [Method::TaPpo, Method::MpcFdir]
        .into_iter()
        .find(|&m| run_of(result, m).is_some())
}
