//! Feedback loss and skipped cycles for the offline simulation: which cycles of a run have a
//! fresh sample, lose it, or are skipped by the loop, drawn from a seeded ChaCha8 generator.
//!
//! Three mechanisms, as a bench meets them:
//! - random loss: each cycle's feedback is lost with probability `loss_pct` / 100, on its own;
//! - bursts: `burst_cycles` consecutive cycles lose their feedback (a bus error, a host stall);
//!   a burst starts at a cycle with probability `bursts_per_s` T, so `bursts_per_s` on average;
//! - skipped cycles: a grid point passes with no cycle at all, with probability `skip_pct` / 100,
//!   as the core's overrun policy makes them (`rt_core::rt::timer`: an overrun skips to the next
//!   future grid point, nothing is caught up): no Sync, no sample, no command; the valve keeps
//!   the last command.
//!
//! A cycle without its feedback is run as the core runs it: `Controller::step_missed`, or the
//! last command held where the controller has none to give; after `max_misses` misses in a row
//! the safe command (the valve latches it until re-armed, so the run ends there, in the safe
//! state). Every cycle draws the same three numbers whatever happens, so one seed gives one
//! sequence of events at every setting.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// What the loss model does to a run; the default loses nothing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// Probability that one cycle's feedback is lost, independently of the others, %.
    pub loss_pct: f64,
    /// Length of each loss burst, cycles (0: no bursts).
    pub burst_cycles: u32,
    /// Mean number of bursts per second of run.
    pub bursts_per_s: f64,
    /// Probability that a grid point is skipped (the previous cycle overran), %.
    pub skip_pct: f64,
    /// Misses in a row after which the safe command is sent (the core's `max_misses`, whose
    /// default is 10: `daemon::config`).
    pub max_misses: u32,
    /// Seed of the ChaCha8 generator (value-stable across platforms and versions).
    pub seed: u64,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            loss_pct: 0.0,
            burst_cycles: 0,
            bursts_per_s: 1.0,
            skip_pct: 0.0,
            max_misses: 10,
            seed: 1,
        }
    }
}

impl LossConfig {
    /// Why the configuration cannot be run, naming the field.
    pub fn validate(&self) -> Result<(), crate::SimError> {
        let bad = |field, value, need| Err(crate::SimError::Config { field, value, need });
        for (field, v) in [("loss_pct", self.loss_pct), ("skip_pct", self.skip_pct)] {
            if !(v.is_finite() && (0.0..=100.0).contains(&v)) {
                return bad(field, v, "a percentage within [0, 100]");
            }
        }
        if !(self.bursts_per_s.is_finite() && self.bursts_per_s >= 0.0) {
            return bad("bursts_per_s", self.bursts_per_s, "finite and >= 0");
        }
        if self.max_misses == 0 {
            return bad("max_misses", 0.0, "at least 1");
        }
        Ok(())
    }
}

/// What happens to one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CycleEvent {
    /// The cycle has its fresh sample.
    Fresh,
    /// The cycle runs, without its sample (lost, or too late for the cycle).
    Lost,
    /// The grid point passes with no cycle: no sample, no command.
    Skipped,
}

/// The sequence of cycle events of one run.
#[derive(Debug)]
pub struct LossModel {
    cfg: LossConfig,
    rng: ChaCha8Rng,
    p_loss: f64,
    p_burst: f64,
    p_skip: f64,
    burst_left: u32,
}

impl LossModel {
    /// The model for a run at `period_s`.
    pub fn new(cfg: LossConfig, period_s: f64) -> Self {
        let p_burst = if cfg.burst_cycles == 0 {
            0.0
        } else {
            (cfg.bursts_per_s * period_s).min(1.0)
        };
        Self {
            cfg,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            p_loss: cfg.loss_pct / 100.0,
            p_burst,
            p_skip: cfg.skip_pct / 100.0,
            burst_left: 0,
        }
    }

    pub fn config(&self) -> &LossConfig {
        &self.cfg
    }

    /// The next cycle's event.
    pub fn next_event(&mut self) -> CycleEvent {
        let skip: f64 = self.rng.random();
        let burst: f64 = self.rng.random();
        let loss: f64 = self.rng.random();
        // a burst runs on through skipped grid points: it is a stretch of time
        let in_burst = if self.burst_left > 0 {
            self.burst_left -= 1;
            true
        } else if burst < self.p_burst {
            self.burst_left = self.cfg.burst_cycles - 1;
            true
        } else {
            false
        };
        if skip < self.p_skip {
            CycleEvent::Skipped
        } else if in_burst || loss < self.p_loss {
            CycleEvent::Lost
        } else {
            CycleEvent::Fresh
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(cfg: LossConfig, period_s: f64, n: usize) -> (usize, usize, usize) {
        let mut m = LossModel::new(cfg, period_s);
        let mut c = (0, 0, 0);
        for _ in 0..n {
            match m.next_event() {
                CycleEvent::Fresh => c.0 += 1,
                CycleEvent::Lost => c.1 += 1,
                CycleEvent::Skipped => c.2 += 1,
            }
        }
        c
    }

    #[test]
    fn the_default_loses_nothing() {
        assert_eq!(count(LossConfig::default(), 1e-3, 100_000), (100_000, 0, 0));
    }

    #[test]
    fn rates_are_as_configured_and_a_seed_repeats() {
        let cfg = LossConfig {
            loss_pct: 1.0,
            skip_pct: 0.5,
            ..LossConfig::default()
        };
        let (_, lost, skipped) = count(cfg, 1e-3, 1_000_000);
        // binomial, n = 1e6: 5 standard deviations are 500 and 350
        assert!((lost as f64 - 0.995 * 0.01e6).abs() < 500.0, "{lost}");
        assert!((skipped as f64 - 0.005e6).abs() < 350.0, "{skipped}");
        assert_eq!(count(cfg, 1e-3, 10_000), count(cfg, 1e-3, 10_000));
        let other = LossConfig { seed: 2, ..cfg };
        assert_ne!(count(cfg, 1e-3, 10_000), count(other, 1e-3, 10_000));
    }

    #[test]
    fn bursts_are_runs_of_their_length() {
        let cfg = LossConfig {
            burst_cycles: 5,
            bursts_per_s: 2.0,
            ..LossConfig::default()
        };
        let mut m = LossModel::new(cfg, 1e-3);
        let events: Vec<CycleEvent> = (0..200_000).map(|_| m.next_event()).collect();
        let mut runs = Vec::new();
        let mut len = 0;
        for e in &events {
            if *e == CycleEvent::Lost {
                len += 1;
            } else if len > 0 {
                runs.push(len);
                len = 0;
            }
        }
        assert!(!runs.is_empty());
        // two bursts can touch (one starting as the other ends): a multiple of 5, never less
        assert!(runs.iter().all(|&n| n % 5 == 0), "{runs:?}");
        // 200 s at 2 per second
        assert!((runs.len() as f64 - 400.0).abs() < 100.0, "{}", runs.len());
    }
}
