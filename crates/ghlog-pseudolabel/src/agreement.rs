//! How far the sources agree on a log, and when that is too little to train on.
//!
//! Per pixel of the frames run through the models, each source's prediction converted to the
//! target classes: the pixel is *agreed* when every source gives it the same target class. Per
//! target class, the pixels that some source gives it and those that every source does: their
//! ratio is how far the sources agree on that class. Sources that fit the camera agree on most
//! of it; sources that do not (a top-down field camera, for models trained on street scenes)
//! agree on little, and their fused labels are then no training data: that is a warning with
//! the figures and the way forward (docs/commands.md gives the measurements behind
//! [`LOW_AGREEMENT`]).

use serde::Serialize;

use ghlog_labels::IGNORE;

/// Below this share of agreed pixels the sources are said not to fit the camera (the default of
/// `--min-agreement`). On the four
/// CamVid logs, where the sources are right (80.5-85.1 mIoU on the test log), the share is
/// 0.65-0.75 ([`FIT_RANGE`], docs/commands.md); on synthetic greenhouse scenes that the
/// sources were not trained for, 0.24.
pub const LOW_AGREEMENT: f64 = 0.4;
/// The lowest and highest share of agreed pixels measured on the CamVid logs (the warning
/// quotes them).
pub const FIT_RANGE: (f64, f64) = (0.65, 0.75);
/// Below this agreement on one class (of a class some source gives at least
/// [`MIN_CLASS_SHARE`] of the pixels) the warning names the class: on the CamVid logs the
/// lowest class agreement is 0.375 (artificial objects); on the synthetic scenes plant is 0.03
/// and ground 0.0. A class alone does not warn: on synthetic test scenes whose sources agree
/// on 69% of the pixels, a thin class was at 7%.
pub const LOW_CLASS_AGREEMENT: f64 = 0.15;
/// The share of the pixels some source must give a class for its agreement to count.
pub const MIN_CLASS_SHARE: f64 = 0.01;

/// Up to this many target classes, a frame's counts go through a histogram of per-pixel class
/// sets (2^12 counters); beyond, pixel by pixel.
const SET_CLASSES: usize = 12;

/// The sums behind [`Agreement`], over the frames run through the models.
#[derive(Debug, Clone, Default)]
pub struct AgreementCounts {
    /// Pixels seen.
    pub pixels: u64,
    /// Pixels every source gives one target class.
    pub agreed: u64,
    /// Per target class: (pixels some source gives it, pixels every source gives it).
    pub classes: Vec<(u64, u64)>,
}

impl AgreementCounts {
    /// Adds one frame's predictions (each source's, as target class ids; [`IGNORE`] where a
    /// source has no target class). One source has nothing to agree with: nothing is counted.
    pub fn add(&mut self, preds: &[&[u8]], n_targets: usize) {
        let Some((first, rest)) = preds.split_first() else {
            return;
        };
        if rest.is_empty() {
            return;
        }
        self.classes.resize(n_targets, (0, 0));
        self.pixels += first.len() as u64;
        if n_targets <= SET_CLASSES {
            self.add_by_sets(first, rest, n_targets);
        } else {
            self.add_by_pixel(first, rest, n_targets);
        }
    }

    /// [`AgreementCounts::add`] through a histogram of each pixel's set of classes given (a bit
    /// a class): one pass over the pixels, then one over the sets (pixel by pixel, a 1080p
    /// frame cost a tenth of a run's cycles with the test models).
    fn add_by_sets(&mut self, first: &[u8], rest: &[&[u8]], n_targets: usize) {
        // A class id's bit (none past the target classes).
        let mut bits = [0usize; 256];
        for (c, b) in bits.iter_mut().take(n_targets).enumerate() {
            *b = 1 << c;
        }
        let bit = |c: u8| bits.get(usize::from(c)).copied().unwrap_or(0);
        let mut sets = vec![0u64; 1 << n_targets];
        for (i, &a) in first.iter().enumerate() {
            let (mut set, mut same) = (bit(a), true);
            for p in rest {
                let b = p.get(i).copied().unwrap_or(IGNORE);
                same &= b == a;
                set |= bit(b);
            }
            if let Some(n) = sets.get_mut(set) {
                *n += 1;
            }
            if let Some((_, all)) = self.classes.get_mut(usize::from(a)).filter(|_| same) {
                *all += 1;
                self.agreed += 1;
            }
        }
        for (set, &count) in sets.iter().enumerate().filter(|(_, &n)| n > 0) {
            for (c, (some, _)) in self.classes.iter_mut().enumerate() {
                *some += count * ((set >> c) & 1) as u64;
            }
        }
    }

