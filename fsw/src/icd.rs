//! Interface control document (ICD): every type that crosses the flight core's boundary.
//!
//! These are the only types the plant, the networks, the GNC controllers and a C flight executive
//! exchange with the core. They are `#[repr(C)]` plain data, so the same bytes mean the same thing
//! from Rust and from C (`fsw/include/aeronav_fsw.h` is generated from this file).
//!
//! Conventions used throughout:
//! - **Frames.** `B` is the vehicle body frame (x forward along the camera boresight, y left, z up),
//!   `I` the inertial (workspace) frame. Quaternions are `[w, x, y, z]`, Hamilton, rotating vectors
//!   from `I` to `B` (`v_B = q ⊗ v_I ⊗ q*`).
//! - **Units.** SI unless a field name says otherwise: metres, seconds, radians; times are
//!   microseconds (`_us`) of the flight clock; cycles count GNC decisions (20 Hz).
//! - **Wire codes.** Anything an external producer fills in that selects behaviour (a status, a
//!   ground command) is a raw `u8` code here and is decoded with a `TryFrom` into a Rust enum on
//!   entry. An unknown code is a rejected input (FSW-040), never undefined behaviour.
//! - **Validity.** Floats from outside may be NaN or infinite; the core validates them on entry
//!   (FSW-040) and the actuator guard makes every command leaving the core finite (FSW-050).

/// Decisions per second of the GNC rate group (SPEC §3: 50 ms decision cycle).
pub const GNC_RATE_HZ: u32 = 20;
/// The major frame of the rate-group executive, in microseconds.
pub const MAJOR_FRAME_US: u32 = 1_000_000 / GNC_RATE_HZ;
/// Dimension of the actuator command: 3 translational, 3 rotational (SPEC §3).
pub const ACTION_DIM: usize = 6;
/// Number of sensor channels the detector scores separately.
pub const NUM_CHANNELS: usize = 4;
/// Number of rate groups in the executive's static table (`crate::rate_groups::RATE_GROUPS`).
pub const NUM_RATE_GROUPS: usize = 3;

/// LiDAR voxel grid the perception tokenizer consumes: x, y, z cells (SPEC §4).
pub const LIDAR_GRID_DIMS: [usize; 3] = [32, 32, 8];
/// Half-extent of the LiDAR grid in the sensor frame, metres: ±50 × ±50 × ±12.5 (SPEC §4).
pub const LIDAR_GRID_HALF_EXTENT_M: [f32; 3] = [50.0, 50.0, 12.5];
/// Camera frame the RGB-D tokenizer consumes at the `paper` preset, width × height (SPEC §4).
pub const CAMERA_TOKEN_RES_PAPER: [usize; 2] = [192, 160];

/// Vehicle force limit per body axis, newtons (SPEC §4, ours). A normalized command of ±1 maps here.
pub const MAX_FORCE_N: f32 = 10.0;
/// Vehicle torque limit per body axis, newton-metres (SPEC §4, ours).
pub const MAX_TORQUE_NM: f32 = 1.0;

/// The sensor channels the anomaly detector attributes faults to (Fig. 4's rows).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Channel {
    /// VLP-16-like scanning LiDAR, voxelized.
    Lidar = 0,
    /// Forward RGB-D camera.
    Rgbd = 1,
    /// Nine-axis IMU (with the navigation estimate in its token).
    Imu = 2,
    /// Radiation dosimeter.
    Radiation = 3,
}

impl Channel {
    /// Every channel, in index order.
    pub const ALL: [Channel; NUM_CHANNELS] = [
        Channel::Lidar,
        Channel::Rgbd,
        Channel::Imu,
        Channel::Radiation,
    ];

    /// Index into per-channel arrays such as [`AnomalyScores::channel`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Short name for tables and logs.
    pub const fn name(self) -> &'static str {
        match self {
            Channel::Lidar => "lidar",
            Channel::Rgbd => "rgbd",
            Channel::Imu => "imu",
            Channel::Radiation => "radiation",
        }
    }
}

