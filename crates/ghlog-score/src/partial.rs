//! Score partials: the confusion matrices of a run, written by one shard
//! (`ghlog score --partial`) and summed by `ghlog score merge` into the report a single run over
//! all the shards' frames gives. Summing is associative and commutative, and a merge can itself
//! be written as a partial.

use serde::{Deserialize, Serialize};

use crate::confusion::ConfusionMatrix;
use crate::job::{PredictionScore, ScoreReport};

/// The partial format's version.
pub const VERSION: u32 = 1;

/// One prediction's counts.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PartialPrediction {
    /// The prediction's name.
    pub name: String,
    /// Frames scored.
    pub frames: u64,
    /// Rows: true class; columns: predicted class, then unlabelled.
    pub matrix: Vec<Vec<u64>>,
    /// The scored frames: log times by the prediction's source (`PATH` or `LOG.mcap:TOPIC`, as
    /// given), so a merge can tell a frame counted twice. Absent in partials of older ghlogs.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub scored: std::collections::BTreeMap<String, Vec<u64>>,
}

/// A partial.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Partial {
    /// Format version.
    pub version: u32,
    /// Target classes.
    pub classes: Vec<String>,
    /// Ignore id.
    pub ignore: u8,
    /// Ground-truth pixels whose colour was not in the colour table.
    pub unknown_gt_colors: u64,
    /// Per prediction.
    pub predictions: Vec<PartialPrediction>,
}

/// Why partials cannot be merged.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// No partial.
    #[error("nothing to merge")]
    Empty,
    /// Another format version.
    #[error("partial {index}: format version {version}, this ghlog reads {VERSION}")]
    Version {
        /// Which (0-based, in the order given).
        index: usize,
        /// Its version.
        version: u32,
    },
    /// Class sets or ignore ids differ.
    #[error("partial {index} scores classes {found:?} (ignore {found_ignore}), the first {expected:?} (ignore {expected_ignore})")]
    Classes {
        /// Which.
        index: usize,
        /// The first partial's.
        expected: Vec<String>,
        /// Its ignore id.
        expected_ignore: u8,
        /// This one's.
        found: Vec<String>,
        /// Its ignore id.
        found_ignore: u8,
    },
    /// A matrix of the wrong shape.
    #[error("partial {index}: the matrix of `{name}` is not {n} rows of {} counts", n + 1)]
    Matrix {
        /// Which.
        index: usize,
        /// The prediction.
        name: String,
        /// Classes.
        n: usize,
    },
}

/// The partial of a report.
pub fn of_report(report: &ScoreReport, ignore: u8) -> Partial {
    Partial {
        version: VERSION,
        classes: report.classes.clone(),
        ignore,
        unknown_gt_colors: report.unknown_gt_colors,
        predictions: report
            .predictions
            .iter()
            .map(|p| PartialPrediction {
                name: p.name.clone(),
                frames: p.frames,
                matrix: p.matrix.rows(),
                scored: p.scored.iter().cloned().collect(),
            })
            .collect(),
    }
}

/// A frame that two partials both scored for one prediction: summed twice by a merge.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Overlap {
    /// The prediction.
    pub name: String,
    /// Its source.
    pub source: String,
    /// The frame.
    pub log_time_ns: u64,
    /// The partials (0-based, in the order given) that hold it.
    pub partials: (usize, usize),
}

/// The frames that more than one of `parts` scored (same prediction, source and log time), in
/// order; a merge counts each of them twice. Partials without frame lists are not checked.
pub fn overlaps(parts: &[Partial]) -> Vec<Overlap> {
    let mut first: std::collections::BTreeMap<(&str, &str, u64), usize> = Default::default();
    let mut out = Vec::new();
    for (index, p) in parts.iter().enumerate() {
        for pred in &p.predictions {
            for (source, times) in &pred.scored {
                for &t in times {
                    match first.entry((pred.name.as_str(), source.as_str(), t)) {
                        std::collections::btree_map::Entry::Vacant(v) => {
                            v.insert(index);
                        }
                        std::collections::btree_map::Entry::Occupied(o) => out.push(Overlap {
                            name: pred.name.clone(),
                            source: source.clone(),
                            log_time_ns: t,
                            partials: (*o.get(), index),
                        }),
                    }
                }
            }
        }
    }
    out
}

/// Sums partials, prediction by prediction (by name; the merged report lists them by name).
pub fn merge(parts: &[Partial]) -> Result<Partial, MergeError> {
    let first = parts.first().ok_or(MergeError::Empty)?;
    let n = first.classes.len();
    type Sum = (
        u64,
        ConfusionMatrix,
        std::collections::BTreeMap<String, Vec<u64>>,
    );
    let mut by_name: std::collections::BTreeMap<String, Sum> = std::collections::BTreeMap::new();
    let mut unknown = 0;
    for (index, p) in parts.iter().enumerate() {
        if p.version != VERSION {
            return Err(MergeError::Version {
                index,
                version: p.version,
            });
        }
        if p.classes != first.classes || p.ignore != first.ignore {
            return Err(MergeError::Classes {
                index,
                expected: first.classes.clone(),
                expected_ignore: first.ignore,
                found: p.classes.clone(),
                found_ignore: p.ignore,
            });
        }
        unknown += p.unknown_gt_colors;
        for pred in &p.predictions {
            let m = ConfusionMatrix::from_rows(n, p.ignore, &pred.matrix).ok_or_else(|| {
                MergeError::Matrix {
                    index,
                    name: pred.name.clone(),
                    n,
                }
            })?;
            let e = by_name
                .entry(pred.name.clone())
                .or_insert_with(|| (0, ConfusionMatrix::new(n, p.ignore), Default::default()));
            e.0 += pred.frames;
            e.1.merge(&m);
            for (source, times) in &pred.scored {
                e.2.entry(source.clone()).or_default().extend(times);
            }
        }
    }
    Ok(Partial {
        version: VERSION,
        classes: first.classes.clone(),
        ignore: first.ignore,
        unknown_gt_colors: unknown,
        predictions: by_name
            .into_iter()
            .map(|(name, (frames, m, scored))| PartialPrediction {
                name,
                frames,
                matrix: m.rows(),
                scored,
            })
            .collect(),
    })
}

