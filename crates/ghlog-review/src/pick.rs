//! Choosing frames by score under the diversity rules: no two chosen frames of one topic of
//! one log closer than the minimum gap, and the frames spread over the logs (a first round
//! takes at most `ceil(count / logs)` from each log, a second fills what is left). Ties go to
//! the earlier log, topic and time, so the same inputs give the same choice.

/// A frame that can be chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Which log (index into the inputs).
    pub log: usize,
    /// Its camera topic.
    pub topic: String,
    /// Its log time.
    pub log_time_ns: u64,
    /// Its score (higher first).
    pub score: f64,
}

/// Indices into `candidates` of up to `count` chosen frames, best first.
#[allow(
    clippy::indexing_slicing,
    reason = "`order` and `chosen` hold only indices below `candidates.len()`"
)]
pub fn pick(candidates: &[Candidate], count: usize, min_gap_ns: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    order.sort_by(|&a, &b| {
        let (x, y) = (&candidates[a], &candidates[b]);
        y.score
            .total_cmp(&x.score)
            .then(x.log.cmp(&y.log))
            .then(x.topic.cmp(&y.topic))
            .then(x.log_time_ns.cmp(&y.log_time_ns))
    });
    let logs = {
        let mut l: Vec<usize> = candidates.iter().map(|c| c.log).collect();
        l.sort_unstable();
        l.dedup();
        l.len().max(1)
    };
    let cap = count.div_ceil(logs);
    let mut chosen: Vec<usize> = Vec::with_capacity(count);
    let mut per_log = std::collections::HashMap::<usize, usize>::new();
    let far_enough = |chosen: &[usize], c: &Candidate| {
        chosen.iter().all(|&k| {
            let o = &candidates[k];
            o.log != c.log
                || o.topic != c.topic
                || o.log_time_ns.abs_diff(c.log_time_ns) >= min_gap_ns
        })
    };
    for capped in [true, false] {
        for &i in &order {
            if chosen.len() == count {
                return chosen;
            }
            let c = &candidates[i];
            if chosen.contains(&i)
                || (capped && per_log.get(&c.log).copied().unwrap_or(0) >= cap)
                || !far_enough(&chosen, c)
            {
                continue;
            }
            *per_log.entry(c.log).or_default() += 1;
            chosen.push(i);
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(log: usize, t: u64, score: f64) -> Candidate {
        Candidate {
            log,
            topic: "/cam".into(),
            log_time_ns: t,
            score,
        }
    }

    #[test]
    fn best_first_with_gaps_and_spread_over_logs() {
        let s = 1_000_000_000;
        let cands = vec![
            c(0, 0, 0.9),
            c(0, s / 2, 0.95), // too close to the first: one of the two
            c(0, 3 * s, 0.8),
            c(0, 6 * s, 0.7),
            c(1, 0, 0.1),
            c(1, 5 * s, 0.05),
        ];
        // Two logs, four frames: at most two per log in the first round.
        assert_eq!(pick(&cands, 4, s), vec![1, 2, 4, 5]);
        // Six asked: three a log, and log 0 has three far enough apart.
        assert_eq!(pick(&cands, 6, s), vec![1, 2, 3, 4, 5]);
        // Log 1 has one frame: the second round fills from log 0, still with gaps.
        let few = vec![
            c(0, 0, 0.9),
            c(0, 3 * s, 0.8),
            c(0, 6 * s, 0.7),
            c(1, 0, 0.1),
        ];
        assert_eq!(pick(&few, 4, s), vec![0, 1, 3, 2]);
        // No gap: the two close frames both count.
        assert_eq!(pick(&cands, 2, 0), vec![1, 4]);
        // Ties: the earlier time first, whatever the input order.
        let tied = vec![c(0, 9, 0.5), c(0, 3, 0.5)];
        assert_eq!(pick(&tied, 1, 0), vec![1]);
    }
}
