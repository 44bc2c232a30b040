//! Scores as a terminal table like the paper's Table 2, as CSV and as JSON. Pure formatting.

use crate::confusion::Metrics;
use crate::job::ScoreReport;

fn fmt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{:.1}", x * 100.0))
}

/// The best value of each column, to mark it.
fn best(values: &[Option<f64>]) -> Option<f64> {
    values
        .iter()
        .flatten()
        .copied()
        .fold(None, |acc: Option<f64>, v| {
            Some(acc.map_or(v, |a| a.max(v)))
        })
}

/// A table: rows are predictions, columns class IoUs (%), mIoU, pixel accuracy, coverage and
/// frames; the best value of each column is marked with `*`.
#[allow(
    clippy::indexing_slicing,
    reason = "every prediction has one IoU per class (`c < classes.len()`), and every column one value per prediction"
)]
pub fn table(report: &ScoreReport) -> String {
    let mut headers: Vec<String> = report.classes.clone();
    headers.extend(["mIoU", "pixel acc", "coverage", "labelled mIoU"].map(String::from));
    let columns: Vec<Vec<Option<f64>>> = {
        let mut cols = Vec::new();
        for c in 0..report.classes.len() {
            cols.push(
                report
                    .predictions
                    .iter()
                    .map(|p| p.metrics.iou[c])
                    .collect(),
            );
        }
        cols.push(report.predictions.iter().map(|p| p.metrics.miou).collect());
        cols.push(
            report
                .predictions
                .iter()
                .map(|p| p.metrics.pixel_accuracy)
                .collect(),
        );
        cols.push(
            report
                .predictions
                .iter()
                .map(|p| p.metrics.coverage)
                .collect(),
        );
        cols.push(
            report
                .predictions
                .iter()
                .map(|p| p.metrics.labelled_miou)
                .collect(),
        );
        cols
    };
    let marks: Vec<Option<f64>> = columns.iter().map(|c| best(c)).collect();
    let name_w = report
        .predictions
        .iter()
        .map(|p| p.name.len())
        .max()
        .unwrap_or(10)
        .max(10);
    let widths: Vec<usize> = headers.iter().map(|h| h.len().max(7)).collect();
    let mut out = format!("{:name_w$}", "prediction");
    for (h, w) in headers.iter().zip(&widths) {
        // One more column than the width: cells carry a trailing best-mark.
        out.push_str(&format!("  {h:>w$} ", w = w));
    }
    out.push_str("  frames\n");
    for (row, p) in report.predictions.iter().enumerate() {
        out.push_str(&format!("{:name_w$}", p.name));
        for ((col, w), mark) in columns.iter().zip(&widths).zip(&marks) {
            let v = col[row];
            let starred = report.predictions.len() > 1 && v.is_some() && v == *mark;
            let cell = format!("{:>w$}{}", fmt(v), if starred { "*" } else { " " }, w = w);
            out.push_str(&format!("  {cell}"));
        }
        out.push_str(&format!("  {:>6}\n", p.frames));
    }
    out.push_str(
        "IoU and accuracy in %; * best in column; - undefined (class absent from both sides)\n",
    );
    out
}

/// CSV: one row per prediction, fractions in [0, 1] at full precision.
pub fn csv(report: &ScoreReport) -> String {
    let mut out = String::from("prediction");
    for c in &report.classes {
        out.push_str(&format!(",iou_{c}"));
    }
    out.push_str(
        ",miou,pixel_accuracy,coverage,labelled_miou,frames,scored_pixels,labelled_pixels\n",
    );
    let f = |v: Option<f64>| v.map_or_else(String::new, |x| format!("{x}"));
    for p in &report.predictions {
        out.push_str(&p.name.replace(',', "_"));
        for v in &p.metrics.iou {
            out.push_str(&format!(",{}", f(*v)));
        }
        out.push_str(&format!(
            ",{},{},{},{},{},{},{}\n",
            f(p.metrics.miou),
            f(p.metrics.pixel_accuracy),
            f(p.metrics.coverage),
            f(p.metrics.labelled_miou),
            p.frames,
            p.metrics.scored_pixels,
            p.metrics.labelled_pixels
        ));
    }
    out
}

/// JSON: per prediction, per-class IoU keyed by class name (fractions, full precision), then
/// `miou`, coverage, counts and the confusion matrix (rows: true class; columns: predicted
/// class, then `unlabelled`).
#[allow(
    clippy::indexing_slicing,
    reason = "`v` is the JSON object made just above; `[]` on a `serde_json::Value` object inserts, it does not panic"
)]
pub fn json(report: &ScoreReport) -> serde_json::Value {
    let preds: Vec<serde_json::Value> = report
        .predictions
        .iter()
        .map(|p| {
            let mut cols = report.classes.clone();
            cols.push("unlabelled".into());
            let mut v = serde_json::json!({ "name": p.name });
            merge(&mut v, metrics_json(&p.metrics, &report.classes));
            merge(
                &mut v,
                serde_json::json!({
                    "counts": {
                        "frames": p.frames,
                        "scored_pixels": p.metrics.scored_pixels,
                        "labelled_pixels": p.metrics.labelled_pixels,
                        "unmatched_pred": p.unmatched_pred,
                        "unmatched_gt": p.unmatched_gt,
                        "resized": p.resized,
                    },
                    "confusion": { "rows": report.classes, "columns": cols, "matrix": p.matrix.rows() },
                }),
            );
            if !p.per_frame.is_empty() {
                // Each frame in the shape of the whole: the same keys, IoU keyed by class.
                let frames: Vec<serde_json::Value> = p
                    .per_frame
                    .iter()
                    .map(|f| {
                        let mut v = serde_json::json!({ "log_time_ns": f.log_time_ns });
                        merge(&mut v, metrics_json(&f.metrics, &report.classes));
                        merge(
                            &mut v,
                            serde_json::json!({ "counts": {
                                "scored_pixels": f.metrics.scored_pixels,
                                "labelled_pixels": f.metrics.labelled_pixels,
                            }}),
                        );
                        v
                    })
                    .collect();
                v["per_frame"] = serde_json::Value::Array(frames);
            }
            v
        })
        .collect();
    serde_json::json!({ "classes": report.classes, "predictions": preds, "unknown_gt_colors": report.unknown_gt_colors })
}

/// The figures of `m` as `--json` gives them, for a prediction and for each of its frames:
/// IoU, precision as fractions keyed by class name.
fn metrics_json(m: &Metrics, classes: &[String]) -> serde_json::Value {
    let by_class = |v: &[Option<f64>]| -> serde_json::Map<String, serde_json::Value> {
        classes
            .iter()
            .zip(v)
            .map(|(c, x)| (c.clone(), serde_json::json!(x)))
            .collect()
    };
    serde_json::json!({
        "iou": by_class(&m.iou),
        "miou": m.miou,
        "pixel_accuracy": m.pixel_accuracy,
        "coverage": m.coverage,
        "labelled": {
            "iou": by_class(&m.labelled_iou),
            "precision": by_class(&m.precision),
            "miou": m.labelled_miou,
            "accuracy": m.labelled_accuracy,
        },
    })
}

/// Adds the keys of the object `extra` to the object `v`.
fn merge(v: &mut serde_json::Value, extra: serde_json::Value) {
    if let (Some(v), serde_json::Value::Object(extra)) = (v.as_object_mut(), extra) {
        v.extend(extra);
    }
}
