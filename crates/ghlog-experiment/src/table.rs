//! A study's table, laid out like the paper's: a row per cell, the yes/no columns of the
//! study, per-class IoU and mIoU (best **bold**, second <u>underlined</u>), and the quality
//! of the cell's pseudo-labels themselves (their IoU over the pixels they label, and their
//! coverage). As Markdown (`table.md`), CSV (`table.csv`) and a bar chart (`chart.png`).

use ghlog_score::confusion::ConfusionMatrix;
use ghlog_score::job::{PredictionScore, ScoreReport};
use image::RgbImage;

use crate::results::{CellResult, Results};
use crate::spec::{argv, CellKind};

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{:.2}", x * 100.0))
}

/// Rank of each row's value in its column (0 best, 1 second), ties sharing a rank; rows
/// without a value have none.
fn ranks(values: &[Option<f64>]) -> Vec<Option<usize>> {
    // Compared at the printed precision, so rows that read the same rank the same.
    let key = |v: f64| (v * 10000.0).round() as i64;
    let mut distinct: Vec<i64> = values.iter().flatten().map(|&v| key(v)).collect();
    distinct.sort_unstable_by(|a, b| b.cmp(a));
    distinct.dedup();
    values
        .iter()
        .map(|v| v.and_then(|v| distinct.iter().position(|&d| d == key(v))))
        .collect()
}

fn marked(text: String, rank: Option<usize>) -> String {
    match rank {
        Some(0) => format!("**{text}**"),
        Some(1) => format!("<u>{text}</u>"),
        _ => text,
    }
}

/// The score columns of a cell: per-class IoU, then mIoU.
fn score_values(c: &CellResult) -> Vec<Option<f64>> {
    let mut v = c.score.iou.clone();
    v.push(c.score.miou);
    v
}

/// The table's header cells.
fn header(r: &Results) -> Vec<String> {
    let mut h = vec!["Cell".to_string()];
    h.extend(r.columns.iter().cloned());
    h.extend(r.classes.iter().cloned());
    h.push("mIoU".into());
    h.push("PL IoU (labelled)".into());
    h.push("PL coverage".into());
    h
}

/// `table.md`.
pub fn markdown(r: &Results) -> String {
    let mut out = String::new();
    let paper = r
        .paper
        .as_deref()
        .map(|p| format!(" (paper {p})"))
        .unwrap_or_default();
    out.push_str(&format!("# Study `{}`{paper}\n\n{}\n\n", r.study, r.title));
    let head = header(r);
    out.push_str(&format!("| {} |\n", head.join(" | ")));
    let align: Vec<&str> = head
        .iter()
        .enumerate()
        .map(|(i, _)| {
            if i == 0 {
                ":--"
            } else if i <= r.columns.len() {
                ":-:"
            } else {
                "--:"
            }
        })
        .collect();
    out.push_str(&format!("|{}|\n", align.join("|")));
    let n = r.classes.len() + 1;
    let columns: Vec<Vec<Option<usize>>> = (0..n)
        .map(|k| {
            let col: Vec<Option<f64>> = r
                .cells
                .iter()
                .map(|c| score_values(c).get(k).copied().flatten())
                .collect();
            ranks(&col)
        })
        .collect();
    for (i, c) in r.cells.iter().enumerate() {
        let mut row = vec![c.name.clone()];
        row.extend(
            c.marks
                .iter()
                .map(|&m| if m { "✓".to_string() } else { String::new() }),
        );
        for (k, v) in score_values(c).into_iter().enumerate() {
            let rank = columns.get(k).and_then(|col| col.get(i)).copied().flatten();
            row.push(marked(pct(v), rank));
        }
        match &c.pseudo_labels {
            Some(pl) => {
                row.push(pct(pl.labelled_miou));
                row.push(pct(pl.coverage));
            }
            None => row.extend(["-".to_string(), "-".to_string()]),
        }
        out.push_str(&format!("| {} |\n", row.join(" | ")));
    }
    out.push('\n');
    out.push_str(&notes(r));
    out
}

