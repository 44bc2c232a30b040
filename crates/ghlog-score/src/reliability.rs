//! A score run as the weights of weighted fusion (`ghlog score --reliability-out`): each
//! prediction's per-class precision and IoU, under its name, for `ghlog pseudolabel --fusion
//! weighted --reliability`.

use crate::job::ScoreReport;

/// The reliability of every prediction of a report.
pub fn of_report(report: &ScoreReport) -> ghlog_fuse::Reliability {
    ghlog_fuse::Reliability {
        classes: report.classes.clone(),
        frames: report
            .predictions
            .iter()
            .map(|p| p.frames)
            .min()
            .unwrap_or(0),
        sources: report
            .predictions
            .iter()
            .map(|p| {
                (
                    p.name.clone(),
                    ghlog_fuse::SourceReliability {
                        precision: p.metrics.precision.clone(),
                        iou: p.metrics.iou.clone(),
                    },
                )
            })
            .collect(),
    }
}
