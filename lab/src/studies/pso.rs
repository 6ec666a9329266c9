//! Particle swarm minimisation over a box, with argmin's maintained
//! [`ParticleSwarm`] (SPSO 2011, Zambrano-Bigiarini et al. 2013; the paper's eq. 57-62
//! are the same inertia / cognitive / social update).
//!
//! argmin expresses everything this study needs, so we use it rather than our own:
//! - **Seeding**: `with_rng_generator(StdRng::seed_from_u64(seed))`; every random draw
//!   (initial positions, velocities, the per-iteration pulls) comes from that one
//!   generator, in the main thread, in particle order.
//! - **Parallel evaluation**: argmin's `rayon` feature makes `Problem::bulk_cost` a
//!   `par_iter().map(cost).collect()`, which keeps the particles' order; the swarm update
//!   that reads the costs runs sequentially afterwards. Each cost is a pure function of
//!   the position, so a seeded run repeats exactly, bit for bit, whatever the number of
//!   threads or their scheduling.
//! - **History**: an observer records the best cost after the initial swarm and after
//!   every iteration (paper Fig. 17) and advances the progress bar.
//!
//! A non-finite cost is replaced by `+inf` so a diverged evaluation can never become the
//! swarm's best.

use argmin::core::observers::{Observe, ObserverMode};
use argmin::core::{CostFunction, Error as ArgminError, Executor, State, KV};
use argmin::solver::particleswarm::ParticleSwarm;
use indicatif::ProgressBar;
use rand::SeedableRng;
use std::sync::{Arc, Mutex};

/// Swarm size, iteration count and seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PsoSettings {
    pub particles: usize,
    pub iterations: u64,
    pub seed: u64,
}

/// What a PSO run found.
#[derive(Clone, Debug, PartialEq)]
pub struct PsoResult {
    /// Best position.
    pub best: Vec<f64>,
    /// Its cost.
    pub best_cost: f64,
    /// Best cost after the initial swarm (index 0) and after each iteration.
    pub history: Vec<f64>,
    /// Cost evaluations made.
    pub evaluations: u64,
}

/// Bad PSO input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PsoError {
    #[error("pso: the swarm needs at least one particle, got 0")]
    NoParticles,
    #[error("pso: at least one iteration is needed, got 0")]
    NoIterations,
    #[error("pso: no parameters to optimise (empty bounds)")]
    Empty,
    #[error("pso: {lower} lower and {upper} upper bounds given; they must have the same length")]
    Length { lower: usize, upper: usize },
    #[error("pso: bound {index} ({name}) must be finite with lower <= upper, got [{lo}, {hi}]")]
    Bound {
        index: usize,
        name: String,
        lo: f64,
        hi: f64,
    },
    #[error("pso: argmin failed: {0}")]
    Solver(String),
}

/// Check the swarm size and the iteration count (both at least 1).
pub fn check_settings(settings: PsoSettings) -> Result<(), PsoError> {
    if settings.particles == 0 {
        return Err(PsoError::NoParticles);
    }
    if settings.iterations == 0 {
        return Err(PsoError::NoIterations);
    }
    Ok(())
}

/// Check a box: same lengths, finite, `lo <= hi`. `names` labels the messages.
pub fn check_bounds(lower: &[f64], upper: &[f64], names: &[&str]) -> Result<(), PsoError> {
    if lower.len() != upper.len() {
        return Err(PsoError::Length {
            lower: lower.len(),
            upper: upper.len(),
        });
    }
    if lower.is_empty() {
        return Err(PsoError::Empty);
    }
    for (i, (&lo, &hi)) in lower.iter().zip(upper).enumerate() {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(PsoError::Bound {
                index: i,
                name: names.get(i).map_or(format!("x{i}"), |s| s.to_string()),
                lo,
                hi,
            });
        }
    }
    Ok(())
}

struct Problem<F> {
    f: F,
}

impl<F: Fn(&[f64]) -> f64 + Sync + Send> CostFunction for Problem<F> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, ArgminError> {
        let c = (self.f)(p);
        Ok(if c.is_finite() { c } else { f64::INFINITY })
    }
}

/// Records the best cost per iteration and ticks the progress bar.
#[derive(Clone)]
struct History {
    best: Arc<Mutex<Vec<f64>>>,
    bar: Option<ProgressBar>,
}

impl<I: State<Float = f64>> Observe<I> for History {
    fn observe_init(&mut self, _name: &str, state: &I, _kv: &KV) -> Result<(), ArgminError> {
        self.push(state.get_best_cost());
        Ok(())
    }
    fn observe_iter(&mut self, state: &I, _kv: &KV) -> Result<(), ArgminError> {
        self.push(state.get_best_cost());
        if let Some(b) = &self.bar {
            b.inc(1);
            b.set_message(format!("best J = {:.4}", state.get_best_cost()));
        }
        Ok(())
    }
}

impl History {
    fn push(&self, c: f64) {
        if let Ok(mut v) = self.best.lock() {
            v.push(c);
        }
    }
}

/// Minimise `f` over the box `[lower, upper]` (see the module docs). `names` only
/// labels error messages. `bar`, when given, advances once per iteration.
pub fn minimize<F>(
    f: F,
    lower: &[f64],
    upper: &[f64],
    names: &[&str],
    settings: PsoSettings,
    bar: Option<ProgressBar>,
) -> Result<PsoResult, PsoError>
where
    F: Fn(&[f64]) -> f64 + Sync + Send,
{
    check_settings(settings)?;
    check_bounds(lower, upper, names)?;
    let solver = ParticleSwarm::new((lower.to_vec(), upper.to_vec()), settings.particles)
        .with_rng_generator(rand::rngs::StdRng::seed_from_u64(settings.seed));
    let history = History {
        best: Arc::new(Mutex::new(Vec::with_capacity(
            settings.iterations as usize + 1,
        ))),
        bar,
    };
    let best = Arc::clone(&history.best);
    let res = Executor::new(Problem { f }, solver)
        .configure(|state| state.max_iters(settings.iterations).counting(true))
        .add_observer(history, ObserverMode::Always)
        .run()
        .map_err(|e| PsoError::Solver(e.to_string()))?;
    let state = res.state();
    let particle = state
        .get_best_param()
        .ok_or_else(|| PsoError::Solver("no best particle in the final state".into()))?;
    let evaluations = state
        .get_func_counts()
        .get("cost_count")
        .copied()
        .unwrap_or(0);
    let history = best.lock().map(|v| v.clone()).unwrap_or_default();
    Ok(PsoResult {
        best: particle.position.clone(),
        best_cost: state.get_best_cost(),
        history,
        evaluations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(particles: usize, iterations: u64) -> PsoSettings {
        PsoSettings {
            particles,
            iterations,
            seed: 7,
        }
    }

    #[test]
    fn history_has_one_entry_per_iteration_and_never_rises() {
        let r = minimize(
            |x| x.iter().map(|v| v * v).sum(),
            &[-1.0; 3],
            &[1.0; 3],
            &[],
            settings(10, 20),
            None,
        )
        .unwrap();
        assert_eq!(r.history.len(), 21);
        assert!(
            r.history.windows(2).all(|w| w[1] <= w[0]),
            "{:?}",
            r.history
        );
        assert_eq!(r.evaluations, 10 * 21);
        assert_eq!(r.best_cost, *r.history.last().unwrap());
    }
}
