//! `--plot FILE.png`: a title, the confusion matrix of every prediction (rows: true class by
//! name; columns: predicted class id and "unlabelled"; each row normalised, the share printed in
//! the cell) and a bar chart of per-class IoU and mIoU, one bar per prediction with its value
//! above it, the groups named by class, both axes labelled. Drawn with the `image` crate and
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
/// Height of the bar chart's value axis (100% IoU), in pixels.
pub const CHART_H: u32 = 200;
/// Width of one bar (its value, up to "100", printed above it).
pub const BAR_W: u32 = 28;
const GROUP_GAP: u32 = 18;
/// Room left of the chart for the axis ticks.
const AXIS_W: u32 = 40;
/// Height of a line of text.
const LINE: u32 = 12;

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

/// Width of `s` in pixels.
fn width_of(s: &str) -> u32 {
    8 * s.chars().count() as u32
}

/// `s` centred on `cx`.
fn text_centred(img: &mut RgbImage, cx: u32, y: u32, s: &str, colour: Rgb<u8>) {
    text(img, cx.saturating_sub(width_of(s) / 2), y, s, colour);
}

fn rect(img: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, colour: Rgb<u8>) {
    for py in y..(y + h).min(img.height()) {
        for px in x..(x + w).min(img.width()) {
            img.put_pixel(px, py, colour);
        }
    }
}

/// Where everything of a figure goes, from the report alone.
struct Layout {
    /// Top of the confusion matrices (`None`: the bar chart alone).
    matrices_top: Option<u32>,
    /// Width of the matrices' row labels (the longest class name).
    label_w: u32,
    /// Left x of the first bar group, and the y of the bars' baseline (0% IoU).
    origin: (u32, u32),
    /// Width of one bar group (its bars, or its class name when that is wider).
    group_w: u32,
    /// Width and height of the whole figure.
    size: (u32, u32),
}

impl Layout {
    fn new(report: &ScoreReport, matrices: bool) -> Self {
        let n = report.classes.len() as u32;
        let preds = report.predictions.len() as u32;
        let longest_class = report
            .classes
            .iter()
            .map(|c| width_of(c))
            .max()
            .unwrap_or(0);
        let label_w = longest_class.max(width_of("true class")) + 8;
        let group_w = (BAR_W * preds + GROUP_GAP).max(longest_class.max(width_of("mIoU")) + 10);
        let top = MARGIN + 2 * LINE;
        let panel_w = label_w + CELL * (n + 1) + MARGIN;
        let matrices_h = if matrices {
            2 * LINE + CELL * n + 3 * LINE
        } else {
            0
        };
        // Above the chart: its axis title and the value of a full bar.
        let base = top + matrices_h + 3 * LINE + CHART_H;
        let chart_w = AXIS_W + (n + 1) * group_w + MARGIN;
        let legend_h = LINE * (preds + 4);
        let longest_pred = report
            .predictions
            .iter()
            .map(|p| width_of(&p.name))
            .max()
            .unwrap_or(0);
        let width = (MARGIN + chart_w)
            .max(MARGIN * 2 + 12 + longest_pred)
            .max(MARGIN * 2 + width_of(&title(report, matrices)))
            .max(if matrices {
                MARGIN + panel_w * preds
            } else {
                0
            });
        Self {
            matrices_top: matrices.then_some(top),
            label_w,
            origin: (MARGIN + AXIS_W, base),
            group_w,
            size: (width, base + 3 * LINE + legend_h + MARGIN),
        }
    }

    fn panel_w(&self, report: &ScoreReport) -> u32 {
        self.label_w + CELL * (report.classes.len() as u32 + 1) + MARGIN
    }

    /// Top-left corner of the cell (true `t`, predicted `p`) of prediction `k`'s matrix.
    fn cell(&self, report: &ScoreReport, k: usize, t: usize, p: usize) -> (u32, u32) {
        let top = self.matrices_top.unwrap_or(0);
        (
            MARGIN + k as u32 * self.panel_w(report) + self.label_w + p as u32 * CELL,
            top + 2 * LINE + t as u32 * CELL,
        )
    }

