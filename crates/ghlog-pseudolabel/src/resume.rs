//! Resuming a killed run (`--resume`, and always in manifest mode): the job's tag, the partial
//! outputs killed runs of the same job left, and their labels read back in step with the new
//! output; also the job digest a sharded run's records carry.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use ghlog_infer::config::{ModelsConfig, Source};
use ghlog_mcap::image_msg::Family;
use ghlog_mcap::read::{RecordEvent, RecordReader};
use ghlog_mcap::select::ResolvedSelection;
use ghlog_mcap::ReadError;
use ghlog_output::digest::sha256_file;
use mcap::records::Record;
use sha2::Digest as _;

use crate::error::PseudolabelError;
use crate::settings::PseudolabelSettings;

/// A frame's label messages as a killed run wrote them, one per topic of
/// [`crate::topics::frame_suffixes`], in its order.
#[derive(Debug, Clone, Default)]
pub(crate) struct CachedFrame {
    pub(crate) family: Option<Family>,
    pub(crate) publish_time: u64,
    pub(crate) messages: Vec<Option<Vec<u8>>>,
}

impl CachedFrame {
    fn complete(&self) -> bool {
        !self.messages.is_empty() && self.messages.iter().all(Option::is_some)
    }
}

/// A frame of a killed run's output: (label base, log time, frame sequence).
pub(crate) type Key = (String, u64, u32);

/// The partial output of a killed run of the same job, read twice: once to learn which
/// frames it holds complete (keys only), then, while the new output is written, forward in
/// step with it, so no more than a frame's messages are held at a time.
pub(crate) struct Partial {
    pub(crate) keys: std::collections::HashSet<Key>,
    pub(crate) path: Option<PathBuf>,
    pub(crate) reader: Option<RecordReader>,
    pub(crate) topics: HashMap<u16, String>,
    pub(crate) pending: HashMap<Key, CachedFrame>,
    /// The topic suffixes of a frame's messages.
    pub(crate) suffixes: Vec<String>,
}

impl Partial {
    pub(crate) fn none() -> Self {
        Self {
            keys: Default::default(),
            path: None,
            reader: None,
            topics: HashMap::new(),
            pending: HashMap::new(),
            suffixes: Vec::new(),
        }
    }

    /// Reads the next record into `pending` (label messages of known frames only); `false`
    /// at the end.
    fn pull(&mut self, keep_data: bool) -> bool {
        let Some(reader) = self.reader.as_mut() else {
            return false;
        };
        let Ok(Some(RecordEvent::Record(r))) = reader.next_record() else {
            self.reader = None;
            return false;
        };
        match r {
            Record::Channel(c) => {
                self.topics.insert(c.id, c.topic.clone());
            }
            Record::Message { header, data } => {
                let Some(topic) = self.topics.get(&header.channel_id) else {
                    return true;
                };
                let Some((base, slot)) = crate::topics::split_topic(topic, &self.suffixes) else {
                    return true;
                };
                let key = (base.to_string(), header.log_time, header.sequence);
                if keep_data && !self.keys.contains(&key) {
                    return true;
                }
                let n = self.suffixes.len();
                let e = self.pending.entry(key).or_insert_with(|| CachedFrame {
                    messages: vec![None; n],
                    ..CachedFrame::default()
                });
                e.publish_time = header.publish_time;
                // The first pass only needs to know a message is there.
                if let Some(m) = e.messages.get_mut(slot) {
                    *m = Some(if keep_data {
                        data.into_owned()
                    } else {
                        Vec::new()
                    });
                }
            }
            _ => {}
        }
        true
    }

    /// The messages of a frame in `keys`, reading forward as far as needed.
    pub(crate) fn take(&mut self, key: &Key) -> Option<CachedFrame> {
        loop {
            if self.pending.get(key).is_some_and(CachedFrame::complete) {
                return self.pending.remove(key);
            }
            if !self.pull(true) {
                return None;
            }
        }
    }
}

/// A digest of everything but the input that decides a run's output (the models config, the
/// model files' contents, fusion and its options, label family, topics, frame selection, batch,
/// device, version):
/// a sharded run's result record carries it, and a record of another job does not count as done.
pub fn job_digest(settings: &PseudolabelSettings) -> Result<String, PseudolabelError> {
    let config = match &settings.config {
        Some(c) => c.clone(),
        None => ModelsConfig::read(&settings.models)?,
    };
    let base = settings.models.parent().unwrap_or(Path::new("."));
    let mut hashes = BTreeMap::new();
    for s in config.validate(base)? {
        let h = sha256_file(&s.model).map_err(|source| ReadError::Io {
            path: s.model.clone(),
            source,
        })?;
        hashes.insert(s.name.clone(), h);
    }
    // The frame selection as given (each log resolves it against its own times).
    let key = serde_json::json!({
        "job": job_key(settings, &config, &hashes),
        "selection": format!("{:?}", settings.selection),
    });
    Ok(format!(
        "{:x}",
        sha2::Sha256::digest(key.to_string().as_bytes())
    ))
}

