//! `--plot FILE.png`: the confusion matrix of every prediction (rows: true class; columns:
//! predicted class and "unlabelled"; each row normalised, the share printed in the cell) and a
//! bar chart of per-class IoU and mIoU, one bar per prediction. Drawn with the `image` crate and
//! the 8x8 bitmap glyphs of `font8x8` (no system fonts needed).

use font8x8::UnicodeFonts as _;
use image::{Rgb, RgbImage};

use crate::job::ScoreReport;

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const GRID: Rgb<u8> = Rgb([210, 210, 210]);
/// Bar colours, one per prediction in order (repeating).
pub const BAR_COLOURS: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
];
const CELL: u32 = 44;
const MARGIN: u32 = 16;
const LABEL_W: u32 = 8 * 14;
/// Height of the bar chart's value axis (100% IoU), in pixels.
pub const CHART_H: u32 = 200;
/// Width of one bar.
pub const BAR_W: u32 = 14;
const GROUP_GAP: u32 = 18;

fn text(img: &mut RgbImage, x: u32, y: u32, s: &str, colour: Rgb<u8>) {
    for (i, ch) in s.chars().enumerate() {
        let glyph = font8x8::BASIC_FONTS
            .get(ch)
            .or_else(|| font8x8::BASIC_FONTS.get('?'))
            .unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    let (px, py) = (x + i as u32 * 8 + col, y + row as u32);
                    if px < img.width() && py < img.height() {
                        img.put_pixel(px, py, colour);
                    }
                }
            }
        }
    }
}

fn rect(img: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, colour: Rgb<u8>) {
    for py in y..(y + h).min(img.height()) {
        for px in x..(x + w).min(img.width()) {
            img.put_pixel(px, py, colour);
        }
    }
}

fn short(name: &str, n: usize) -> String {
    name.chars().take(n).collect()
}

/// Where the bar chart is: left x of the first group, and the y of its baseline (0% IoU).
pub fn bar_origin(report: &ScoreReport) -> (u32, u32) {
    origin_below(matrices_height(report))
}

/// The bar chart's origin when it starts at `top`.
fn origin_below(top: u32) -> (u32, u32) {
    (MARGIN + 40, top + MARGIN * 3 + 16 + CHART_H)
}

/// Left x of the bar of prediction `p` in group `g` (class `g`, or mIoU after the classes).
pub fn bar_x(report: &ScoreReport, g: usize, p: usize) -> u32 {
    bar_x_from(bar_origin(report).0, report, g, p)
}

fn bar_x_from(x0: u32, report: &ScoreReport, g: usize, p: usize) -> u32 {
    let group_w = BAR_W * report.predictions.len() as u32 + GROUP_GAP;
    x0 + g as u32 * group_w + p as u32 * BAR_W
}

/// The bar chart alone (per-class IoU and mIoU, one bar per prediction, with its legend):
/// `ghlog experiment`'s figure, one prediction per cell.
pub fn bar_chart(report: &ScoreReport) -> RgbImage {
    let n = report.classes.len() as u32;
    let preds = report.predictions.len() as u32;
    let chart_w = 40 + (n + 1) * (BAR_W * preds + GROUP_GAP) + MARGIN;
    let legend_h = 12 * (n + 2) + 12 * preds;
    let longest = report
        .predictions
        .iter()
        .map(|p| p.name.chars().count() as u32)
        .max()
        .unwrap_or(0);
    let width = (MARGIN + chart_w).max(MARGIN * 2 + 12 + 8 * longest.max(30));
    let origin = origin_below(0);
    let height = origin.1 + 24 + legend_h + MARGIN;
    let mut img = RgbImage::from_pixel(width, height, WHITE);
    draw_bars(&mut img, report, origin, chart_w);
    img
}

fn matrices_height(report: &ScoreReport) -> u32 {
    MARGIN + 16 + CELL * report.classes.len() as u32 + 12
}