/// One nine-axis IMU sample in the body frame `B`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// Angular rate of `B` relative to `I`, expressed in `B`, rad/s.
    pub gyro_radps: [f32; 3],
    /// Specific force in `B`, m/s² (microgravity: thrust plus perturbation).
    pub accel_mps2: [f32; 3],
    /// Unit reference vector (magnetometer-like, a known inertial direction) in `B`.
    pub mag_ref_body: [f32; 3],
    /// The sensor reported a sample this cycle (false during a blackout).
    pub valid: bool,
}

/// Range and bearing to the goal's cooperative beacon, 1 Hz (SPEC §4, ours).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BeaconFix {
    /// Range from the vehicle to the beacon, metres.
    pub range_m: f32,
    /// Azimuth of the beacon in `B` (about +z from +x), radians.
    pub azimuth_rad: f32,
    /// Elevation of the beacon in `B` (from the x-y plane toward +z), radians.
    pub elevation_rad: f32,
    /// A new fix arrived this cycle.
    pub fresh: bool,
}

/// Radiation dosimeter reading.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RadiationSample {
    /// Dose rate, micrograys per second.
    pub dose_rate_ugy_s: f32,
    /// The sensor reported a sample this cycle.
    pub valid: bool,
}

/// The small, fixed-size part of one decision cycle's sensor data.
///
/// The bulk payloads (the LiDAR voxel grid of [`LIDAR_GRID_DIMS`] and the RGB-D image) go straight
/// from the plant to the perception tokenizers in `models`; the core sees only whether they arrived.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorFrame {
    /// Flight-clock time the frame was assembled, µs.
    pub stamp_us: u64,
    /// Monotonic frame counter from the producer.
    pub seq: u32,
    /// Nine-axis IMU.
    pub imu: ImuSample,
    /// Goal beacon fix (fresh once per second).
    pub beacon: BeaconFix,
    /// Radiation dosimeter.
    pub radiation: RadiationSample,
    /// LiDAR returns in this frame's voxel grid (0 during a blackout).
    pub lidar_returns: u32,
    /// An RGB-D frame arrived for this cycle.
    pub camera_valid: bool,
}

/// The navigation filter's estimate, relative to the goal (GPS-denied, SPEC §4).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NavEstimate {
    /// Time of validity, µs.
    pub stamp_us: u64,
    /// Goal position relative to the vehicle, in `B`, metres.
    pub goal_pos_body_m: [f32; 3],
    /// Vehicle velocity relative to the goal, in `B`, m/s.
    pub vel_body_mps: [f32; 3],
    /// Attitude quaternion `[w, x, y, z]`, `I` to `B`.
    pub att_q_ib: [f32; 4],
    /// Angular rate of `B`, in `B`, rad/s (gyro minus estimated bias).
    pub omega_body_radps: [f32; 3],
    /// 1-σ position uncertainty per body axis, metres.
    pub pos_sigma_m: [f32; 3],
    /// The filter is initialized and its covariance is within bounds.
    pub valid: bool,
}

/// Anomaly scores of the VAE detector for one perception update.
///
/// `overall` is reconstruction error + KL on the full `z_perct` (SPEC §3). `channel[c]` is the same
/// score from channel `c`'s own VAE on that modality's latent from the same encoder pass (index by
/// [`Channel::index`]; zero where the detector has no channel VAEs).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AnomalyScores {
    /// Score of the full latent, dimensionless.
    pub overall: f32,
    /// Per-channel scores, dimensionless.
    pub channel: [f32; NUM_CHANNELS],
}

/// A normalized 6-D actuator command in the body frame: each component in [−1, 1], scaled to
/// [`MAX_FORCE_N`] and [`MAX_TORQUE_NM`] by thruster allocation.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActuatorCommand {
    /// Normalized force along body x, y, z.
    pub force: [f32; 3],
    /// Normalized torque about body x, y, z.
    pub torque: [f32; 3],
}

impl ActuatorCommand {
    /// Thrusters off.
    pub const ZERO: ActuatorCommand = ActuatorCommand {
        force: [0.0; 3],
        torque: [0.0; 3],
    };

    /// The command as the policy's action vector `a = [f_x, f_y, f_z, τ_x, τ_y, τ_z]`.
    pub const fn to_array(&self) -> [f32; ACTION_DIM] {
        let f = self.force;
        let t = self.torque;
        [f[0], f[1], f[2], t[0], t[1], t[2]]
    }

