//! The reading-and-writing stage: every record of the input is copied into the output in its
//! order, camera messages go on to the decoder, and each frame's label messages are written by
//! [`LabelWriter`] once `IN_FLIGHT` later camera frames have been copied (or at the end), so the
//! output is the same bytes whatever the threads' timing. Frames a killed run labelled come
//! from its partial output instead of the models.

use std::collections::HashMap;
use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender};

use ghlog_infer::config::Source;
use ghlog_labels::topic::label_base;
use ghlog_mcap::image_msg::{classify, decode_image, encode_image, Family, ImageSchema};
use ghlog_mcap::read::{RecordEvent, RecordReader};
use ghlog_mcap::write::LogWriter;
use mcap::records::{MessageHeader, Record};

use crate::error::PseudolabelError;
use crate::export::export_frame;
use crate::messages::{Frame, ToDecode};
use crate::post::Labels;
use crate::report::{PseudolabelReport, SkippedFrame};
use crate::resume::{CachedFrame, Partial};
use crate::settings::PseudolabelSettings;
use crate::stages::{distribution_message, image_message};
use ghlog_frames::stream::{FrameEvent, FrameStream};

/// Frames whose labels the writer waits for: more would buffer more decoded frames.
pub(crate) const IN_FLIGHT: usize = 16;

/// Camera frames written but not yet labelled: sequence number, topic, log time, and the
/// killed run's labels where it had them.
type Waiting = std::collections::VecDeque<(u64, String, u64, Option<CachedFrame>)>;

/// Writes the label messages of each camera topic into the output: it owns the label
/// channels, the frames waiting for their labels, and the counts of the report.
pub(crate) struct LabelWriter<'a> {
    pub(crate) out: &'a mut LogWriter,
    lab_rx: &'a Receiver<Labels>,
    settings: &'a PseudolabelSettings,
    sources: &'a [Source],
    pub(crate) report: &'a mut PseudolabelReport,
    cache: &'a mut Partial,
    waiting: Waiting,
    /// Per camera topic: the channel ids of its label topics, in the order of `suffixes`.
    channels: HashMap<String, Vec<u16>>,
    /// The topic suffixes of a frame's label messages.
    suffixes: Vec<String>,
    /// Topics of the input (its summary's, and every channel copied so far).
    pub(crate) input_topics: std::collections::HashSet<String>,
    /// Label bases of the selected cameras.
    pub(crate) camera_bases: std::collections::HashSet<String>,
    /// Frames labelled (written or resumed), for the caller's progress display.
    pub(crate) progress: Option<&'a ghlog_mcap::progress::Progress>,
    /// Which camera frames get labels.
    pub(crate) selector: Option<ghlog_mcap::select::Selector>,
}

impl<'a> LabelWriter<'a> {
    pub(crate) fn new(
        out: &'a mut LogWriter,
        lab_rx: &'a Receiver<Labels>,
        settings: &'a PseudolabelSettings,
        sources: &'a [Source],
        report: &'a mut PseudolabelReport,
        cache: &'a mut Partial,
    ) -> Self {
        Self {
            out,
            lab_rx,
            settings,
            sources,
            report,
            cache,
            waiting: Waiting::new(),
            channels: HashMap::new(),
            suffixes: crate::topics::frame_suffixes(settings, sources),
            input_topics: Default::default(),
            camera_bases: Default::default(),
            progress: None,
            selector: None,
        }
    }

    /// Whether an input topic is where this run writes a selected camera's labels.
    fn labels_clash(&self, topic: &str) -> bool {
        topic
            .strip_suffix(&format!("/{}", self.settings.label_name))
            .is_some_and(|base| self.camera_bases.contains(base))
    }

