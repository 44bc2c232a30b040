//! Post-processing, pure: a source's logits reduced to class ids (and confidence or softmax where
//! the fusion needs them), predictions resized to the frame and converted to the target
//! classes, and the sources fused. Unit-tested without ONNX Runtime.

use ghlog_fuse::{
    agreement, fuse_majority, fuse_soft, fuse_unanimous, fuse_weighted, vote_confidence, Fusion,
    SoftSource,
};
use ghlog_infer::config::Source;
use ghlog_infer::process::{argmax, softmax, to_target};
use ghlog_labels::map::resize_nearest;
use ghlog_labels::IGNORE;

use crate::messages::{Frame, Inferred, SourceOutput};

/// Which reductions of the logits the fusion needs.
#[derive(Clone, Copy)]
pub(crate) struct Needs {
    pub(crate) confidence: bool,
    pub(crate) probs: bool,
}

/// What is wrong with a model's output.
#[derive(Debug, Clone, Copy)]
pub(crate) enum BadOutput {
    /// A logit is NaN or infinite: no threshold or fusion could tell (NaN compares false, so
    /// every pixel would get class 0 at full confidence).
    NonFinite,
    /// The output has no pixels (or no classes).
    Empty,
}

pub(crate) fn reduce(
    logits: &[f32],
    [_, c, h, w]: [usize; 4],
    needs: Needs,
) -> Result<SourceOutput, BadOutput> {
    if h == 0 || w == 0 || c == 0 {
        return Err(BadOutput::Empty);
    }
    // By chunks, each folded without a branch (vectorized); stops at the first bad chunk.
    let finite = |c: &[f32]| c.iter().fold(true, |ok, v| ok & v.is_finite());
    if !logits.chunks(4096).all(finite) {
        return Err(BadOutput::NonFinite);
    }
    let plane = h * w;
    let mut labels = vec![0u8; plane];
    let mut confidence = needs.confidence.then(|| vec![0f32; plane]);
    argmax(logits, c, plane, &mut labels, confidence.as_deref_mut());
    let probs = needs.probs.then(|| {
        let mut p = vec![0f32; c * plane];
        softmax(logits, c, plane, &mut p);
        p
    });
    Ok(SourceOutput {
        h,
        w,
        labels,
        confidence,
        probs,
    })
}

/// Labels for one frame, or why there are none.
pub(crate) struct Labels {
    pub(crate) seq: u64,
    pub(crate) result: Result<FrameLabels, ghlog_mcap::DecodeError>,
}

pub(crate) struct FrameLabels {
    pub(crate) frame: Frame,
    pub(crate) fused: Vec<u8>,
    pub(crate) sources: Vec<Vec<u8>>,
    /// With `--maps`: the frame's doubt maps.
    pub(crate) maps: Option<DoubtMaps>,
    /// With soft fusion: per labelled pixel its soft target, the fused distribution
    /// quantised to 0-255, interleaved `[pixels, classes]` (0 where unlabelled).
    pub(crate) distribution: Option<Vec<u8>>,
    /// With thresholds: per target class, the pixels fused without thresholds and those of
    /// them still of that class with them.
    pub(crate) survival: Option<Vec<(u64, u64)>>,
}

/// A frame's doubt maps, mono8 at the frame's size (`ghlog_fuse` defines them).
pub(crate) struct DoubtMaps {
    /// Sources predicting the fused class (0 where unlabelled).
    pub(crate) agreement: Vec<u8>,
    /// The fused label's confidence scaled to 0-255 (`round(255 c)`; 0 where unlabelled).
    pub(crate) confidence: Vec<u8>,
}

/// How a frame is fused: the strategy, a threshold per target class, and what else to write.
#[derive(Debug, Clone)]
pub(crate) struct FuseSettings {
    pub(crate) fusion: Fusion,
    /// One per target class (0: none).
    pub(crate) thresholds: Vec<f32>,
    pub(crate) maps: bool,
    /// Weighted fusion: per source, per class, its weight.
    pub(crate) weights: Vec<Vec<f32>>,
    /// Weighted fusion: the least support a label needs.
    pub(crate) min_support: f32,
}

impl FuseSettings {
    fn thresholded(&self) -> bool {
        self.thresholds.iter().any(|&t| t > 0.0)
    }

    /// What the fusion needs of the logits.
    pub(crate) fn needs(&self) -> Needs {
        let soft = self.fusion == Fusion::Soft;
        Needs {
            confidence: !soft && (self.thresholded() || self.maps),
            probs: soft,
        }
    }
}