    /// Left x of the bar of prediction `p` in group `g` (class `g`, or mIoU after them).
    fn bar_x(&self, report: &ScoreReport, g: usize, p: usize) -> u32 {
        let bars = BAR_W * report.predictions.len() as u32;
        self.origin.0 + g as u32 * self.group_w + (self.group_w - bars) / 2 + p as u32 * BAR_W
    }
}

fn title(report: &ScoreReport, matrices: bool) -> String {
    let frames = report
        .predictions
        .iter()
        .map(|p| p.frames)
        .max()
        .unwrap_or(0);
    if matrices {
        format!("IoU against the hand labels ({frames} frames) and confusion matrices")
    } else {
        format!("IoU per class and mIoU ({frames} frames)")
    }
}

/// Where the bar chart of [`plot`] is: left x of the first group, and the y of its baseline
/// (0% IoU).
pub fn bar_origin(report: &ScoreReport) -> (u32, u32) {
    Layout::new(report, true).origin
}

/// Left x of the bar of prediction `p` in group `g` (class `g`, or mIoU after the classes) in
/// [`plot`].
pub fn bar_x(report: &ScoreReport, g: usize, p: usize) -> u32 {
    Layout::new(report, true).bar_x(report, g, p)
}

/// The bar chart alone (per-class IoU and mIoU, one bar per prediction, with its legend):
/// `ghlog experiment`'s figure, one prediction per cell.
pub fn bar_chart(report: &ScoreReport) -> RgbImage {
    let layout = Layout::new(report, false);
    let mut img = RgbImage::from_pixel(layout.size.0, layout.size.1, WHITE);
    text(&mut img, MARGIN, MARGIN, &title(report, false), BLACK);
    draw_bars(&mut img, report, &layout);
    img
}

/// Draws the figure: a title, the confusion matrix of each prediction, the bar chart.
#[allow(clippy::indexing_slicing, reason = "`t < n = report.classes.len()`")]
pub fn plot(report: &ScoreReport) -> RgbImage {
    let layout = Layout::new(report, true);
    let mut img = RgbImage::from_pixel(layout.size.0, layout.size.1, WHITE);
    text(&mut img, MARGIN, MARGIN, &title(report, true), BLACK);
    let n = report.classes.len();
    for (k, pred) in report.predictions.iter().enumerate() {
        let (mx, my) = layout.cell(report, k, 0, 0);
        let x0 = mx - layout.label_w;
        text(
            &mut img,
            x0,
            my - 2 * LINE,
            &format!("{} ({} frames)", pred.name, pred.frames),
            BLACK,
        );
        text(&mut img, x0, my - LINE, "true class", BLACK);
        for t in 0..n {
            text(
                &mut img,
                x0,
                my + t as u32 * CELL + CELL / 2 - 4,
                &report.classes[t],
                BLACK,
            );
            let row: u64 = (0..=n).map(|p| pred.matrix.get(t, p)).sum();
            for p in 0..=n {
                let share = if row == 0 {
                    0.0
                } else {
                    pred.matrix.get(t, p) as f64 / row as f64
                };
                let v = (255.0 * (1.0 - share)) as u8;
                let (cx, cy) = layout.cell(report, k, t, p);
                rect(&mut img, cx, cy, CELL - 1, CELL - 1, Rgb([v, v, 255]));
                let label = if row == 0 {
                    "-".to_string()
                } else {
                    format!("{:.0}%", share * 100.0)
                };
                let ink = if share > 0.5 { WHITE } else { BLACK };
                text_centred(&mut img, cx + CELL / 2, cy + CELL / 2 - 4, &label, ink);
            }
        }
        let below = my + n as u32 * CELL + 2;
        for p in 0..=n {
            let head = if p == n {
                "U".to_string()
            } else {
                p.to_string()
            };
            let (cx, _) = layout.cell(report, k, 0, p);
            text_centred(&mut img, cx + CELL / 2, below, &head, BLACK);
        }
        let (left, _) = layout.cell(report, k, 0, 0);
        let (right, _) = layout.cell(report, k, 0, n + 1);
        text_centred(
            &mut img,
            (left + right) / 2,
            below + LINE,
            "predicted class",
            BLACK,
        );
    }
    draw_bars(&mut img, report, &layout);
    img
}