/// The lines under the table: what ran, on what.
fn notes(r: &Results) -> String {
    let mut out = String::new();
    let frames = r.cells.first().map_or(0, |c| c.score.frames);
    out.push_str(&format!(
        "IoU in % on {frames} hand-labelled test frames of {} test log(s), trained on {} log(s); PL: the cell's pseudo-labels on the same frames (IoU over the pixels they label, and the share they label); no-adapt rows are the source model's own predictions.\n\n",
        r.inputs.test.len(),
        r.inputs.train.len()
    ));
    match &r.quick {
        Some(q) => {
            let mut extra = shared_train_options(r);
            extra.retain(|k, v| q.get(k) != Some(v));
            let and = if extra.is_empty() {
                String::new()
            } else {
                format!(" and `{}`", argv(&extra).join(" "))
            };
            out.push_str(&format!(
                "`--quick`: every cell trained with `{}`{and} (a short run, not the paper's schedule).\n\n",
                argv(q).join(" ")
            ));
        }
        None => {
            let shared = shared_train_options(r);
            if shared.is_empty() {
                out.push_str("Trained with `ghlog train`'s defaults, its recipe schedule (`--schedule recipe`; unless a cell sets its own).\n\n");
            } else {
                out.push_str(&format!(
                    "Trained with `ghlog train`'s defaults and `{}` in every trained cell (a cell's own settings in results.json).\n\n",
                    argv(&shared).join(" ")
                ));
            }
        }
    }
    match &r.inputs.init {
        Some(f) => out.push_str(&format!(
            "The trained cells start from the pretrained weights `{}` (SHA-256 {}), the classifiers fresh (`--init`).\n\n",
            f.path,
            &f.sha256[..f.sha256.len().min(16)]
        )),
        None => out.push_str(&init_note(r)),
    }
    if let Some(f) = &r.inputs.train_gt {
        out.push_str(&format!(
            "`{}`: the target trained on the training logs' hand labels `{}` in place of pseudo-labels, the same schedule: the supervised upper bound.\n\n",
            crate::spec::SUPERVISED_ROW,
            f.path
        ));
    }
    if r.allow_overlap {
        out.push_str(&format!(
            "**`--allow-overlap`: {} test frame(s) were also training frames; these figures are not held-out.**\n\n",
            r.overlap_frames
        ));
    } else {
        out.push_str("Held out: no test frame is a training frame.\n\n");
    }
    if let Some([i, n]) = r.shard {
        out.push_str(&format!(
            "Shard {i} of {n}: this table holds this shard's cells only; `ghlog experiment merge` assembles the study.\n\n"
        ));
    }
    out.push_str(&format!("Wall time {:.0} s.\n\n", r.wall_s));
    out.push_str(&timings(r));
    out
}

