//! The goal's cooperative beacon: range and bearing at 1 Hz, σ 0.1 m + 1% of range and 0.5°
//! (SPEC §4). Between fixes the last fix is repeated with `fresh = false`.

use rapier3d::math::{Rotation, Vector};

use fsw::icd::BeaconFix;

use crate::rng::SimRng;

/// Range noise floor, metres.
pub const RANGE_SIGMA_M: f32 = 0.1;
/// Range noise proportional part.
pub const RANGE_SIGMA_FRACTION: f32 = 0.01;
/// Bearing noise σ, degrees.
pub const BEARING_SIGMA_DEG: f32 = 0.5;

/// The beacon receiver.
pub struct Beacon {
    last: BeaconFix,
    rng: SimRng,
}

/// Noise-free range, azimuth and elevation of `rel_body` (goal relative to the vehicle, in `B`).
pub fn range_bearing(rel_body: [f32; 3]) -> (f32, f32, f32) {
    let [x, y, z] = rel_body;
    let range = (x * x + y * y + z * z).sqrt();
    (range, y.atan2(x), z.atan2((x * x + y * y).sqrt()))
}

impl Beacon {
    /// A receiver drawing its noise from `rng`.
    pub fn new(rng: SimRng) -> Self {
        Beacon {
            last: BeaconFix::default(),
            rng,
        }
    }

    /// The fix for this step; a new one is measured when `fix_due`.
    pub fn read(
        &mut self,
        vehicle_pos: [f32; 3],
        q_ib: Rotation,
        goal: [f32; 3],
        fix_due: bool,
    ) -> BeaconFix {
        if !fix_due {
            return BeaconFix {
                fresh: false,
                ..self.last
            };
        }
        let rel = q_ib
            * Vector::new(
                goal[0] - vehicle_pos[0],
                goal[1] - vehicle_pos[1],
                goal[2] - vehicle_pos[2],
            );
        let (r, az, el) = range_bearing([rel.x, rel.y, rel.z]);
        let sr = RANGE_SIGMA_M + RANGE_SIGMA_FRACTION * r;
        let sb = BEARING_SIGMA_DEG.to_radians() as f64;
        self.last = BeaconFix {
            range_m: (r + self.rng.gauss(sr as f64) as f32).max(0.0),
            azimuth_rad: az + self.rng.gauss(sb) as f32,
            elevation_rad: (el + self.rng.gauss(sb) as f32)
                .clamp(-core::f32::consts::FRAC_PI_2, core::f32::consts::FRAC_PI_2),
            fresh: true,
        };
        self.last
    }
}
