//! The plant's sensors (SPEC §3–4). Each owns its noise stream, so adding a draw to one never
//! changes another's output.

pub mod beacon;
pub mod camera;
pub mod imu;
pub mod lidar;
pub mod radiation;