/// Draws the figure.
pub fn plot(report: &ScoreReport) -> RgbImage {
    let n = report.classes.len() as u32;
    let preds = report.predictions.len() as u32;
    let panel_w = LABEL_W + CELL * (n + 1) + MARGIN;
    let groups = n + 1;
    let chart_w = 40 + groups * (BAR_W * preds + GROUP_GAP) + MARGIN;
    let legend_h = 12 * (n + 2) + 12 * preds;
    let width = (MARGIN + panel_w * preds).max(MARGIN + chart_w + 8 * 30);
    let height = bar_origin(report).1 + 24 + legend_h + MARGIN;
    let mut img = RgbImage::from_pixel(width, height, WHITE);

    for (k, pred) in report.predictions.iter().enumerate() {
        let x0 = MARGIN + k as u32 * panel_w;
        let y0 = MARGIN;
        text(
            &mut img,
            x0,
            y0,
            &format!("{} (rows: truth)", short(&pred.name, 20)),
            BLACK,
        );
        let mx = x0 + LABEL_W;
        let my = y0 + 16;
        for t in 0..n as usize {
            text(
                &mut img,
                x0,
                my + t as u32 * CELL + CELL / 2 - 4,
                &short(&report.classes[t], 13),
                BLACK,
            );
            let row: u64 = (0..=n as usize).map(|p| pred.matrix.get(t, p)).sum();
            for p in 0..=n as usize {
                let share = if row == 0 {
                    0.0
                } else {
                    pred.matrix.get(t, p) as f64 / row as f64
                };
                let v = (255.0 * (1.0 - share)) as u8;
                let colour = Rgb([v, v, 255]);
                let (cx, cy) = (mx + p as u32 * CELL, my + t as u32 * CELL);
                rect(&mut img, cx, cy, CELL - 1, CELL - 1, colour);
                let label = if row == 0 {
                    "-".to_string()
                } else {
                    format!("{:.0}", share * 100.0)
                };
                let ink = if share > 0.5 { WHITE } else { BLACK };
                text(
                    &mut img,
                    cx + (CELL - 8 * label.len() as u32) / 2,
                    cy + CELL / 2 - 4,
                    &label,
                    ink,
                );
            }
        }
        for p in 0..=n as usize {
            let head = if p == n as usize {
                "U".to_string()
            } else {
                p.to_string()
            };
            text(
                &mut img,
                mx + p as u32 * CELL + CELL / 2 - 4,
                my + n * CELL + 2,
                &head,
                BLACK,
            );
        }
    }

    draw_bars(&mut img, report, bar_origin(report), chart_w);
    img
}