    /// Builds a command from an action vector in the order of [`ActuatorCommand::to_array`].
    pub const fn from_array(a: [f32; ACTION_DIM]) -> Self {
        ActuatorCommand {
            force: [a[0], a[1], a[2]],
            torque: [a[3], a[4], a[5]],
        }
    }
}

/// Outcome of the learned policy's inference this cycle.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum InferenceStatus {
    /// An action was produced within the perception + policy budget.
    Ok = 0,
    /// Inference finished past its budget; the action is stale and must not be flown.
    Overrun = 1,
    /// No action (model not loaded, runtime error, perception dead).
    Unavailable = 2,
}

/// Outcome of the MPC solve this cycle (the typed result of gnc's Clarabel MPC).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MpcStatus {
    /// Solved to tolerance; the command is usable.
    Solved = 0,
    /// The problem is primal or dual infeasible.
    Infeasible = 1,
    /// The solver hit its time limit.
    OutOfTime = 2,
    /// Numerical trouble or an iteration limit.
    NumericalError = 3,
    /// The MPC was not run this cycle (e.g. no valid navigation estimate).
    NotRun = 4,
}

impl MpcStatus {
    /// Whether the MPC command of this cycle may be flown.
    pub const fn is_usable(self) -> bool {
        matches!(self, MpcStatus::Solved)
    }
}

/// The error for a wire code that names no variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct UnknownCode(pub u8);

impl TryFrom<u8> for InferenceStatus {
    type Error = UnknownCode;
    fn try_from(code: u8) -> Result<Self, UnknownCode> {
        match code {
            0 => Ok(InferenceStatus::Ok),
            1 => Ok(InferenceStatus::Overrun),
            2 => Ok(InferenceStatus::Unavailable),
            c => Err(UnknownCode(c)),
        }
    }
}

impl TryFrom<u8> for MpcStatus {
    type Error = UnknownCode;
    fn try_from(code: u8) -> Result<Self, UnknownCode> {
        match code {
            0 => Ok(MpcStatus::Solved),
            1 => Ok(MpcStatus::Infeasible),
            2 => Ok(MpcStatus::OutOfTime),
            3 => Ok(MpcStatus::NumericalError),
            4 => Ok(MpcStatus::NotRun),
            c => Err(UnknownCode(c)),
        }
    }
}

/// What the three controllers produced this cycle, each already computed by its owner
/// (π_θ in `models`, π_safe and the MPC in `gnc`). The mode manager picks one; the guard checks it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerOutputs {
    /// The learned policy π_θ's action.
    pub policy: ActuatorCommand,
    /// [`InferenceStatus`] wire code of the policy's inference.
    pub policy_status: u8,
    /// The failsafe sub-policy π_safe's action (station keeping).
    pub safe: ActuatorCommand,
    /// The MPC's first control of its horizon.
    pub mpc: ActuatorCommand,
    /// [`MpcStatus`] wire code of this cycle's solve.
    pub mpc_status: u8,
}

impl Default for ControllerOutputs {
    fn default() -> Self {
        ControllerOutputs {
            policy: ActuatorCommand::ZERO,
            policy_status: InferenceStatus::Unavailable as u8,
            safe: ActuatorCommand::ZERO,
            mpc: ActuatorCommand::ZERO,
            mpc_status: MpcStatus::NotRun as u8,
        }
    }
}

/// Ground command opcodes (the `opcode` of [`GroundCommandWire`]).
pub mod opcode {
    /// No command this cycle.
    pub const NONE: u8 = 0;
    /// Inhibit thrusters: enter Passive from any mode.
    pub const INHIBIT: u8 = 1;
    /// Leave Passive into SafeHold.
    pub const RESUME: u8 = 2;
    /// Force the mode named by `arg` (a [`crate::modes::Mode`] code), subject to its guard.
    pub const FORCE_MODE: u8 = 3;
    /// Reset the event throttles (cycle slips, rejected inputs), as F Prime's throttle-reset commands.
    pub const CLEAR_THROTTLES: u8 = 4;
}

/// A ground command as it arrives on the uplink: raw codes, validated on entry.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GroundCommandWire {
    /// One of [`opcode`].
    pub opcode: u8,
    /// Argument (the mode code for `FORCE_MODE`), else 0.
    pub arg: u8,
}