    /// Waits for the labels of the oldest waiting frame and writes them.
    fn write_oldest(&mut self) -> Result<(), PseudolabelError> {
        let Some((expected, topic, log_time, cached)) = self.waiting.pop_front() else {
            return Ok(());
        };
        if let Some(marker) = cached {
            let key = (label_base(&topic).to_string(), log_time, expected as u32);
            let cache = &mut *self.cache;
            let mut c = cache.take(&key).ok_or_else(|| {
                PseudolabelError::Internal(format!(
                    "the partial output `{}` lost the labels of frame {expected}",
                    cache.path.as_deref().unwrap_or(Path::new("?")).display()
                ))
            })?;
            c.family = marker.family;
            return self.write_cached(expected, &topic, log_time, c);
        }
        let labels = self
            .lab_rx
            .recv()
            .map_err(|_| PseudolabelError::Internal("the pipeline stopped early".into()))?;
        if labels.seq != expected {
            return Err(PseudolabelError::Internal(format!(
                "labels of frame {} arrived for frame {expected}",
                labels.seq
            )));
        }
        let fl = match labels.result {
            Ok(fl) => fl,
            Err(reason) => {
                self.report.skipped.push(SkippedFrame {
                    topic,
                    log_time_ns: log_time,
                    reason: reason.to_string(),
                });
                return Ok(());
            }
        };
        let f = &fl.frame;
        let channels = self.channels_for(&f.topic, f.family)?;
        // In the order of `frame_suffixes`: label, colour, maps, sources (views only when
        // the run writes them).
        let label_out = self.settings.label_format.out();
        let view_out = self.settings.view_format.out(self.settings.view_quality);
        let mono = |data: &[u8]| encode_image(f.family, &image_message(f, 1, data, label_out));
        // A view's overlay is drawn only when the run writes views.
        let view = |overlay: &dyn Fn() -> Vec<u8>, messages: &mut Vec<Vec<u8>>| {
            if let Some(how) = view_out {
                messages.push(encode_image(
                    f.family,
                    &image_message(f, 3, &overlay(), how),
                ));
            }
        };
        let mut messages = vec![mono(&fl.fused)];
        view(
            &|| ghlog_labels::overlay::fused_overlay(&f.rgb, &fl.fused, &fl.sources),
            &mut messages,
        );
        if let Some(d) = &fl.distribution {
            messages.push(encode_image(f.family, &distribution_message(f, d)));
        }
        if let Some(maps) = &fl.maps {
            messages.push(mono(&maps.agreement));
            view(
                &|| {
                    ghlog_labels::overlay::agreement_overlay(
                        &f.rgb,
                        &maps.agreement,
                        self.sources.len(),
                    )
                },
                &mut messages,
            );
            messages.push(mono(&maps.confidence));
        }
        if self.settings.keep_sources {
            for p in &fl.sources {
                messages.push(mono(p));
                view(&|| ghlog_labels::overlay::overlay(&f.rgb, p), &mut messages);
            }
        }
        for (&channel_id, data) in channels.iter().zip(&messages) {
            let header = MessageHeader {
                channel_id,
                sequence: f.seq as u32,
                log_time: f.log_time,
                publish_time: f.publish_time,
            };
            self.out.write(&header, data)?;
        }
        self.count_labels(&f.topic, &fl.fused);
        let preds: Vec<&[u8]> = fl.sources.iter().map(Vec::as_slice).collect();
        let n_targets = self.report.pixel_counts.len().saturating_sub(1);
        self.report.agreement_counts.add(&preds, n_targets);
        if let Some(toll) = &fl.survival {
            let total = &mut self.report.survival_counts;
            total.resize(toll.len(), (0, 0));
            for (t, (before, kept)) in total.iter_mut().zip(toll) {
                t.0 += before;
                t.1 += kept;
            }
        }
        if let Some(dir) = &self.settings.export {
            let line = export_frame(dir, f, &fl.fused)?;
            self.report.exported.push(line);
        }
        self.report.pace.frame();
        Ok(())
    }

    /// The label channels of a camera topic (one per suffix), created at its first labelled
    /// frame.
    fn channels_for(&mut self, topic: &str, family: Family) -> Result<Vec<u16>, PseudolabelError> {
        if let Some(ids) = self.channels.get(topic) {
            return Ok(ids.clone());
        }
        let base = label_base(topic).to_string();
        let mut ids = Vec::with_capacity(self.suffixes.len());
        let view_kind = self
            .settings
            .view_format
            .out(self.settings.view_quality)
            .map(|o| o.kind());
        let label_kind = self.settings.label_format.out().kind();
        for sfx in &self.suffixes {
            let kind = if sfx.ends_with("/color") {
                view_kind.unwrap_or(label_kind)
            } else if sfx.ends_with(crate::topics::DISTRIBUTION) {
                crate::stages::ImageOut::Raw.kind()
            } else {
                label_kind
            };
            ids.push(
                self.out
                    .add_image_channel(&format!("{base}{sfx}"), family, kind)?,
            );
        }
        self.channels.insert(topic.to_string(), ids.clone());
        Ok(ids)
    }

    /// Counts a frame's fused labels per target class (then unlabelled) and the frame.
    fn count_labels(&mut self, topic: &str, fused: &[u8]) {
        let n = self.report.pixel_counts.len() - 1;
        for &l in fused {
            if let Some(count) = self.report.pixel_counts.get_mut(usize::from(l).min(n)) {
                *count += 1;
            }
        }
        *self.report.frames.entry(topic.to_string()).or_default() += 1;
        if let Some(p) = self.progress {
            p.tick();
        }
    }

