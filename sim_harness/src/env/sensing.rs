//! One step's rendering through the faultable sensors, and the clean twin's counterfactual frame.

use super::*;

/// The sensors a scheduled fault can corrupt, with the payloads they keep between updates.
#[derive(Clone)]
pub(super) struct Sensors {
    pub(super) lidar: Lidar,
    pub(super) camera: Camera,
    pub(super) imu: Imu,
    pub(super) dosimeter: Dosimeter,
    pub(super) last_lidar: Arc<LidarScan>,
    pub(super) last_camera: Arc<RgbdImage>,
}

/// What every rendering of one step shares: the truth, the beacon fix, the lighting and the
/// per-step training blackout (drawn once, so a clean twin sees the same).
pub(super) struct StepContext {
    pub(super) step: u32,
    pub(super) t: f64,
    pub(super) stamp_us: u64,
    pub(super) pose: Pose,
    pub(super) q_ib: Rotation,
    pub(super) omega_body_radps: [f32; 3],
    pub(super) accel: [f32; 3],
    pub(super) beacon: BeaconFix,
    pub(super) glint: bool,
    pub(super) step_blackout: Option<Channel>,
}

/// A scheduled fault's effects on one step's rendering.
#[derive(Default)]
pub(super) struct StepFaults {
    pub(super) active: ActiveFaults,
    pub(super) bias_active: bool,
}

/// The frame the plant would have produced without the scheduled fault: the twin's payload on
/// every channel the fault touches this step, the real one elsewhere. Taking the real payloads
/// where the fault does not reach keeps the two noise realizations the same there (a sensor's
/// noise stream advances differently while blacked out or noised), so that once the fault has
/// cleared the shadow sees exactly the frames the stack sees, and what differs is the state the
/// fault left in the software. A radiation spike also brings LiDAR ghosts and camera speckle; a
/// gyro bias persists, so the IMU stays the twin's.
pub(super) fn counterfactual(
    real: &Observation,
    twin: &Observation,
    faults: &StepFaults,
) -> Observation {
    let a = &faults.active;
    let spike = a.radiation_gain.is_some();
    let lidar = a.blackout[Channel::Lidar.index()] || a.lidar_sigma_m > 0.0 || spike;
    let camera = a.blackout[Channel::Rgbd.index()] || a.camera_sigma > 0.0 || spike;
    let imu = a.blackout[Channel::Imu.index()] || faults.bias_active;
    let pick = |twin_side: bool| if twin_side { twin } else { real };
    let (l, c) = (pick(lidar), pick(camera));
    let mut frame = real.frame;
    frame.imu = pick(imu).frame.imu;
    frame.radiation = pick(spike).frame.radiation;
    frame.lidar_returns = l.frame.lidar_returns;
    frame.camera_valid = c.frame.camera_valid;
    Observation {
        frame,
        lidar: Arc::clone(&l.lidar),
        lidar_fresh: l.lidar_fresh,
        camera: Arc::clone(&c.camera),
        camera_fresh: c.camera_fresh,
    }
}

impl Sensors {
    /// One step's frame from these sensors under `faults`.
    pub(super) fn sense(
        &mut self,
        cfg: &EnvConfig,
        params: &EpisodeParams,
        ctx: &StepContext,
        views: &[DebrisView],
        debris: &[crate::plant::DebrisBody],
        faults: &StepFaults,
    ) -> (Observation, ObsExtras) {
        let active = &faults.active;
        let mut blackout = active.blackout;
        if let Some(ch) = ctx.step_blackout {
            blackout[ch.index()] = true;
        }
        let dose = self
            .dosimeter
            .read(ctx.t, cfg.dt_s as f64, active.radiation_gain);
        let spike = dose.spike_intensity;

        let mut imu = self.imu.sample(ctx.omega_body_radps, ctx.accel, ctx.q_ib);
        if blackout[Channel::Imu.index()] {
            imu = ImuSample::default();
        }

        let s = &cfg.sensors;
        let stamp_us = ctx.stamp_us;
        let lidar_due = ctx.step % s.lidar.period_steps == 0;
        let lidar_dark = blackout[Channel::Lidar.index()];
        if lidar_due {
            self.last_lidar = Arc::new(if lidar_dark {
                LidarScan::blank(stamp_us)
            } else {
                let noise = LidarNoise {
                    range_noise_max_m: params.lidar_range_noise_max_m,
                    fault_sigma_m: active.lidar_sigma_m,
                    spike_intensity: spike,
                };
                self.lidar.scan(stamp_us, &ctx.pose, views, debris, &noise)
            });
        }
        let lidar = if lidar_dark && !lidar_due {
            Arc::new(LidarScan::blank(stamp_us))
        } else {
            Arc::clone(&self.last_lidar)
        };

        let camera_due = ctx.step % s.camera.period_steps == 0;
        let camera_dark = blackout[Channel::Rgbd.index()];
        if camera_due {
            self.last_camera = Arc::new(if camera_dark {
                RgbdImage::blank(stamp_us, s.camera.width, s.camera.height)
            } else {
                let light = Lighting {
                    sun_dir_inertial: params.sun_dir_inertial,
                    sun_intensity: params.sun_intensity,
                    glint: ctx.glint,
                };
                let noise = CameraNoise {
                    spike_intensity: spike,
                    fault_sigma: active.camera_sigma,
                };
                self.camera
                    .render(stamp_us, &ctx.pose, views, debris, &light, &noise)
            });
        }
        let camera = if camera_dark && !camera_due {
            Arc::new(RgbdImage::blank(stamp_us, s.camera.width, s.camera.height))
        } else {
            Arc::clone(&self.last_camera)
        };

        let mut faulted = blackout;
        faulted[Channel::Lidar.index()] |= active.lidar_sigma_m > 0.0;
        faulted[Channel::Rgbd.index()] |= active.camera_sigma > 0.0;
        faulted[Channel::Imu.index()] |= faults.bias_active;
        faulted[Channel::Radiation.index()] |= active.radiation_gain.is_some();

        let frame = SensorFrame {
            stamp_us,
            seq: ctx.step,
            imu,
            beacon: ctx.beacon,
            radiation: dose.sample,
            lidar_returns: if lidar.valid {
                lidar.returns_in_grid
            } else {
                0
            },
            camera_valid: camera.valid,
        };
        (
            Observation {
                frame,
                lidar,
                lidar_fresh: lidar_due && !lidar_dark,
                camera,
                camera_fresh: camera_due && !camera_dark,
            },
            ObsExtras {
                faulted,
                step_blackout: ctx.step_blackout,
                radiation_spike: spike > 0.0,
            },
        )
    }
}