/// Everything the executive hands the core for one GNC cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleInputs {
    /// Flight-clock time of this cycle, µs.
    pub time_us: u64,
    /// The cycle's sensor frame header.
    pub sensors: SensorFrame,
    /// The navigation estimate.
    pub nav: NavEstimate,
    /// The detector's latest scores.
    pub scores: AnomalyScores,
    /// `scores` were produced since the previous cycle (perception may run slower than GNC).
    pub scores_fresh: bool,
    /// The controllers' candidate commands.
    pub controllers: ControllerOutputs,
    /// The ground command of this cycle, if any.
    pub ground: GroundCommandWire,
}

/// Byte offsets of every `bool` in [`SensorFrame`]. C may put any byte into a `bool` field, and
/// a Rust `bool` other than 0 or 1 is undefined behaviour once read, so the C ABIs normalize
/// these bytes before they read a frame as a value. `bool_fields_are_listed` names every field
/// of the structs C fills: a field added to any of them fails to compile until these lists are
/// checked again.
pub const SENSOR_FRAME_BOOL_OFFSETS: [usize; 4] = [
    core::mem::offset_of!(SensorFrame, imu.valid),
    core::mem::offset_of!(SensorFrame, beacon.fresh),
    core::mem::offset_of!(SensorFrame, radiation.valid),
    core::mem::offset_of!(SensorFrame, camera_valid),
];

/// Byte offsets of every `bool` in [`CycleInputs`] (its sensor frame's among them); see
/// [`SENSOR_FRAME_BOOL_OFFSETS`].
pub const CYCLE_INPUTS_BOOL_OFFSETS: [usize; 6] = [
    core::mem::offset_of!(CycleInputs, sensors) + SENSOR_FRAME_BOOL_OFFSETS[0],
    core::mem::offset_of!(CycleInputs, sensors) + SENSOR_FRAME_BOOL_OFFSETS[1],
    core::mem::offset_of!(CycleInputs, sensors) + SENSOR_FRAME_BOOL_OFFSETS[2],
    core::mem::offset_of!(CycleInputs, sensors) + SENSOR_FRAME_BOOL_OFFSETS[3],
    core::mem::offset_of!(CycleInputs, nav.valid),
    core::mem::offset_of!(CycleInputs, scores_fresh),
];

// Each list names each byte once (a copied line would normalize one field twice, another never).
const _: () = {
    let o = CYCLE_INPUTS_BOOL_OFFSETS;
    let mut i = 0;
    while i < o.len() {
        let mut j = i + 1;
        while j < o.len() {
            assert!(o[i] != o[j]);
            j += 1;
        }
        i += 1;
    }
};

/// The compile-time guard of the two lists above: every field of every struct inside
/// [`CycleInputs`] is named (no `..`) and bound to its type, so a new field, or a field that
/// becomes a `bool`, stops the build here. Never called.
#[allow(dead_code)]
fn bool_fields_are_listed(c: CycleInputs) -> [bool; 6] {
    let CycleInputs {
        time_us,
        sensors,
        nav,
        scores: AnomalyScores { overall, channel },
        scores_fresh,
        controllers:
            ControllerOutputs {
                policy,
                policy_status,
                safe,
                mpc,
                mpc_status,
            },
        ground: GroundCommandWire { opcode, arg },
    } = c;
    let SensorFrame {
        stamp_us,
        seq,
        imu:
            ImuSample {
                gyro_radps,
                accel_mps2,
                mag_ref_body,
                valid: imu_valid,
            },
        beacon:
            BeaconFix {
                range_m,
                azimuth_rad,
                elevation_rad,
                fresh: beacon_fresh,
            },
        radiation:
            RadiationSample {
                dose_rate_ugy_s,
                valid: radiation_valid,
            },
        lidar_returns,
        camera_valid,
    } = sensors;
    let NavEstimate {
        stamp_us: nav_stamp_us,
        goal_pos_body_m,
        vel_body_mps,
        att_q_ib,
        omega_body_radps,
        pos_sigma_m,
        valid: nav_valid,
    } = nav;
    let _: (u64, u64, u64, u32, u32) = (time_us, stamp_us, nav_stamp_us, seq, lidar_returns);
    let _: (f32, [f32; NUM_CHANNELS]) = (overall, channel);
    for ActuatorCommand { force, torque } in [policy, safe, mpc] {
        let _: [[f32; 3]; 2] = [force, torque];
    }
    let _: [u8; 4] = [policy_status, mpc_status, opcode, arg];
    let _: [[f32; 3]; 6] = [
        gyro_radps,
        accel_mps2,
        mag_ref_body,
        goal_pos_body_m,
        vel_body_mps,
        omega_body_radps,
    ];
    let _: ([f32; 4], [f32; 3]) = (att_q_ib, pos_sigma_m);
    let _: [f32; 4] = [range_m, azimuth_rad, elevation_rad, dose_rate_ugy_s];
    // In the order of CYCLE_INPUTS_BOOL_OFFSETS.
    [
        imu_valid,
        beacon_fresh,
        radiation_valid,
        camera_valid,
        nav_valid,
        scores_fresh,
    ]
}