/// What decides the output besides the input.
pub(crate) fn job_key(
    settings: &PseudolabelSettings,
    config: &ModelsConfig,
    hashes: &BTreeMap<String, String>,
) -> serde_json::Value {
    serde_json::json!({
        "config": config,
        "models": hashes,
        "fusion": settings.fusion,
        "min_confidence": settings.min_confidence.to_json(),
        "keep_sources": settings.keep_sources,
        "maps": settings.maps,
        "reliability": settings.reliability.as_ref().map(|p| sha256_file(p).unwrap_or_default()),
        "reliability_metric": settings.reliability_metric,
        "min_support": settings.min_support.to_string(),
        "encoding": settings.encoding.map(|f| f.as_str()),
        "topics": settings.topics,
        "batch": settings.batch,
        "device": format!("{:?}", settings.device),
        "label_name": settings.label_name,
        "label_format": settings.label_format,
        "view_format": settings.view_format,
        "view_quality": settings.view_quality,
        "version": env!("CARGO_PKG_VERSION"),
    })
}

/// A name for everything that decides the output's bytes (the input, the models and their
/// files, the options), so a resumed run only picks up a partial output of the same job.
pub(crate) fn job_tag(
    settings: &PseudolabelSettings,
    config: &ModelsConfig,
    hashes: &BTreeMap<String, String>,
    selection: &ResolvedSelection,
) -> Result<JobTag, PseudolabelError> {
    // The input by its content: a log replaced by another of the same path and size is
    // another job.
    let input = sha256_file(&settings.input).map_err(|source| ReadError::Io {
        path: settings.input.clone(),
        source,
    })?;
    let key = serde_json::json!({
        "input_sha256": input,
        "job": job_key(settings, config, hashes),
    });
    let hex = |bytes: &[u8], n: usize| -> String {
        bytes.iter().take(n).map(|b| format!("{b:02x}")).collect()
    };
    let job = hex(&sha2::Sha256::digest(key.to_string().as_bytes()), 8);
    let sel = serde_json::to_string(selection).unwrap_or_default();
    let sel = hex(&sha2::Sha256::digest(sel.as_bytes()), 4);
    Ok(JobTag {
        job,
        selection: sel,
    })
}

/// The name of a job's partial outputs: the job (input, models, options) and its frame
/// selection, so that a resumed run can tell "another job" (start afresh) from "this job on
/// other frames" (refused).
#[derive(Debug, Clone)]
pub(crate) struct JobTag {
    pub(crate) job: String,
    pub(crate) selection: String,
}

impl JobTag {
    /// The whole tag.
    pub(crate) fn full(&self) -> String {
        format!("{}-{}", self.job, self.selection)
    }

    /// With `--resume`: an error when the only partials of this job are of another selection.
    pub(crate) fn check_resume(&self, output: &Path) -> Result<(), PseudolabelError> {
        // One listing (a partial of a run finishing meanwhile must not be seen by one look
        // and missed by another): of this job, any of this selection?
        let mine = format!(".{}.", self.full());
        let any = ghlog_output::partials_tagged(output, &format!("{}-", self.job));
        let same = any.iter().any(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().contains(&mine))
        });
        if !same && !any.is_empty() {
            return Err(PseudolabelError::ResumeSelection(output.to_path_buf()));
        }
        Ok(())
    }
}

/// The largest readable partial output of this job that holds complete frames, and every
/// partial of the job (removed once the new output is complete).
pub(crate) fn load_partial(
    settings: &PseudolabelSettings,
    tag: &str,
    sources: &[Source],
) -> (Partial, Vec<PathBuf>) {
    let partials = ghlog_output::partials_of(&settings.output, tag);
    let suffixes = crate::topics::frame_suffixes(settings, sources);
    let open = |p: &Path| -> Option<Partial> {
        Some(Partial {
            reader: Some(RecordReader::open(p).ok()?),
            path: Some(p.to_path_buf()),
            suffixes: suffixes.clone(),
            ..Partial::none()
        })
    };
    for p in &partials {
        let Some(mut scan) = open(p) else {
            continue;
        };
        while scan.pull(false) {}
        let keys: std::collections::HashSet<Key> = scan
            .pending
            .into_iter()
            .filter(|(_, c)| c.complete())
            .map(|(k, _)| k)
            .collect();
        if keys.is_empty() {
            continue;
        }
        if let Some(mut stream) = open(p) {
            stream.keys = keys;
            return (stream, partials);
        }
    }
    (Partial::none(), partials)
}
