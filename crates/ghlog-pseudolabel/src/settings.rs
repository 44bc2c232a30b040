//! What one run is asked to do: its settings, checked by [`PseudolabelSettings::validate`]
//! before anything is read (by the job, by `ghlog pseudolabel` and by a study's plan).

use std::path::PathBuf;

use ghlog_fuse::Fusion;
use ghlog_infer::config::ModelsConfig;
use ghlog_mcap::image_msg::Family;

use crate::error::PseudolabelError;

/// Validated settings of a run.
#[derive(Debug, Clone)]
pub struct PseudolabelSettings {
    /// The input log (never modified).
    pub input: PathBuf,
    /// The output log.
    pub output: PathBuf,
    /// The models config file.
    pub models: PathBuf,
    /// Camera topic globs; empty: every image topic.
    pub topics: Vec<String>,
    /// Fusion strategy.
    pub fusion: Fusion,
    /// A source's vote for a class counts only where its max softmax probability is at least
    /// that class's threshold.
    pub min_confidence: MinConfidence,
    /// Also write each source's converted prediction.
    pub keep_sources: bool,
    /// Also write the doubt maps (agreement, its colour view, confidence) of each frame.
    pub maps: bool,
    /// Weighted fusion: the sources' reliability file (`ghlog score --reliability-out`).
    pub reliability: Option<PathBuf>,
    /// Weighted fusion: which figure weighs a vote.
    pub reliability_metric: ghlog_fuse::ReliabilityMetric,
    /// Weighted fusion: the least support a label needs (0..1).
    pub min_support: f32,
    /// Warn when the sources agree on less than this share of the pixels
    /// ([`crate::agreement`]); 0 turns the check off.
    pub min_agreement: f64,
    /// Also write the training dataset here.
    pub export: Option<PathBuf>,
    /// Family of the label channels (default: the camera's).
    pub encoding: Option<Family>,
    /// Frames per inference batch.
    pub batch: usize,
    /// ONNX Runtime intra-op threads (0: one per core).
    pub threads: usize,
    /// Threads of each video decoder (0: FFmpeg chooses). One by default: a frame decodes in
    /// about a millisecond and the models need the cores.
    pub video_threads: usize,
    /// The largest frame decoded (`--max-pixels`).
    pub limits: ghlog_frames::Limits,
    /// The runtime library (`--ort-lib`).
    pub ort_lib: Option<PathBuf>,
    /// Execution provider.
    pub device: ghlog_infer::runtime::Device,
    /// Replace an existing output.
    pub overwrite: bool,
    /// The models config itself instead of the file `models` (whose directory still resolves
    /// relative model paths): `ghlog segment` builds it from a trained model's metadata.
    pub config: Option<ModelsConfig>,
    /// Name of the label channels under each camera topic: `pseudolabel`, or `segmentation`
    /// for `ghlog segment`; also names the metadata record (`ghlog.<name>`).
    pub label_name: String,
    /// Pick up what a killed run of the same job wrote (its temporary output): frames whose
    /// labels it holds are not run through the models again, and the output is the same bytes
    /// an uninterrupted run writes (with thresholds, but for the metadata's survival table,
    /// which covers the frames this run inferred). Not with `export` (the frames would have to
    /// be decoded anyway).
    pub resume: bool,
    /// Which camera frames to label (time range, rate cap, every N-th; `extract`'s options);
    /// the others are copied unchanged, without labels.
    pub selection: ghlog_mcap::select::FrameSelection,
    /// How class ids and doubt maps are written into the log.
    pub label_format: LabelFormat,
    /// How the colour views are written into the log (or not at all).
    pub view_format: ViewFormat,
    /// The JPEG quality of the colour views (1-100).
    pub view_quality: u8,
}

/// How the label images of a log (class ids, doubt maps, the sources' predictions) are
/// written: as `CompressedImage` PNG (lossless; what Foxglove, rerun, rosbags and
/// `cv_bridge` read) or as raw `mono8` images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LabelFormat {
    /// Greyscale PNG, `format: "mono8; png compressed mono8"`.
    #[default]
    Png,
    /// Raw `mono8`.
    Raw,
}

/// How the colour views (`/color` overlays) are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ViewFormat {
    /// JPEG (a view for eyes: lossy is fine), at `view_quality`.
    #[default]
    Jpeg,
    /// PNG.
    Png,
    /// Raw `rgb8`.
    Raw,
    /// No colour views.
    None,
}

impl LabelFormat {
    /// How a label image is written.
    pub(crate) fn out(self) -> crate::stages::ImageOut {
        match self {
            LabelFormat::Png => crate::stages::ImageOut::Png,
            LabelFormat::Raw => crate::stages::ImageOut::Raw,
        }
    }
}

