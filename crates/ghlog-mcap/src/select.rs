//! Which frames a command takes from long logs: a time range, a rate cap and every N-th frame,
//! per camera topic. One type for `extract`, `pseudolabel` and `segment`, so the same options
//! select the same frames everywhere: a frame is in the range `[start, end]` (inclusive), then
//! kept when at least `1 / hz` (less 5%, for jittery stamps) after the last kept frame of its
//! topic, then kept when it is the N-th of those (counting from the first, per topic).

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use crate::time::TimeBound;

/// The options as given (time bounds unresolved).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FrameSelection {
    /// First log time to take.
    pub start: Option<TimeBound>,
    /// Last log time to take (inclusive).
    pub end: Option<TimeBound>,
    /// Every N-th frame of each topic (after `hz`); 0 and 1 take every frame.
    pub every: u32,
    /// At most this many frames per second of each topic.
    pub hz: Option<f64>,
}

/// A selection with its time bounds resolved against the logs: what ran, as reports and
/// metadata record it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ResolvedSelection {
    /// First log time taken, ns.
    pub start_ns: Option<u64>,
    /// Last log time taken, ns (inclusive).
    pub end_ns: Option<u64>,
    /// Every N-th frame (1: all).
    pub every: u32,
    /// Rate cap per topic.
    pub hz: Option<f64>,
}

impl ResolvedSelection {
    /// Whether it takes every frame.
    pub fn is_all(&self) -> bool {
        self.start_ns.is_none() && self.end_ns.is_none() && self.every <= 1 && self.hz.is_none()
    }
}

impl FrameSelection {
    /// Whether it takes every frame.
    pub fn is_all(&self) -> bool {
        self.start.is_none() && self.end.is_none() && self.every <= 1 && self.hz.is_none()
    }

    /// The bounds as log times for logs starting at `start` (`end` is asked for only by a
    /// bound counted back from the logs' end).
    pub fn resolve<E>(
        &self,
        start: u64,
        end: impl Fn() -> Result<u64, E>,
    ) -> Result<ResolvedSelection, E> {
        Ok(ResolvedSelection {
            start_ns: self.start.map(|b| b.resolve(start, &end)).transpose()?,
            end_ns: self.end.map(|b| b.resolve(start, &end)).transpose()?,
            every: self.every.max(1),
            hz: self.hz,
        })
    }
}

#[derive(Debug, Default)]
struct TopicState {
    /// Frames in range that passed the rate cap.
    seen: u64,
    last_kept: Option<u64>,
}

/// Decides frame by frame, in log order.
#[derive(Debug)]
pub struct Selector {
    sel: ResolvedSelection,
    topics: HashMap<String, TopicState>,
}

/// Why a frame was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Taken.
    Keep,
    /// Outside the time range.
    OutOfRange,
    /// Dropped by the rate cap or every-N-th.
    Subsampled,
}

impl Selector {
    /// A selector for a resolved selection.
    pub fn new(sel: ResolvedSelection) -> Self {
        Self {
            sel,
            topics: HashMap::new(),
        }
    }

    /// The selection it applies.
    pub fn selection(&self) -> &ResolvedSelection {
        &self.sel
    }

    /// Whether `log_time` is in the time range.
    pub fn in_range(&self, log_time: u64) -> bool {
        self.sel.start_ns.is_none_or(|s| log_time >= s)
            && self.sel.end_ns.is_none_or(|e| log_time <= e)
    }

    /// The verdict on the next frame of `topic` (frames must come in log order per topic).
    pub fn judge(&mut self, topic: &str, log_time: u64) -> Verdict {
        if !self.in_range(log_time) {
            return Verdict::OutOfRange;
        }
        let state = self.topics.entry(topic.to_string()).or_default();
        if let (Some(hz), Some(last)) = (self.sel.hz, state.last_kept) {
            let period = 1e9 / hz;
            if (log_time.saturating_sub(last) as f64) < period * 0.95 {
                return Verdict::Subsampled;
            }
        }
        let index = state.seen;
        state.seen += 1;
        if !index.is_multiple_of(u64::from(self.sel.every.max(1))) {
            return Verdict::Subsampled;
        }
        state.last_kept = Some(log_time);
        Verdict::Keep
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kept(sel: ResolvedSelection, times: &[u64]) -> Vec<u64> {
        let mut s = Selector::new(sel);
        times
            .iter()
            .copied()
            .filter(|&t| s.judge("/cam", t) == Verdict::Keep)
            .collect()
    }

    #[test]
    fn range_then_rate_then_every() {
        // 10 Hz for 3 s.
        let times: Vec<u64> = (0..30).map(|i| i * 100_000_000).collect();
        let all = ResolvedSelection {
            every: 1,
            ..Default::default()
        };
        assert_eq!(kept(all, &times).len(), 30);
        let range = ResolvedSelection {
            start_ns: Some(1_000_000_000),
            end_ns: Some(1_500_000_000),
            ..all
        };
        assert_eq!(
            kept(range, &times),
            (10..=15).map(|i| i * 100_000_000).collect::<Vec<_>>()
        );
        let every = ResolvedSelection { every: 7, ..all };
        assert_eq!(
            kept(every, &times),
            [0, 7, 14, 21, 28].map(|i| i * 100_000_000)
        );
        let hz = ResolvedSelection {
            hz: Some(2.5),
            ..all
        };
        assert_eq!(
            kept(hz, &times),
            [0, 4, 8, 12, 16, 20, 24, 28].map(|i| i * 100_000_000)
        );
        // Every counts the frames the rate cap passed (measured from the last frame kept),
        // from the range's first.
        let both = ResolvedSelection {
            start_ns: Some(500_000_000),
            hz: Some(5.0),
            every: 2,
            ..all
        };
        assert_eq!(
            kept(both, &times),
            [5, 8, 11, 14, 17, 20, 23, 26, 29].map(|i| i * 100_000_000)
        );
    }

    #[test]
    fn topics_are_counted_apart() {
        let mut s = Selector::new(ResolvedSelection {
            every: 2,
            ..Default::default()
        });
        let v: Vec<Verdict> = [("/a", 0), ("/b", 0), ("/a", 1), ("/b", 1), ("/a", 2)]
            .iter()
            .map(|(t, n)| s.judge(t, *n))
            .collect();
        use Verdict::*;
        assert_eq!(v, [Keep, Keep, Subsampled, Subsampled, Keep]);
    }
}