/// The report of a (merged) partial: the same figures as a single run over its frames
/// (frame-level lists such as unmatched log times are not kept in partials).
pub fn report(p: &Partial) -> ScoreReport {
    let n = p.classes.len();
    ScoreReport {
        classes: p.classes.clone(),
        predictions: p
            .predictions
            .iter()
            .map(|pred| {
                let matrix = ConfusionMatrix::from_rows(n, p.ignore, &pred.matrix)
                    .unwrap_or_else(|| ConfusionMatrix::new(n, p.ignore));
                PredictionScore {
                    name: pred.name.clone(),
                    metrics: matrix.metrics(),
                    matrix,
                    frames: pred.frames,
                    unmatched_pred: Vec::new(),
                    unmatched_gt: Vec::new(),
                    resized: Vec::new(),
                    per_frame: Vec::new(),
                    scored: None,
                }
            })
            .collect(),
        unknown_gt_colors: p.unknown_gt_colors,
        ignored_files: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn part(name: &str, rows: Vec<Vec<u64>>, frames: u64) -> Partial {
        Partial {
            version: VERSION,
            classes: vec!["a".into(), "b".into()],
            ignore: 255,
            unknown_gt_colors: 0,
            predictions: vec![PartialPrediction {
                name: name.into(),
                frames,
                matrix: rows,
                scored: Default::default(),
            }],
        }
    }

    #[test]
    fn a_frame_in_two_partials_is_an_overlap_and_merged_frame_lists_add_up() {
        let with = |times: &[u64], source: &str| {
            let mut p = part(
                "fused",
                vec![vec![1, 0, 0], vec![0, 1, 0]],
                times.len() as u64,
            );
            p.predictions[0]
                .scored
                .insert(source.into(), times.to_vec());
            p
        };
        let (a, b) = (with(&[1, 2], "x.mcap:/t"), with(&[3], "x.mcap:/t"));
        assert!(overlaps(&[a.clone(), b.clone()]).is_empty());
        // Another log's frame at the same log time is another frame.
        assert!(overlaps(&[a.clone(), with(&[2], "y.mcap:/t")]).is_empty());
        let again = overlaps(&[a.clone(), b.clone(), with(&[2, 3], "x.mcap:/t")]);
        assert_eq!(
            again,
            vec![
                Overlap {
                    name: "fused".into(),
                    source: "x.mcap:/t".into(),
                    log_time_ns: 2,
                    partials: (0, 2)
                },
                Overlap {
                    name: "fused".into(),
                    source: "x.mcap:/t".into(),
                    log_time_ns: 3,
                    partials: (1, 2)
                }
            ]
        );
        // A merge keeps the frame lists, so merging merges is checked too.
        let m = merge(&[a, b]).expect("merges");
        assert_eq!(m.predictions[0].scored["x.mcap:/t"], vec![1, 2, 3]);
        assert_eq!(overlaps(&[m.clone(), with(&[1], "x.mcap:/t")]).len(), 1);
    }

    #[test]
    fn merging_sums_and_is_associative_and_commutative() {
        let a = part("x", vec![vec![1, 2, 3], vec![4, 5, 6]], 1);
        let b = part("x", vec![vec![10, 0, 0], vec![0, 10, 1]], 2);
        let c = part("y", vec![vec![7, 0, 0], vec![0, 7, 0]], 3);
        let abc = merge(&[a.clone(), b.clone(), c.clone()]).unwrap_or_else(|e| panic!("{e}"));
        let cba = merge(&[c.clone(), b.clone(), a.clone()]).unwrap_or_else(|e| panic!("{e}"));
        let nested = merge(&[
            merge(&[a.clone(), b.clone()]).unwrap_or_else(|e| panic!("{e}")),
            c,
        ])
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(abc, cba);
        assert_eq!(abc, nested);
        assert_eq!(
            abc.predictions[0].matrix,
            vec![vec![11, 2, 3], vec![4, 15, 7]]
        );
        assert_eq!(abc.predictions[0].frames, 3);
        let r = report(&abc);
        // IoU of a: TP 11 / (11 + FN 5 + FP 4).
        assert_eq!(r.predictions[0].metrics.iou[0], Some(11.0 / 20.0));
        // Another class set is refused.
        let mut other = a;
        other.classes.push("c".into());
        assert!(matches!(
            merge(&[abc, other]),
            Err(MergeError::Classes { index: 1, .. })
        ));
        assert!(matches!(merge(&[]), Err(MergeError::Empty)));
    }
}