impl ViewFormat {
    /// How a colour view is written (`None`: none is).
    pub(crate) fn out(self, quality: u8) -> Option<crate::stages::ImageOut> {
        match self {
            ViewFormat::Jpeg => Some(crate::stages::ImageOut::Jpeg(quality)),
            ViewFormat::Png => Some(crate::stages::ImageOut::Png),
            ViewFormat::Raw => Some(crate::stages::ImageOut::Raw),
            ViewFormat::None => None,
        }
    }
}

/// The default JPEG quality of the colour views: a default run of a JPEG log stays within
/// 1.5x the input's size (docs/benchmarks.md, "Output size").
pub const VIEW_JPEG_QUALITY: u8 = 50;

impl PseudolabelSettings {
    /// Checks that the settings can work, reading nothing: weighted fusion with its
    /// reliability file (and the file only with it), and every share within 0..1.
    /// `ghlog pseudolabel`, a study's plan (`ghlog experiment`) and [`crate::job::run`] ask it.
    pub fn validate(&self) -> Result<(), PseudolabelError> {
        if (self.fusion == Fusion::Weighted) != self.reliability.is_some() {
            return Err(PseudolabelError::WeightedNeedsReliability);
        }
        for (option, within, value) in [
            (
                "--min-support",
                (0.0..=1.0).contains(&self.min_support),
                self.min_support.to_string(),
            ),
            (
                "--min-agreement",
                (0.0..=1.0).contains(&self.min_agreement),
                self.min_agreement.to_string(),
            ),
        ] {
            if !within {
                return Err(PseudolabelError::Setting {
                    option,
                    value,
                    must: "must be within 0..1",
                });
            }
        }
        if self.batch == 0 {
            return Err(PseudolabelError::Setting {
                option: "--batch",
                value: "0".into(),
                must: "must be at least 1",
            });
        }
        Ok(())
    }

    /// The settings of `ghlog pseudolabel INPUT --models MODELS -o OUTPUT` with every other
    /// option at its default (unanimity, no thresholds, no maps or sources, the camera's
    /// family, batch 1, one thread per core, the CPU, every frame).
    pub fn new(input: PathBuf, output: PathBuf, models: PathBuf) -> Self {
        Self {
            input,
            output,
            models,
            topics: Vec::new(),
            fusion: Fusion::Unanimity,
            min_confidence: MinConfidence::Off,
            keep_sources: false,
            maps: false,
            label_format: LabelFormat::default(),
            view_format: ViewFormat::default(),
            view_quality: VIEW_JPEG_QUALITY,
            reliability: None,
            reliability_metric: Default::default(),
            min_support: 0.5,
            min_agreement: crate::agreement::LOW_AGREEMENT,
            export: None,
            encoding: None,
            batch: 1,
            threads: 0,
            video_threads: 1,
            limits: Default::default(),
            ort_lib: None,
            device: Default::default(),
            overwrite: false,
            config: None,
            label_name: "pseudolabel".into(),
            resume: false,
            selection: Default::default(),
        }
    }
}

/// `--min-confidence`: no threshold, one for every class, or one per named target class
/// (classes not named: none).
#[derive(Debug, Clone, PartialEq, Default)]
pub enum MinConfidence {
    /// Every vote counts.
    #[default]
    Off,
    /// One threshold for every class.
    All(f32),
    /// Thresholds by target class name, in the order given.
    PerClass(Vec<(String, f32)>),
}

/// Why a `--min-confidence` value is not one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`--min-confidence {given}`: {reason}; give one threshold (`0.8`) or thresholds per class (`plant=0.8,ground=0.6`), each within 0..1")]
pub struct BadMinConfidence {
    /// The value given.
    pub given: String,
    /// What is wrong with it.
    pub reason: String,
}

impl std::str::FromStr for MinConfidence {
    type Err = BadMinConfidence;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |reason: String| BadMinConfidence {
            given: s.to_string(),
            reason,
        };
        let threshold = |v: &str| -> Result<f32, BadMinConfidence> {
            let t: f32 = v
                .trim()
                .parse()
                .map_err(|_| bad(format!("`{v}` is not a number")))?;
            if !(0.0..=1.0).contains(&t) {
                return Err(bad(format!("{t} is not within 0..1")));
            }
            Ok(t)
        };
        if !s.contains('=') {
            return threshold(s).map(MinConfidence::All);
        }
        let mut out: Vec<(String, f32)> = Vec::new();
        for part in s.split(',') {
            let Some((name, v)) = part.split_once('=') else {
                return Err(bad(format!("`{part}` is not `class=threshold`")));
            };
            let name = name.trim();
            if name.is_empty() {
                return Err(bad(format!("`{part}` names no class")));
            }
            if out.iter().any(|(n, _)| n == name) {
                return Err(bad(format!("class `{name}` is given twice")));
            }
            out.push((name.to_string(), threshold(v)?));
        }
        Ok(MinConfidence::PerClass(out))
    }
}

