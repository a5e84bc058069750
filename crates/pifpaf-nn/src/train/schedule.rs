//! The learning-rate schedule (paper Sec. V-C; openpifpaf `optimize.LearningRateLambda`): an
//! exponential warm-up from `warm_up_factor` of the rate, exponential decays by `decay_factor`
//! over `decay_epochs` starting at each epoch of `decay`, and optional warm restarts. Epochs
//! are fractional: the factor changes every step.

/// The schedule's settings, with openpifpaf's CLI names and defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct LrSchedule {
    /// `--lr`: the base learning rate.
    pub lr: f64,
    /// `--lr-decay`: epochs at which a decay starts.
    pub decay: Vec<f64>,
    /// `--lr-decay-factor`.
    pub decay_factor: f64,
    /// `--lr-decay-epochs`: how long a decay takes.
    pub decay_epochs: f64,
    /// `--lr-warm-up-start-epoch`.
    pub warm_up_start_epoch: f64,
    /// `--lr-warm-up-epochs`.
    pub warm_up_epochs: f64,
    /// `--lr-warm-up-factor`.
    pub warm_up_factor: f64,
    /// `--lr-warm-restarts`: epochs of warm restarts.
    pub warm_restarts: Vec<f64>,
    /// `--lr-warm-restart-duration`.
    pub warm_restart_duration: f64,
}

impl Default for LrSchedule {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            decay: Vec::new(),
            decay_factor: 0.1,
            decay_epochs: 1.0,
            warm_up_start_epoch: 0.0,
            warm_up_epochs: 1.0,
            warm_up_factor: 0.001,
            warm_restarts: Vec::new(),
            warm_restart_duration: 0.5,
        }
    }
}

impl LrSchedule {
    /// The learning rate of step `step` (counted from 0 over the whole run) with
    /// `steps_per_epoch` steps an epoch.
    pub fn lr(&self, step: usize, steps_per_epoch: usize) -> f64 {
        self.lr * self.factor(step as f64 / steps_per_epoch.max(1) as f64)
    }

    /// The factor at fractional epoch `t`.
    fn factor(&self, t: f64) -> f64 {
        let mut factor = 1.0;
        let start = self.warm_up_start_epoch;
        if t <= start {
            factor *= self.warm_up_factor;
        } else if t < start + self.warm_up_epochs {
            factor *= self.warm_up_factor.powf(1.0 - (t - start) / self.warm_up_epochs);
        }
        for &d in &self.decay {
            if t >= d + self.decay_epochs {
                factor *= self.decay_factor;
            } else if t > d {
                factor *= self.decay_factor.powf((t - d) / self.decay_epochs);
            }
        }
        for &r in &self.warm_restarts {
            if r <= t && t < r + self.warm_restart_duration {
                factor = factor.powf((t - r) / self.warm_restart_duration);
            }
        }
        factor
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warms_up_exponentially_then_decays() {
        let schedule = LrSchedule { lr: 0.1, decay: vec![2.0], ..Default::default() };
        let lr = |step| schedule.lr(step, 10);
        assert!((lr(0) - 1e-4).abs() < 1e-12, "{}", lr(0));
        // half-way through the warm-up: the geometric mean of start and target
        assert!((lr(5) - 0.1 * 0.001f64.sqrt()).abs() < 1e-12);
        assert!((lr(10) - 0.1).abs() < 1e-12);
        assert!((lr(20) - 0.1).abs() < 1e-12);
        assert!((lr(25) - 0.1 * 0.1f64.sqrt()).abs() < 1e-12);
        assert!((lr(30) - 0.01).abs() < 1e-12);
        assert!((lr(100) - 0.01).abs() < 1e-12);
    }

    #[test]
    fn warm_restarts_start_from_the_rate_power() {
        let schedule = LrSchedule {
            lr: 1.0,
            warm_up_epochs: 0.0,
            warm_up_start_epoch: -1.0,
            decay: vec![0.0],
            decay_epochs: 1.0,
            warm_restarts: vec![2.0],
            ..Default::default()
        };
        // decayed to 0.1 by epoch 1; at the restart the factor is 0.1^0 = 1
        assert!((schedule.lr(20, 10) - 1.0).abs() < 1e-12);
        assert!((schedule.lr(30, 10) - 0.1).abs() < 1e-12);
    }
}
