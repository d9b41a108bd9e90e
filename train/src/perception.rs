//! Is a learned policy's collision rate perception-limited? The teacher MPC flies the same
//! plant episodes twice: once avoiding the LiDAR returns themselves (as the SIL's MPC and the
//! teacher do), once seeing only what the policy's LiDAR input holds, the occupied cells of the
//! 32×32×8 grid (3.125 m cubes), each as the sphere around its cell. If the MPC collides much
//! more on the grid, the grid, not the optimizer, bounds what a policy can learn to avoid.
//! `aeronav train perception` prints the table beside the policy's own flights (`ppo::probe`).

use fsw::icd::{LIDAR_GRID_DIMS, LIDAR_GRID_HALF_EXTENT_M};
use gnc::mpc::Obstacle;
use rayon::prelude::*;
use sim_harness::EnvConfig;
use stack::obstacles::{obstacles_from_points, MAX_CLUSTERS, PERCEPTION_RANGE_M};

use crate::error::Result;
use crate::plant::{sil_nav_config, PlantEnv};
use crate::ppo::TrainEnv;
use crate::teacher::{Approach, Labeller, FULL_NOISE_TIMESTEPS};

/// Decisions per episode at most (the training episodes' 120 s).
const MAX_STEPS: usize = 2400;

/// What the MPC's obstacles are built from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObstacleView {
    /// The LiDAR returns, clustered into spheres (the SIL's and the teacher's).
    Returns,
    /// The occupied cells of the policy's LiDAR grid, each its cell's bounding sphere.
    GridCells,
}

/// How a set of flights ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Tally {
    /// Episodes flown.
    pub episodes: usize,
    /// Reached the goal without a collision.
    pub successes: usize,
    /// Hit a fragment.
    pub collisions: usize,
}

/// The obstacles of one sweep's `points` (sensor frame = `B`) under `view`.
pub fn view_obstacles(points: &[[f32; 3]], view: ObstacleView) -> Vec<Obstacle> {
    match view {
        ObstacleView::Returns => obstacles_from_points(points),
        ObstacleView::GridCells => grid_obstacles(points),
    }
}

/// One sphere per occupied grid cell within the MPC's range: centred on the cell, radius its
/// half-diagonal (the hit may lie anywhere inside), nearest first, at most [`MAX_CLUSTERS`].
fn grid_obstacles(points: &[[f32; 3]]) -> Vec<Obstacle> {
    let size: [f64; 3] = std::array::from_fn(|k| {
        2.0 * f64::from(LIDAR_GRID_HALF_EXTENT_M[k]) / LIDAR_GRID_DIMS[k] as f64
    });
    let radius = 0.5 * (size[0] * size[0] + size[1] * size[1] + size[2] * size[2]).sqrt();
    let mut cells: Vec<(usize, usize, usize)> = points
        .iter()
        .filter(|p| p.iter().all(|x| x.is_finite()))
        .filter_map(|&p| stack::frame::VoxelGrid::cell_of(p))
        .collect();
    cells.sort_unstable();
    cells.dedup();
    let mut out: Vec<Obstacle> = cells
        .into_iter()
        .map(|(ix, iy, iz)| {
            let idx = [ix, iy, iz];
            let centre: [f64; 3] = std::array::from_fn(|k| {
                -f64::from(LIDAR_GRID_HALF_EXTENT_M[k]) + (idx[k] as f64 + 0.5) * size[k]
            });
            Obstacle {
                centre_body_m: centre,
                radius_m: radius,
            }
        })
        .filter(|o| norm(o.centre_body_m) - o.radius_m <= f64::from(PERCEPTION_RANGE_M))
        .collect();
    out.sort_by(|a, b| {
        (norm(a.centre_body_m) - a.radius_m).total_cmp(&(norm(b.centre_body_m) - b.radius_m))
    });
    out.truncate(MAX_CLUSTERS);
    out
}

fn norm(c: [f64; 3]) -> f64 {
    (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
}

/// Flies the teacher MPC (privileged navigation state, obstacles from `view`) on one episode per
/// reset seed, at full noise, side by side on rayon's threads.
pub fn fly_mpc(env_cfg: &EnvConfig, seeds: &[u64], view: ObstacleView) -> Result<Tally> {
    let ends = seeds
        .par_iter()
        .map(|&seed| -> Result<(bool, bool)> {
            let mut env = PlantEnv::new(env_cfg.clone(), sil_nav_config())?;
            let mut obs = env.reset(seed, FULL_NOISE_TIMESTEPS)?;
            let mut mpc = Labeller::new(Approach::ConstantDeceleration)?;
            let mut collided = false;
            for _ in 0..MAX_STEPS {
                mpc.observe_with(&obs.obs, |p| view_obstacles(p, view));
                let a = mpc.label(env.env())?;
                let (step, info) = env.step_full(&a)?;
                collided |= info.collided;
                obs = step.obs;
                if step.terminated || step.truncated {
                    return Ok((step.success, collided));
                }
            }
            Ok((false, collided))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Tally {
        episodes: ends.len(),
        successes: ends.iter().filter(|e| e.0).count(),
        collisions: ends.iter().filter(|e| e.1).count(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// TRN-076: the grid view makes one sphere per occupied cell, centred on the cell and
    /// containing all of it, nearest first, cells beyond the MPC's range left out.
    #[test]
    fn trn_076_grid_cells_become_spheres_around_their_cells() {
        // Two returns in one cell (x ∈ [3.125, 6.25)), one in the next cell along y, one far.
        let pts = [
            [3.5, 0.2, 0.1],
            [5.9, 1.0, 1.2],
            [4.0, 3.3, 0.1],
            [45.0, 0.0, 0.0],
            [f32::NAN, 0.0, 0.0],
        ];
        let obs = grid_obstacles(&pts);
        assert_eq!(obs.len(), 2);
        let half_diag = 0.5 * 3.125 * 3f64.sqrt();
        for o in &obs {
            assert!((o.radius_m - half_diag).abs() < 1e-9);
        }
        assert!((obs[0].centre_body_m[0] - 4.6875).abs() < 1e-9);
        assert!((obs[0].centre_body_m[1] - 1.5625).abs() < 1e-9);
        assert!((obs[1].centre_body_m[1] - 4.6875).abs() < 1e-9);
        // Every return lies inside its cell's sphere.
        for p in &pts[..3] {
            assert!(obs.iter().any(|o| {
                let d: f64 = (0..3)
                    .map(|k| (f64::from(p[k]) - o.centre_body_m[k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                d <= o.radius_m
            }));
        }
    }
}