    /// Whether the killed run labelled the frame of `topic` at `log_time` that takes place
    /// `seq`: then its labels are queued at that place (written from its partial output, not
    /// run through the models again) and `seq` moves on.
    fn resume(&mut self, seq: &mut u64, topic: &str, log_time: u64, family: Family) -> bool {
        let key = (label_base(topic).to_string(), log_time, *seq as u32);
        if !self.cache.keys.contains(&key) {
            return false;
        }
        let marker = CachedFrame {
            family: Some(family),
            ..CachedFrame::default()
        };
        self.waiting
            .push_back((*seq, topic.to_string(), log_time, Some(marker)));
        *seq += 1;
        true
    }

    /// Writes a frame's label messages as a killed run wrote them, and counts them.
    fn write_cached(
        &mut self,
        seq: u64,
        topic: &str,
        log_time: u64,
        c: CachedFrame,
    ) -> Result<(), PseudolabelError> {
        let family = c
            .family
            .ok_or_else(|| PseudolabelError::Internal("cached frame without family".into()))?;
        let channels = self.channels_for(topic, family)?;
        for (&channel_id, data) in channels.iter().zip(&c.messages) {
            let header = MessageHeader {
                channel_id,
                sequence: seq as u32,
                log_time,
                publish_time: c.publish_time,
            };
            self.out
                .write(&header, data.as_deref().unwrap_or_default())?;
        }
        let label = c.messages.first().cloned().flatten().unwrap_or_default();
        let schema = ImageSchema {
            family,
            kind: self.settings.label_format.out().kind(),
        };
        let ids = decode_image(schema, &label)
            .map_err(|e| e.to_string())
            .and_then(|msg| {
                ghlog_mcap::label_msg::decode_label_message(&msg, self.settings.limits)
                    .map_err(|e| e.to_string())
            })
            .map_err(|e| PseudolabelError::Internal(format!("resumed label message: {e}")))?;
        self.count_labels(topic, &ids.ids);
        self.report.resumed_frames += 1;
        Ok(())
    }
}

/// Copies every record of the input, sends the messages of the `labelled` camera topics to
/// the decoder, and has `w` write their labels.
pub(crate) fn copy_and_label(
    reader: &mut RecordReader,
    dec_tx: SyncSender<ToDecode>,
    labelled: &std::collections::BTreeSet<String>,
    w: &mut LabelWriter<'_>,
) -> Result<(), PseudolabelError> {
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut cameras: HashMap<u16, (String, ImageSchema)> = HashMap::new();
    let mut seq = 0u64;
    // One camera: its frames' places in the output are their order, whether taken as read or
    // as decoded, so a resumed frame need not be decoded to be placed (below).
    let lone_camera = labelled.len() == 1;
    let mut dec_tx = Some(dec_tx);
    let mut frames: FrameStream<VideoTag> =
        FrameStream::new(w.settings.video_threads, w.settings.limits);
    loop {
        // Keep the pipeline full, but write labels as soon as the oldest frame's are ready.
        while w.waiting.len() >= IN_FLIGHT {
            w.write_oldest()?;
        }
        let Some(event) = reader.next_record()? else {
            break;
        };
        let record = match event {
            RecordEvent::Record(r) => r,
            RecordEvent::Truncated(at) => {
                w.report.truncated_at = Some(at);
                break;
            }
            RecordEvent::Damaged(reason) => {
                w.report.damaged = Some(reason);
                continue;
            }
        };
        match &record {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name.clone(), header.encoding.clone()));
            }
            Record::Channel(c) => {
                let schema = schemas
                    .get(&c.schema_id)
                    .and_then(|(n, e)| classify(&c.message_encoding, n, e));
                // A label topic of an earlier run (in ghlog's own output) is not a camera,
                // unless `--topic` names it; nor may this run's labels go to a topic the input
                // already has.
                if w.labels_clash(&c.topic) {
                    return Err(PseudolabelError::LabelsExist(c.topic.clone()));
                }
                w.input_topics.insert(c.topic.clone());
                // The cameras were chosen before the run (`crate::cameras`).
                if let Some(s) = schema.filter(|_| labelled.contains(&c.topic)) {
                    let label = format!("{}/{}", label_base(&c.topic), w.settings.label_name);
                    if w.input_topics.contains(&label) {
                        return Err(PseudolabelError::LabelsExist(label));
                    }
                    w.camera_bases.insert(label_base(&c.topic).to_string());
                    cameras.insert(c.id, (c.topic.clone(), s));
                }
            }
            _ => {}
        }
        w.out.copy(&record)?;
        if let Record::Message { header, data } = record {
            if let Some((topic, schema)) = cameras.get(&header.channel_id) {
                // Every camera message is judged as it is read, in log order (the order the
                // selection counts in; a decoder gives B-frames in another).
                let taken = w.selector.as_mut().is_none_or(|s| {
                    s.judge(topic, header.log_time) == ghlog_mcap::select::Verdict::Keep
                });
                // A video topic: every message to its decoder, in log order; a frame left out
                // is decoded only as the reference of one taken.
                if let Some(m) = ghlog_frames::video_message(*schema, &data) {
                    if !taken {
                        w.report.unselected_frames += 1;
                        let events = frames.skip(topic, &m.payload);
                        if !video_frames(events, w, &dec_tx, &mut seq)? {
                            break;
                        }
                        continue;
                    }
                    let family = w.settings.encoding.unwrap_or(schema.family);
                    // Resumed: a frame the killed run labelled, at the place it had there, is
                    // held, not decoded, while no frame of the camera is in its decoder; so
                    // decoding starts at the keyframe before the first frame left to label
                    // (held messages are decoded as references once a frame needs them).
                    if lone_camera
                        && frames.pending() == 0
                        && w.resume(&mut seq, topic, header.log_time, family)
                    {
                        // Nothing wanted is in the decoder: what holding it gives is no frame.
                        let events = frames.skip(topic, &m.payload);
                        if !video_frames(events, w, &dec_tx, &mut seq)? {
                            break;
                        }
                        continue;
                    }
                    let tag = VideoTag {
                        topic: topic.clone(),
                        family,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        stamp: m.stamp,
                        frame_id: m.frame_id.to_string(),
                    };
                    let events = frames.push(topic, tag, &m.payload);
                    if !video_frames(events, w, &dec_tx, &mut seq)? {
                        break;
                    }
                    continue;
                }
                if !taken {
                    // Copied above, unchanged; no labels.
                    w.report.unselected_frames += 1;
                    continue;
                }
                let family = w.settings.encoding.unwrap_or(schema.family);
                // Done by the killed run: its labels are written at the same place.
                if w.resume(&mut seq, topic, header.log_time, family) {
                    continue;
                }
                let msg = ToDecode::Message {
                    seq,
                    topic: topic.clone(),
                    family,
                    schema: *schema,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                };
                if let Some(tx) = &dec_tx {
                    if tx.send(msg).is_err() {
                        break;
                    }
                }
                // Its labels are written once IN_FLIGHT later frames are queued (or at the
                // end): a fixed place whatever the threads' timing.
                w.waiting
                    .push_back((seq, topic.clone(), header.log_time, None));
                seq += 1;
            }
        }
    }
    let events = frames.finish();
    video_frames(events, w, &dec_tx, &mut seq)?;
    dec_tx.take();
    while !w.waiting.is_empty() {
        w.write_oldest()?;
    }
    Ok(())
}