/// Per class: pixels of `before` of that class, and of those, pixels `after` keeps.
fn survival(before: &[u8], after: &[u8], classes: usize) -> Vec<(u64, u64)> {
    let mut out = vec![(0u64, 0u64); classes];
    for (&b, &a) in before.iter().zip(after) {
        if let Some(slot) = out.get_mut(usize::from(b)) {
            slot.0 += 1;
            slot.1 += u64::from(a == b);
        }
    }
    out
}

/// Post-processing of one frame: per source nearest resize of the reduced outputs to the frame,
/// conversion to target ids; fusion; the doubt maps and the thresholds' toll where asked.
pub(crate) fn postprocess(
    inf: Inferred,
    sources: &[Source],
    how: &FuseSettings,
    n_targets: usize,
) -> FrameLabels {
    let (fw, fh) = (inf.frame.width as usize, inf.frame.height as usize);
    let pixels = fw * fh;
    let mut converted = Vec::with_capacity(sources.len());
    let mut confidences: Vec<Option<Vec<f32>>> = Vec::with_capacity(sources.len());
    let mut probs_full: Vec<Vec<f32>> = Vec::new();
    for (src, out) in sources.iter().zip(inf.outputs) {
        let (h, w) = (out.h, out.w);
        let plane = h * w;
        let classes = src.classes.len();
        let mut up = resize_nearest(&out.labels, w, h, fw, fh);
        to_target(&mut up, &src.to_target);
        converted.push(up);
        confidences.push(out.confidence.map(|c| resize_nearest(&c, w, h, fw, fh)));
        if let Some(p) = out.probs {
            let mut full = Vec::with_capacity(classes * pixels);
            for class in p.chunks_exact(plane.max(1)).take(classes) {
                full.extend(resize_nearest(class, w, h, fw, fh));
            }
            probs_full.push(full);
        }
    }
    let mut fused = vec![IGNORE; pixels];
    let preds: Vec<&[u8]> = converted.iter().map(Vec::as_slice).collect();
    let confs: Vec<Option<&[f32]>> = confidences.iter().map(|c| c.as_deref()).collect();
    let thresholds = &how.thresholds;
    let mut confidence = how.maps.then(|| vec![0f32; pixels]);
    let mut toll = None;
    let mut distribution = None;
    match how.fusion {
        Fusion::Unanimity | Fusion::Majority | Fusion::Weighted => {
            let fuse = |thresholds: &[f32], out: &mut [u8]| match how.fusion {
                Fusion::Unanimity => fuse_unanimous(&preds, &confs, thresholds, out),
                Fusion::Majority => fuse_majority(&preds, &confs, thresholds, out),
                _ => fuse_weighted(
                    &preds,
                    &confs,
                    thresholds,
                    &how.weights,
                    how.min_support,
                    out,
                ),
            };
            fuse(thresholds, &mut fused);
            if how.thresholded() {
                let mut before = vec![IGNORE; pixels];
                fuse(&[], &mut before);
                toll = Some(survival(&before, &fused, n_targets));
            }
            if let Some(c) = confidence.as_deref_mut() {
                vote_confidence(&preds, &confs, thresholds, &fused, c);
            }
        }
        Fusion::Soft => {
            let soft: Vec<SoftSource<'_>> = probs_full
                .iter()
                .zip(sources)
                .map(|(p, s)| SoftSource {
                    probs: p,
                    to_target: &s.to_target,
                })
                .collect();
            // Thresholds do not change the weights or the distribution: fuse once without
            // them, then drop the labels below their class's threshold.
            let mut q = vec![0f32; pixels];
            let mut dist = vec![0u8; pixels * n_targets];
            fuse_soft(
                &soft,
                n_targets,
                pixels,
                &[],
                &mut fused,
                Some(&mut q),
                Some(&mut dist),
            );
            if how.thresholded() {
                let before = fused.clone();
                let targets = dist.chunks_exact_mut(n_targets.max(1));
                for ((l, v), d) in fused.iter_mut().zip(q.iter_mut()).zip(targets) {
                    let t = thresholds.get(usize::from(*l)).copied().unwrap_or(0.0);
                    if *l != IGNORE && *v < t {
                        *l = IGNORE;
                        *v = 0.0;
                        d.fill(0);
                    }
                }
                toll = Some(survival(&before, &fused, n_targets));
            }
            distribution = Some(dist);
            if let Some(c) = confidence.as_mut() {
                *c = q;
            }
        }
    }
    let maps = confidence.map(|c| {
        let mut agree = vec![0u8; pixels];
        agreement(&preds, &fused, &mut agree);
        DoubtMaps {
            agreement: agree,
            confidence: c
                .iter()
                .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
                .collect(),
        }
    });
    FrameLabels {
        frame: inf.frame,
        fused,
        sources: converted,
        maps,
        distribution,
        survival: toll,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use ghlog_infer::config::{ColorOrder, InputSpec, ResizeMode};
    use ghlog_mcap::image_msg::{Family, Stamp};

    const NEEDS: Needs = Needs {
        confidence: true,
        probs: false,
    };

    #[test]
    fn logits_reduce_to_argmax_and_confidence_and_broken_ones_are_refused() {
        // 2 classes, 1x2 pixels: pixel 0 says class 1 (logits 0, 2), pixel 1 class 0 (3, 1).
        let out = reduce(&[0.0, 3.0, 2.0, 1.0], [1, 2, 1, 2], NEEDS).unwrap();
        assert_eq!(out.labels, vec![1, 0]);
        let c = out.confidence.unwrap();
        let want = 1.0 / (1.0 + (-2.0f32).exp());
        assert!((c[0] - want).abs() < 1e-6 && (c[1] - want).abs() < 1e-6);
        assert!(matches!(
            reduce(&[0.0, f32::NAN, 2.0, 1.0], [1, 2, 1, 2], NEEDS),
            Err(BadOutput::NonFinite)
        ));
        assert!(matches!(
            reduce(&[], [1, 2, 0, 0], NEEDS),
            Err(BadOutput::Empty)
        ));
    }

    fn source(to_target: Vec<u8>) -> Source {
        Source {
            name: "s".into(),
            model: "m.onnx".into(),
            input: InputSpec {
                width: 2,
                height: 1,
                color: ColorOrder::Rgb,
                scale: 255.0,
                mean: [0.0; 3],
                std: [1.0; 3],
                resize: ResizeMode::Bilinear,
            },
            classes: (0..to_target.len()).map(|i| format!("c{i}")).collect(),
            to_target,
            output: None,
            aux_output: None,
        }
    }

    #[test]
    fn predictions_are_resized_converted_and_fused_by_unanimity() {
        let frame = Frame {
            seq: 0,
            topic: "/cam".into(),
            family: Family::Ros2,
            log_time: 1,
            publish_time: 1,
            stamp: Stamp { sec: 0, nsec: 0 },
            frame_id: "cam".into(),
            width: 4,
            height: 1,
            rgb: vec![0; 12],
        };
        // Two sources at 2x1, logits planar [C, h, w]: the first says classes (1, 0), the
        // second (0, 0). Source 0's class 1 and source 1's class 0 are target 0; source 0's
        // class 0 is target 1.
        let a = reduce(&[0.0, 5.0, 5.0, 0.0], [1, 2, 1, 2], NEEDS).unwrap();
        let b = reduce(&[5.0, 5.0, 0.0, 0.0], [1, 2, 1, 2], NEEDS).unwrap();
        let sources = [source(vec![1, 0]), source(vec![0, 2])];
        let how = FuseSettings {
            fusion: Fusion::Unanimity,
            thresholds: vec![0.0; 3],
            maps: true,
            weights: Vec::new(),
            min_support: 0.0,
        };
        let labels = postprocess(
            Inferred {
                frame: frame.clone(),
                outputs: vec![a, b],
            },
            &sources,
            &how,
            3,
        );
        // Nearest upsampling to 4x1, then: source 0 -> targets (0, 0, 1, 1), source 1 ->
        // (0, 0, 0, 0): they agree on the left half only.
        assert_eq!(labels.sources, vec![vec![0, 0, 1, 1], vec![0, 0, 0, 0]]);
        assert_eq!(labels.fused, vec![0, 0, IGNORE, IGNORE]);
        // Both sources say target 0 on the left with confidence sigmoid(5): the minimum,
        // scaled; the right is unlabelled: 0 and 0.
        let maps = labels.maps.unwrap();
        let c = (255.0 / (1.0 + (-5.0f32).exp())).round() as u8;
        assert_eq!(maps.agreement, vec![2, 2, 0, 0]);
        assert_eq!(maps.confidence, vec![c, c, 0, 0]);
        assert!(labels.survival.is_none());
        // A threshold above sigmoid(5) for target 0: the left half goes, and the toll says so.
        let a = reduce(&[0.0, 5.0, 5.0, 0.0], [1, 2, 1, 2], NEEDS).unwrap();
        let b = reduce(&[5.0, 5.0, 0.0, 0.0], [1, 2, 1, 2], NEEDS).unwrap();
        let how = FuseSettings {
            thresholds: vec![0.999, 0.0, 0.0],
            ..how
        };
        let labels = postprocess(
            Inferred {
                frame,
                outputs: vec![a, b],
            },
            &sources,
            &how,
            3,
        );
        assert_eq!(labels.fused, vec![IGNORE; 4]);
        assert_eq!(labels.survival.unwrap(), vec![(2, 0), (0, 0), (0, 0)]);
    }
}