/// Which controller's command left the core.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum CommandSource {
    /// No thrust (Boot, Passive, or a command the guard discarded).
    Zero = 0,
    /// The learned policy π_θ.
    Policy = 1,
    /// The failsafe π_safe.
    Safe = 2,
    /// The MPC.
    Mpc = 3,
}

impl TryFrom<u8> for CommandSource {
    type Error = UnknownCode;
    fn try_from(code: u8) -> Result<Self, Self::Error> {
        match code {
            0 => Ok(CommandSource::Zero),
            1 => Ok(CommandSource::Policy),
            2 => Ok(CommandSource::Safe),
            3 => Ok(CommandSource::Mpc),
            _ => Err(UnknownCode(code)),
        }
    }
}

impl CommandSource {
    /// Short name for tables and logs.
    pub const fn name(self) -> &'static str {
        match self {
            CommandSource::Zero => "zero",
            CommandSource::Policy => "policy",
            CommandSource::Safe => "safe",
            CommandSource::Mpc => "mpc",
        }
    }
}

/// The core's answer for one GNC cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleOutputs {
    /// GNC cycle counter of this decision.
    pub cycle: u32,
    /// The mode after this cycle's decision ([`crate::modes::Mode`] code).
    pub mode: u8,
    /// [`CommandSource`] code of `command`.
    pub source: u8,
    /// The guarded command for thruster allocation: always finite and within ±1.
    pub command: ActuatorCommand,
    /// The fault latch is set.
    pub fault_latched: bool,
    /// The mode changed this cycle (the "1_fault" term of the reward when it enters SafeHold).
    pub mode_changed: bool,
}

/// Sentinel for "never" in the cycle fields of [`TelemetryFrame`].
pub const NO_CYCLE: u32 = u32::MAX;

/// One telemetry frame, captured every GNC cycle into a fixed ring.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TelemetryFrame {
    /// GNC cycle counter.
    pub cycle: u32,
    /// Flight-clock time, µs.
    pub time_us: u64,
    /// Mode code after the decision.
    pub mode: u8,
    /// Source code of the command flown.
    pub source: u8,
    /// The guarded command.
    pub command: ActuatorCommand,
    /// Latest anomaly scores seen by the latch.
    pub scores: AnomalyScores,
    /// The threshold τ = μ + k·σ in force.
    pub tau: f32,
    /// The fault latch is set.
    pub fault_latched: bool,
    /// Channel code the latch attributes the fault to, or 255 if none.
    pub attributed_channel: u8,
    /// Cycle of the first above-τ score of the latest excursion, or [`NO_CYCLE`].
    pub fault_onset_cycle: u32,
    /// Cycle the latch last set, or [`NO_CYCLE`].
    pub fault_latch_cycle: u32,
    /// Cycle the latch last cleared, or [`NO_CYCLE`].
    pub fault_clear_cycle: u32,
    /// Cycle slips per rate group, in rate-group table order.
    pub slips: [u32; NUM_RATE_GROUPS],
    /// Maximum execution time per rate group since init, µs.
    pub max_exec_us: [u32; NUM_RATE_GROUPS],
    /// Inputs rejected since init (non-finite values, unknown codes).
    pub inputs_rejected: u32,
    /// Commands the actuator guard had to sanitize since init.
    pub commands_sanitized: u32,
    /// Events raised since init.
    pub events_total: u32,
    /// Events overwritten before anyone read them.
    pub events_dropped: u32,
}