    /// [`AgreementCounts::add`] pixel by pixel, for more classes than [`SET_CLASSES`].
    fn add_by_pixel(&mut self, first: &[u8], rest: &[&[u8]], n_targets: usize) {
        let mut seen = vec![false; n_targets];
        for (i, &a) in first.iter().enumerate() {
            let mut same = true;
            seen.iter_mut().for_each(|s| *s = false);
            if let Some(s) = seen.get_mut(usize::from(a)) {
                *s = true;
            }
            for p in rest {
                let b = p.get(i).copied().unwrap_or(IGNORE);
                same &= b == a;
                if let Some(s) = seen.get_mut(usize::from(b)) {
                    *s = true;
                }
            }
            let agreed = same && usize::from(a) < n_targets;
            self.agreed += u64::from(agreed);
            for (c, (some, _)) in seen.iter().zip(self.classes.iter_mut()) {
                *some += u64::from(*c);
            }
            if let Some((_, all)) = self.classes.get_mut(usize::from(a)).filter(|_| agreed) {
                *all += 1;
            }
        }
    }

    /// The figures, `None` when fewer than two sources ran (or no frame did); `threshold`: the
    /// share of agreed pixels under which they are low (0: never).
    pub fn figures(&self, classes: &[String], threshold: f64) -> Option<Agreement> {
        if self.pixels == 0 {
            return None;
        }
        let overall = self.agreed as f64 / self.pixels as f64;
        let classes: Vec<ClassAgreement> = classes
            .iter()
            .zip(&self.classes)
            .map(|(class, &(some, all))| {
                let agreement = (some > 0).then(|| all as f64 / some as f64);
                ClassAgreement {
                    class: class.clone(),
                    some,
                    all,
                    agreement,
                    low: some as f64 >= MIN_CLASS_SHARE * self.pixels as f64
                        && agreement.is_some_and(|a| a < LOW_CLASS_AGREEMENT),
                }
            })
            .collect();
        Some(Agreement {
            overall,
            low: overall < threshold,
            threshold,
            classes,
        })
    }
}

/// How far the sources agree on a run's frames.
#[derive(Debug, Clone, Serialize)]
pub struct Agreement {
    /// The share of pixels every source gives one target class.
    pub overall: f64,
    /// `overall` is under `threshold`: the sources do not fit this camera (a warning, which
    /// names the classes of low agreement).
    pub low: bool,
    /// The share under which it warns (`--min-agreement`, [`LOW_AGREEMENT`] by default).
    pub threshold: f64,
    /// Per target class.
    pub classes: Vec<ClassAgreement>,
}

/// How far the sources agree on one class.
#[derive(Debug, Clone, Serialize)]
pub struct ClassAgreement {
    /// The target class.
    pub class: String,
    /// Pixels some source gives it.
    pub some: u64,
    /// Pixels every source gives it.
    pub all: u64,
    /// `all / some` (`null` when no source gave the class a pixel).
    pub agreement: Option<f64>,
    /// Under [`LOW_CLASS_AGREEMENT`], for a class some source gives at least
    /// [`MIN_CLASS_SHARE`] of the pixels.
    pub low: bool,
}