/// What the writer keeps of a video message until its topic's decoder gives its frame.
pub(crate) struct VideoTag {
    topic: String,
    family: Family,
    log_time: u64,
    publish_time: u64,
    stamp: ghlog_mcap::image_msg::Stamp,
    frame_id: String,
}

/// Sends the frames a video decoder gave through the pipeline (those the selection takes),
/// and reports those it could not give. `false` when the pipeline has stopped.
fn video_frames(
    events: Vec<FrameEvent<VideoTag>>,
    w: &mut LabelWriter<'_>,
    dec_tx: &Option<SyncSender<ToDecode>>,
    seq: &mut u64,
) -> Result<bool, PseudolabelError> {
    for event in events {
        let (tag, image) = match event {
            FrameEvent::Frame { tag, image } => (tag, image),
            FrameEvent::BeforeKeyframe { tag } => {
                *w.report.before_first_keyframe.entry(tag.topic).or_default() += 1;
                continue;
            }
            FrameEvent::Skipped { tag, reason } => {
                w.report.skipped.push(SkippedFrame {
                    topic: tag.topic,
                    log_time_ns: tag.log_time,
                    reason: reason.to_string(),
                });
                continue;
            }
        };
        // Taken: its message was judged as it was read.
        if w.resume(seq, &tag.topic, tag.log_time, tag.family) {
            continue;
        }
        let (width, height) = (image.width(), image.height());
        let frame = Frame {
            seq: *seq,
            topic: tag.topic.clone(),
            family: tag.family,
            log_time: tag.log_time,
            publish_time: tag.publish_time,
            stamp: tag.stamp,
            frame_id: tag.frame_id,
            width,
            height,
            rgb: crate::stages::rgb8(image),
        };
        while w.waiting.len() >= IN_FLIGHT {
            w.write_oldest()?;
        }
        if let Some(tx) = dec_tx {
            if tx.send(ToDecode::Decoded(frame)).is_err() {
                return Ok(false);
            }
        }
        w.waiting.push_back((*seq, tag.topic, tag.log_time, None));
        *seq += 1;
    }
    Ok(true)
}
