//! A run's course in time: its named schedules ([`Schedule`]: rounds, epochs, the label
//! update's round and the learning rate's course) and the learning rate at each step
//! ([`LrSchedule`]: the paper's fixed rate, or a cosine decay from it to zero over every step
//! of every round, as PyTorch's `CosineAnnealingLR` stepped per batch with `T_max` the run's
//! steps and `eta_min` 0).

use serde::{Deserialize, Serialize};

/// How the learning rate moves over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LrSchedule {
    /// The same rate throughout (the paper's).
    #[default]
    Fixed,
    /// Half a cosine from the rate to zero over the run's steps.
    Cosine,
}

impl LrSchedule {
    /// The rate of step `step` (from 0) of a run of `steps` steps that starts at `base`.
    pub fn rate(self, base: f64, step: usize, steps: usize) -> f64 {
        match self {
            LrSchedule::Fixed => base,
            LrSchedule::Cosine => {
                let t = step.min(steps) as f64 / steps.max(1) as f64;
                0.5 * base * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }
}

/// When the pseudo-labels are updated (paper section 5.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UpdateStrategy {
    /// Never: the initial pseudo-labels throughout.
    Initial,
    /// Once, before round `update_after` (the paper's).
    Once,
    /// Before every round from `update_after` on.
    EveryRound,
}

/// A named schedule, whose settings each have their own option to override them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// The recipe measured on the CamVid split (docs/experiments.md, "The recipe search").
    #[default]
    Recipe,
    /// The paper's: 10 rounds of 5 epochs, the update before round 4, a fixed rate.
    Paper,
}

/// What a [`Schedule`] sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScheduleSettings {
    /// Rounds.
    pub rounds: usize,
    /// Epochs per round.
    pub epochs: usize,
    /// When the labels are updated.
    pub update: UpdateStrategy,
    /// The first round trained on updated labels.
    pub update_after: usize,
    /// The learning rate's course.
    pub lr_schedule: LrSchedule,
}

impl Schedule {
    /// Its settings.
    pub fn settings(self) -> ScheduleSettings {
        match self {
            Schedule::Recipe => RECIPE,
            Schedule::Paper => ScheduleSettings {
                rounds: 10,
                epochs: 5,
                update: UpdateStrategy::Once,
                update_after: 3,
                lr_schedule: LrSchedule::Fixed,
            },
        }
    }
}

/// The recipe (docs/experiments.md, "The recipe search"): on the CamVid split, majority labels,
/// ten rounds of one epoch at a fixed rate without the label update gave 87.0 and 87.8 mIoU on
/// the test log at seeds 0 and 1 (five rounds: 86.4 and 86.3; validation still rising at round
/// 10), against 85.9 and 85.0 for five rounds with the update after round 4 and 81.9 with it
/// after round 2; a cosine decay did no better, nor did soft targets. `update_after` is where
/// `--update once` puts the update.
const RECIPE: ScheduleSettings = ScheduleSettings {
    rounds: 10,
    epochs: 1,
    update: UpdateStrategy::Initial,
    update_after: 4,
    lr_schedule: LrSchedule::Fixed,
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recipe_has_no_label_update_and_the_paper_its_one() {
        let recipe = Schedule::Recipe.settings();
        assert_eq!(
            (recipe.rounds, recipe.epochs, recipe.update),
            (10, 1, UpdateStrategy::Initial)
        );
        let paper = Schedule::Paper.settings();
        assert_eq!(
            (paper.rounds, paper.epochs, paper.update, paper.update_after),
            (10, 5, UpdateStrategy::Once, 3)
        );
    }

    #[test]
    fn cosine_starts_at_the_rate_halves_midway_and_ends_at_zero() {
        let s = LrSchedule::Cosine;
        assert_eq!(s.rate(1e-3, 0, 100), 1e-3);
        assert!((s.rate(1e-3, 50, 100) - 5e-4).abs() < 1e-12);
        assert!(s.rate(1e-3, 100, 100).abs() < 1e-12);
        assert!(s.rate(1e-3, 30, 100) > s.rate(1e-3, 31, 100));
        assert_eq!(LrSchedule::Fixed.rate(1e-3, 99, 100), 1e-3);
    }
}