impl Agreement {
    /// The warning a run prints when the agreement is low, with the figures and what to do.
    pub fn warning(&self) -> Option<String> {
        if !self.low {
            return None;
        }
        let per_class: Vec<String> = self
            .classes
            .iter()
            .map(|c| match c.agreement {
                Some(a) if c.low => format!(
                    "{} {:.0}% (under {:.0}%)",
                    c.class,
                    a * 100.0,
                    LOW_CLASS_AGREEMENT * 100.0
                ),
                Some(a) => format!("{} {:.0}%", c.class, a * 100.0),
                None => format!("{} (no source gives it)", c.class),
            })
            .collect();
        Some(format!(
            "the sources agree on {:.1}% of the pixels ({:.0}-{:.0}% where they fit the camera; a warning under {:.0}%), by class: {}: they do not fit this camera, and labels fused from them are no training data. Check them on a few hand-labelled frames: `ghlog select` some, label them, `ghlog score` the sources (`--keep-sources`) on them, and train on hand labels where none fits (`ghlog train --labels`)",
            self.overall * 100.0,
            FIT_RANGE.0 * 100.0,
            FIT_RANGE.1 * 100.0,
            self.threshold * 100.0,
            per_class.join(", ")
        ))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_class_set_histogram_counts_as_pixel_by_pixel() {
        // Three sources' pseudo-random predictions: target classes, a class past them, and
        // IGNORE; the last source's shorter (its missing pixels are IGNORE).
        let mut x = 12345u32;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x
        };
        for n in [1usize, 3, 7, 12] {
            let preds: Vec<Vec<u8>> = (0..3)
                .map(|k| {
                    (0..5000 - k * 50)
                        .map(|_| match (next() % (n as u32 + 2)) as usize {
                            v if v < n => v as u8,
                            v if v == n => n as u8,
                            _ => IGNORE,
                        })
                        .collect()
                })
                .collect();
            let refs: Vec<&[u8]> = preds.iter().map(Vec::as_slice).collect();
            let (first, rest) = refs.split_first().unwrap();
            let mut by_sets = AgreementCounts {
                classes: vec![(0, 0); n],
                ..Default::default()
            };
            let mut by_pixel = by_sets.clone();
            by_sets.add_by_sets(first, rest, n);
            by_pixel.add_by_pixel(first, rest, n);
            assert_eq!(
                (by_sets.agreed, &by_sets.classes),
                (by_pixel.agreed, &by_pixel.classes),
                "{n} classes"
            );
            assert!(by_sets.agreed > 0 && by_sets.classes.iter().all(|c| c.0 > 0));
        }
    }

    #[test]
    fn pixels_are_agreed_where_every_source_gives_one_target_class() {
        let mut c = AgreementCounts::default();
        let a = [0, 1, 2, IGNORE];
        let b = [0, 2, 2, IGNORE];
        c.add(&[&a, &b], 3);
        // Pixel 0: both plant; 1: plant and ground differ; 2: both ground; 3: no class.
        assert_eq!((c.pixels, c.agreed), (4, 2));
        assert_eq!(c.classes, vec![(1, 1), (1, 0), (2, 1)]);
        let f = c
            .figures(&["p".into(), "o".into(), "g".into()], LOW_AGREEMENT)
            .unwrap();
        assert_eq!(f.overall, 0.5);
        assert_eq!(f.classes[2].agreement, Some(0.5));
        // `o`: one source gives it a quarter of the pixels, no two agree on it; half the pixels
        // agreed is no warning.
        assert!(!f.low && f.classes[1].low && !f.classes[0].low);
        // Every source agreeing on every class: no warning.
        let mut fit = AgreementCounts::default();
        fit.add(&[&a, &a], 3);
        let f = fit
            .figures(&["p".into(), "o".into(), "g".into()], LOW_AGREEMENT)
            .unwrap();
        assert!(!f.low && f.warning().is_none());
        // One source: nothing to agree with.
        let mut one = AgreementCounts::default();
        one.add(&[&a], 3);
        assert!(one.figures(&[], LOW_AGREEMENT).is_none());
        // Little agreement: a warning naming the figures.
        let mut low = AgreementCounts::default();
        low.add(&[&[0, 0, 1, 2], &[1, 2, 0, 2]], 3);
        let f = low
            .figures(&["p".into(), "o".into(), "g".into()], LOW_AGREEMENT)
            .unwrap();
        assert!(f.low);
        let w = f.warning().unwrap();
        assert!(w.contains("25.0%") && w.contains("g 50%"), "{w}");
        // Pixels 0-2 each given two classes, none agreed: plant is named as low.
        assert!(w.contains("p 0% (under 15%)"), "{w}");
        // `--min-agreement 0`: never low.
        let f = low
            .figures(&["p".into(), "o".into(), "g".into()], 0.0)
            .unwrap();
        assert!(!f.low && f.warning().is_none());
    }
}
