//! The one conversion from a sensor frame to a network's input, shared by the learned pilot and
//! the trainers, so a policy sees in training exactly what it sees in flight.

use fsw::icd::NavEstimate;
use models::features::Observation as ModelObservation;

use crate::frame::SensorInput;

/// Writes the LiDAR hit counts and the RGB-D pixels of `obs` into the model's flat buffers
/// (`lidar` x-major `[x][y][z]`, `camera` row-major `[row][col][channel]`). Returns false, and
/// leaves the buffers unspecified, when the sizes disagree.
pub fn fill_bulk(obs: &SensorInput, lidar: &mut [f32], camera: &mut [f32]) -> bool {
    let grid = obs.lidar.grid.as_slice();
    if grid.len() != lidar.len() || obs.camera.pixels.len() * 4 != camera.len() {
        return false;
    }
    for (d, s) in lidar.iter_mut().zip(grid) {
        *d = f32::from(*s);
    }
    for (d, px) in camera.chunks_exact_mut(4).zip(&obs.camera.pixels) {
        d.copy_from_slice(px);
    }
    true
}

/// The model observation over buffers [`fill_bulk`] filled, with the navigation estimate `nav`
/// and the frame's IMU and dosimeter.
pub fn model_observation<'a>(
    obs: &SensorInput,
    nav: &NavEstimate,
    lidar: &'a [f32],
    camera: &'a [f32],
) -> ModelObservation<'a> {
    ModelObservation {
        lidar,
        camera,
        imu: obs.frame.imu,
        nav: *nav,
        radiation: obs.frame.radiation,
    }
}