impl MinConfidence {
    /// Whether any vote can be dropped.
    pub fn is_set(&self) -> bool {
        !matches!(self, MinConfidence::Off)
    }

    /// One threshold per target class (0 for none), or the name of a class the config does not
    /// have.
    pub fn per_class(&self, targets: &[String]) -> Result<Vec<f32>, String> {
        match self {
            MinConfidence::Off => Ok(vec![0.0; targets.len()]),
            MinConfidence::All(t) => Ok(vec![*t; targets.len()]),
            MinConfidence::PerClass(list) => {
                let mut out = vec![0.0; targets.len()];
                for (name, t) in list {
                    let i = targets
                        .iter()
                        .position(|c| c == name)
                        .ok_or_else(|| name.clone())?;
                    if let Some(o) = out.get_mut(i) {
                        *o = *t;
                    }
                }
                Ok(out)
            }
        }
    }

    /// As JSON, for the job's digest and the metadata record: `null`, a number, or an object of
    /// class name to threshold.
    pub fn to_json(&self) -> serde_json::Value {
        // As written (`0.6`, not the f32's `0.6000000238418579`).
        let number = |t: &f32| serde_json::json!(t.to_string().parse::<f64>().unwrap_or(0.0));
        match self {
            MinConfidence::Off => serde_json::Value::Null,
            MinConfidence::All(t) => number(t),
            MinConfidence::PerClass(list) => serde_json::Value::Object(
                list.iter().map(|(n, t)| (n.clone(), number(t))).collect(),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_are_refused_outside_the_values_they_can_take() {
        let base = PseudolabelSettings::new("in.mcap".into(), "out.mcap".into(), "m.json".into());
        assert!(base.validate().is_ok());
        let refused = |s: PseudolabelSettings| s.validate().err().map(|e| e.to_string());
        let weighted = PseudolabelSettings {
            fusion: Fusion::Weighted,
            ..base.clone()
        };
        assert_eq!(
            refused(weighted.clone()).as_deref(),
            Some(
                PseudolabelError::WeightedNeedsReliability
                    .to_string()
                    .as_str()
            )
        );
        let file = Some(PathBuf::from("reliability.json"));
        assert!(PseudolabelSettings {
            reliability: file.clone(),
            ..weighted
        }
        .validate()
        .is_ok());
        assert!(PseudolabelSettings {
            reliability: file,
            ..base.clone()
        }
        .validate()
        .is_err());
        assert_eq!(
            refused(PseudolabelSettings {
                min_agreement: 1.5,
                ..base.clone()
            })
            .as_deref(),
            Some("`--min-agreement 1.5` must be within 0..1")
        );
        assert_eq!(
            refused(PseudolabelSettings {
                min_support: -0.1,
                ..base.clone()
            })
            .as_deref(),
            Some("`--min-support -0.1` must be within 0..1")
        );
        assert_eq!(
            refused(PseudolabelSettings { batch: 0, ..base }).as_deref(),
            Some("`--batch 0` must be at least 1")
        );
    }

    #[test]
    fn min_confidence_is_one_threshold_or_one_per_named_class() {
        assert_eq!("0.8".parse(), Ok(MinConfidence::All(0.8)));
        let per: MinConfidence = "plant=0.8, ground=0.6".parse().unwrap_or_default();
        let targets = ["plant", "artificial_object", "ground"].map(String::from);
        assert_eq!(per.per_class(&targets), Ok(vec![0.8, 0.0, 0.6]));
        assert_eq!(
            MinConfidence::All(0.5).per_class(&targets),
            Ok(vec![0.5; 3])
        );
        let tree: MinConfidence = "tree=0.5".parse().unwrap_or_default();
        assert_eq!(tree.per_class(&targets), Err("tree".to_string()));
        for bad in [
            "1.5",
            "plant",
            "plant=x",
            "=0.5",
            "plant=0.5,plant=0.6",
            "plant=-1",
        ] {
            let e = bad.parse::<MinConfidence>();
            assert!(e.is_err(), "{bad} parsed: {e:?}");
        }
        assert_eq!(per.to_json().to_string(), r#"{"ground":0.6,"plant":0.8}"#);
    }
}