/// Where the trained cells start from when the study has no `--init`: their own `init`
/// option (`--train-opt init=W`, the spec's or a cell's), or random weights.
fn init_note(r: &Results) -> String {
    let trained: Vec<&CellResult> = r
        .cells
        .iter()
        .filter(|c| c.kind != CellKind::NoAdapt)
        .collect();
    let init = |c: &CellResult| {
        c.train
            .get("init")
            .and_then(|v| v.as_str())
            .map(str::to_string)
    };
    let from: Vec<(String, String)> = trained
        .iter()
        .filter_map(|c| init(c).map(|w| (c.name.clone(), w)))
        .collect();
    let all_same = from.len() == trained.len()
        && from
            .windows(2)
            .all(|w| w.first().map(|a| &a.1) == w.get(1).map(|b| &b.1));
    match from.first() {
        Some((_, w)) if all_same => format!(
            "The trained cells start from the pretrained weights `{w}`, the classifiers fresh (their `init` option).\n\n"
        ),
        Some(_) => format!(
            "Cells with their own `init` start from those weights ({}); the others from random weights.\n\n",
            from.iter()
                .map(|(c, w)| format!("{c}: `{w}`"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None => "The trained cells start from random weights (no `--init`; the paper starts from a pretrained model).\n\n".into(),
    }
}

/// The training options every trained cell has (`--train-opt`, `--init`, the spec's).
fn shared_train_options(r: &Results) -> crate::spec::Options {
    let mut trained = r.cells.iter().filter(|c| c.kind != CellKind::NoAdapt);
    let Some(first) = trained.next() else {
        return crate::spec::Options::new();
    };
    let mut shared = first.train.clone();
    for c in trained {
        shared.retain(|k, v| c.train.get(k) == Some(v));
    }
    shared
}

/// Seconds by stage, a row per cell, under the shared inference pass.
fn timings(r: &Results) -> String {
    let secs = |v: f64| {
        if v > 0.0 {
            format!("{v:.1}")
        } else {
            "-".to_string()
        }
    };
    let mut out = format!(
        "Seconds by stage. The sources' inference pass over every training and test log: {:.1} s, shared by all cells.\n\n",
        r.sources_pass_s
    );
    out.push_str("| Cell | pseudo-labels | training | segmentation | scoring | total |\n");
    out.push_str("|:--|--:|--:|--:|--:|--:|\n");
    for c in &r.cells {
        let t = &c.timings;
        let total = t.labels_s + t.train_s + t.segment_s + t.score_s;
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            c.name,
            secs(t.labels_s),
            secs(t.train_s),
            secs(t.segment_s),
            secs(t.score_s),
            secs(total)
        ));
    }
    out.push_str(
        "\nPseudo-labels: fused from the kept predictions, or a pseudolabel run (results.json, `labels_from`); `-`: none, or made by an earlier cell.\n",
    );
    out
}

/// `table.csv`: one row per cell, IoUs as fractions.
pub fn csv(r: &Results) -> String {
    let quote = |s: &str| {
        if s.contains([',', '"', '\n']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_string()
        }
    };
    let num = |v: Option<f64>| v.map_or_else(String::new, |x| format!("{x:.6}"));
    let mut head = vec!["cell".to_string(), "kind".to_string()];
    head.extend(r.columns.iter().cloned());
    head.extend(r.classes.iter().map(|c| format!("iou_{c}")));
    head.extend(
        [
            "miou",
            "coverage",
            "frames",
            "pl_labelled_miou",
            "pl_coverage",
            "key",
        ]
        .map(String::from),
    );
    let mut out = head.iter().map(|h| quote(h)).collect::<Vec<_>>().join(",") + "\n";
    for c in &r.cells {
        let mut row = vec![
            quote(&c.name),
            match c.kind {
                CellKind::NoAdapt => "no_adapt".into(),
                CellKind::Trained => "trained".into(),
                CellKind::Supervised => "supervised".into(),
            },
        ];
        row.extend(c.marks.iter().map(|m| m.to_string()));
        row.extend(c.score.iou.iter().map(|v| num(*v)));
        row.push(num(c.score.miou));
        row.push(num(c.score.coverage));
        row.push(c.score.frames.to_string());
        row.push(num(c.pseudo_labels.as_ref().and_then(|p| p.labelled_miou)));
        row.push(num(c.pseudo_labels.as_ref().and_then(|p| p.coverage)));
        row.push(c.key.clone());
        out.push_str(&(row.join(",") + "\n"));
    }
    out
}

/// `chart.png`: per-class IoU and mIoU, a bar per cell.
pub fn chart(r: &Results) -> RgbImage {
    let n = r.classes.len();
    let predictions = r
        .cells
        .iter()
        .map(|c| {
            let matrix = ConfusionMatrix::from_rows(n, 255, &c.score.confusion)
                .unwrap_or_else(|| ConfusionMatrix::new(n, 255));
            PredictionScore {
                name: c.name.clone(),
                metrics: matrix.metrics(),
                matrix,
                frames: c.score.frames,
                unmatched_pred: Vec::new(),
                unmatched_gt: Vec::new(),
                resized: Vec::new(),
                per_frame: Vec::new(),
                scored: None,
            }
        })
        .collect();
    ghlog_score::plot::bar_chart(&ScoreReport {
        classes: r.classes.clone(),
        predictions,
        unknown_gt_colors: 0,
        ignored_files: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_give_best_and_second_with_ties_and_gaps() {
        let r = ranks(&[Some(0.5), Some(0.7), None, Some(0.7), Some(0.6)]);
        assert_eq!(r, vec![Some(2), Some(0), None, Some(0), Some(1)]);
        assert_eq!(marked("1".into(), Some(0)), "**1**");
        assert_eq!(marked("1".into(), Some(1)), "<u>1</u>");
        assert_eq!(marked("1".into(), Some(2)), "1");
    }
}