/// Bars (IoU per class and mIoU, 0..100 %) with their axis and legend, from `origin`.
fn draw_bars(img: &mut RgbImage, report: &ScoreReport, origin: (u32, u32), chart_w: u32) {
    let n = report.classes.len() as u32;
    let groups = n + 1;
    let (bx, base) = origin;
    text(img, MARGIN, base - CHART_H - 16, "IoU %", BLACK);
    for tick in 0..=4u32 {
        let y = base - CHART_H * tick / 4;
        rect(img, bx - 4, y, chart_w - 40, 1, GRID);
        text(
            img,
            MARGIN,
            y.saturating_sub(4),
            &format!("{:>3}", tick * 25),
            BLACK,
        );
    }
    for (k, pred) in report.predictions.iter().enumerate() {
        let c = BAR_COLOURS[k % BAR_COLOURS.len()];
        let values = pred
            .metrics
            .iou
            .iter()
            .copied()
            .chain(std::iter::once(pred.metrics.miou));
        for (g, v) in values.enumerate() {
            if let Some(v) = v {
                let h = (v.clamp(0.0, 1.0) * f64::from(CHART_H)).round() as u32;
                rect(
                    img,
                    bar_x_from(bx, report, g, k),
                    base - h,
                    BAR_W - 2,
                    h,
                    Rgb(c),
                );
            }
        }
    }
    for g in 0..groups as usize {
        let head = if g == n as usize {
            "m".to_string()
        } else {
            g.to_string()
        };
        text(img, bar_x_from(bx, report, g, 0), base + 4, &head, BLACK);
    }
    // Legend: class ids, then predictions by colour.
    let mut y = base + 24;
    for (i, c) in report.classes.iter().enumerate() {
        text(img, MARGIN, y, &format!("{i} {c}"), BLACK);
        y += 12;
    }
    text(img, MARGIN, y, "U unlabelled, m mIoU", BLACK);
    y += 12;
    for (k, pred) in report.predictions.iter().enumerate() {
        rect(
            img,
            MARGIN,
            y,
            8,
            8,
            Rgb(BAR_COLOURS[k % BAR_COLOURS.len()]),
        );
        text(img, MARGIN + 12, y, &pred.name, BLACK);
        y += 12;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::confusion::ConfusionMatrix;
    use crate::job::PredictionScore;

    fn score(name: &str, truth: &[u8], pred: &[u8]) -> PredictionScore {
        let mut matrix = ConfusionMatrix::new(3, 255);
        matrix.add_frame(truth, pred);
        PredictionScore {
            name: name.into(),
            metrics: matrix.metrics(),
            matrix,
            frames: 1,
            unmatched_pred: vec![],
            unmatched_gt: vec![],
            resized: vec![],
            per_frame: vec![],
            scored: None,
        }
    }

    /// Pixels of `colour` in the column at `x` from the baseline up.
    fn bar_height(img: &RgbImage, x: u32, base: u32, colour: [u8; 3]) -> u32 {
        (0..=CHART_H)
            .take_while(|d| *img.get_pixel(x + 1, base - 1 - d) == Rgb(colour))
            .count() as u32
    }

    #[test]
    fn bars_are_the_ious_and_cells_the_row_shares() {
        let truth = [0, 0, 0, 0, 1, 1, 2, 2];
        // "perfect": every IoU 1. "half": class 0 IoU 0.5 (2 of 4 right, 2 unlabelled), class 1
        // IoU 0 (all called ground), ground IoU 2 / 4 = 0.5.
        let report = ScoreReport {
            classes: vec!["plant".into(), "artificial_object".into(), "ground".into()],
            predictions: vec![
                score("perfect", &truth, &truth),
                score("half", &truth, &[0, 0, 255, 255, 2, 2, 2, 2]),
            ],
            unknown_gt_colors: 0,
            ignored_files: Vec::new(),
        };
        assert_eq!(
            report.predictions[1].metrics.iou,
            vec![Some(0.5), Some(0.0), Some(0.5)]
        );
        let img = plot(&report);
        let (_, base) = bar_origin(&report);
        for g in 0..3 {
            assert_eq!(
                bar_height(&img, bar_x(&report, g, 0), base, BAR_COLOURS[0]),
                CHART_H,
                "perfect, class {g}"
            );
        }
        let half = BAR_COLOURS[1];
        assert_eq!(
            bar_height(&img, bar_x(&report, 0, 1), base, half),
            CHART_H / 2
        );
        assert_eq!(bar_height(&img, bar_x(&report, 1, 1), base, half), 0);
        assert_eq!(
            bar_height(&img, bar_x(&report, 2, 1), base, half),
            CHART_H / 2
        );
        // mIoU bar: (0.5 + 0 + 0.5) / 3.
        assert_eq!(
            bar_height(&img, bar_x(&report, 3, 1), base, half),
            (f64::from(CHART_H) / 3.0).round() as u32
        );
        // Confusion cells: the first prediction's plant row is all in column 0 (full blue), the
        // second's half in column 0 and half unlabelled.
        let cell = |k: u32, t: u32, p: u32| {
            let panel_w = LABEL_W + CELL * 4 + MARGIN;
            *img.get_pixel(
                MARGIN + k * panel_w + LABEL_W + p * CELL + 1,
                MARGIN + 16 + t * CELL + 1,
            )
        };
        assert_eq!(cell(0, 0, 0), Rgb([0, 0, 255]));
        assert_eq!(cell(0, 0, 1), Rgb([255, 255, 255]));
        assert_eq!(cell(1, 0, 0), Rgb([127, 127, 255]));
        assert_eq!(cell(1, 0, 3), Rgb([127, 127, 255]));
        assert_eq!(cell(1, 1, 2), Rgb([0, 0, 255]));
    }
}
