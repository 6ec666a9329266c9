//! Seeded sensor noise (paper section 7): zero-mean white Gaussian noise on the
//! measured position ("GPS", variance per axis, m^2) and heading ("encoder", rad^2).
//!
//! The generator is ChaCha8 seeded from `run.seed` on its own stream, drawing
//! `x, y, theta` in that order, one triple per measurement: the sequence depends on
//! nothing but the seed and the number of draws, so every executor repeats it.

use asmc_cbf::config::NoiseConfig;
use asmc_cbf::geometry::Pose;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// A seeded source of measurement noise.
#[derive(Debug, Clone)]
pub struct SensorNoise {
    enabled: bool,
    /// Standard deviation of the position noise per axis, m.
    position_sd_m: f64,
    /// Standard deviation of the heading noise, rad.
    heading_sd_rad: f64,
    rng: ChaCha8Rng,
}

impl SensorNoise {
    /// Noise per `cfg` (variances are validated in
    /// [`asmc_cbf::config::plant::VARIANCE`]; anything else counts as 0), seeded with
    /// `seed` on ChaCha stream `stream`.
    pub fn new(cfg: &NoiseConfig, seed: u64, stream: u64) -> Self {
        let sd = |var: f64| {
            if var > 0.0 && var.is_finite() {
                var.sqrt()
            } else {
                0.0
            }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Self {
            enabled: cfg.enabled,
            position_sd_m: sd(cfg.position_variance_m2),
            heading_sd_rad: sd(cfg.heading_variance_rad2),
            rng,
        }
    }

    /// Whether noise is added at all.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// One noise sample `[nx_m, ny_m, nth_rad]`; zeros (and no draw) when disabled.
    pub fn draw(&mut self) -> [f64; 3] {
        if !self.enabled {
            return [0.0; 3];
        }
        let nx: f64 = self.rng.sample(StandardNormal);
        let ny: f64 = self.rng.sample(StandardNormal);
        let nth: f64 = self.rng.sample(StandardNormal);
        [
            nx * self.position_sd_m,
            ny * self.position_sd_m,
            nth * self.heading_sd_rad,
        ]
    }

    /// `pose` plus one noise sample.
    pub fn corrupt(&mut self, pose: Pose) -> Pose {
        let [nx, ny, nth] = self.draw();
        Pose::new(pose.x_m + nx, pose.y_m + ny, pose.theta_rad + nth)
    }
}