/// Bars (IoU per class and mIoU, 0..100 %) with their values, axes and legend.
#[allow(
    clippy::indexing_slicing,
    reason = "a colour is picked `k % BAR_COLOURS.len()`"
)]
fn draw_bars(img: &mut RgbImage, report: &ScoreReport, layout: &Layout) {
    let n = report.classes.len();
    let (bx, base) = layout.origin;
    let right = bx + (n as u32 + 1) * layout.group_w;
    text(img, MARGIN, base - CHART_H - 3 * LINE, "IoU (%)", BLACK);
    for tick in 0..=4u32 {
        let y = base - CHART_H * tick / 4;
        rect(img, bx - 4, y, right - bx + 4, 1, GRID);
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
            let x = layout.bar_x(report, g, k);
            let Some(v) = v else {
                // No IoU (the class is in neither labels nor prediction).
                text_centred(img, x + BAR_W / 2, base - LINE, "-", BLACK);
                continue;
            };
            let h = (v.clamp(0.0, 1.0) * f64::from(CHART_H)).round() as u32;
            rect(img, x, base - h, BAR_W - 2, h, Rgb(c));
            text_centred(
                img,
                x + BAR_W / 2 - 1,
                base - h - LINE,
                &format!("{:.0}", v * 100.0),
                BLACK,
            );
        }
    }
    for g in 0..=n {
        let name = report.classes.get(g).map_or("mIoU", String::as_str);
        let cx = bx + g as u32 * layout.group_w + layout.group_w / 2;
        text_centred(img, cx, base + 4, name, BLACK);
    }
    text_centred(img, (bx + right) / 2, base + 4 + LINE + 4, "class", BLACK);
    // Legend: the matrix columns' ids, then the predictions by colour.
    let mut y = base + 3 * LINE + 4;
    if layout.matrices_top.is_some() {
        let ids: Vec<String> = report
            .classes
            .iter()
            .enumerate()
            .map(|(i, c)| format!("{i} {c}"))
            .collect();
        text(
            img,
            MARGIN,
            y,
            &format!("columns: {}, U unlabelled", ids.join(", ")),
            BLACK,
        );
    }
    y += 2 * LINE;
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
        y += LINE;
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
        let layout = Layout::new(&report, true);
        let cell = |k: usize, t: usize, p: usize| {
            let (x, y) = layout.cell(&report, k, t, p);
            *img.get_pixel(x + 1, y + 1)
        };
        assert_eq!(cell(0, 0, 0), Rgb([0, 0, 255]));
        assert_eq!(cell(0, 0, 1), Rgb([255, 255, 255]));
        assert_eq!(cell(1, 0, 0), Rgb([127, 127, 255]));
        assert_eq!(cell(1, 0, 3), Rgb([127, 127, 255]));
        assert_eq!(cell(1, 1, 2), Rgb([0, 0, 255]));
        // Ink where the words go: the title, each bar's value just above it, each group's
        // class name (in full) below the baseline, the axis labels.
        let inked = |x: u32, y: u32, w: u32, h: u32| {
            (y..y + h).any(|y| (x..x + w).any(|x| *img.get_pixel(x, y) == BLACK))
        };
        assert!(inked(MARGIN, MARGIN, 200, 8), "title");
        let half_h = CHART_H / 2;
        for (g, h) in [(0, half_h), (2, half_h), (0, CHART_H)] {
            let p = usize::from(h == half_h);
            let x = bar_x(&report, g, p);
            assert!(
                inked(x, base - h - LINE, BAR_W, 8),
                "value over bar {g}/{p}"
            );
        }
        let layout = Layout::new(&report, true);
        for g in 0..4 {
            let x = layout.origin.0 + g as u32 * layout.group_w;
            assert!(inked(x, base + 4, layout.group_w, 8), "name of group {g}");
        }
        // The group is wide enough for "artificial_object" in full.
        assert!(layout.group_w >= width_of("artificial_object"));
        assert!(
            inked(MARGIN, base - CHART_H - 3 * LINE, width_of("IoU (%)"), 8),
            "y axis"
        );
    }
}
