//! Where the decoding of video topics must begin for frames from a given log time on: at the
//! last keyframe before it, found through the MCAP index (windows read back from the start
//! time, each only the chunks it overlaps), not by reading the log from its beginning.

use std::collections::{BTreeMap, BTreeSet};

use ghlog_mcap::image_msg::{channel_schema, ImageKind};
use ghlog_mcap::read::{ChannelPredicate, LogSet, ReadEvent, ReadFilter};
use ghlog_mcap::ReadError;

use crate::{video_message, video_unit};

/// The first window read back from the start, in nanoseconds; each next one is four times
/// as long (a keyframe interval of 10 s is found in the third read).
const FIRST_WINDOW_NS: u64 = 1_000_000_000;

/// The log time from which to read so that every video topic that `selected` picks has its
/// keyframe before `start`: `start` itself when no video topic does, the logs' first time when
/// some topic has no keyframe before `start` (or a file has no index to read windows through).
pub fn decode_from(
    set: &LogSet,
    selected: &ChannelPredicate,
    start: u64,
) -> Result<u64, ReadError> {
    let log_start = set.start_time()?.unwrap_or(0);
    if start <= log_start {
        return Ok(start);
    }
    if !set.all_summarized() {
        return Ok(log_start);
    }
    let video: BTreeSet<String> = set
        .summary_channels()
        .into_iter()
        .filter(|(_, c)| {
            selected(c) && channel_schema(c).is_some_and(|s| s.kind == ImageKind::Video)
        })
        .map(|(_, c)| c.topic.clone())
        .collect();
    if video.is_empty() {
        return Ok(start);
    }
    let mut window = FIRST_WINDOW_NS;
    loop {
        let from = start.saturating_sub(window).max(log_start);
        let wanted = video.clone();
        let filter = ReadFilter {
            channels: Some(std::sync::Arc::new(move |c: &mcap::Channel<'_>| {
                wanted.contains(&c.topic)
            })),
            start_ns: Some(from),
            end_ns: Some(start.saturating_sub(1)),
        };
        // Per topic, the last keyframe of the window.
        let mut keyframes: BTreeMap<String, u64> = BTreeMap::new();
        for ev in set.read(&filter)? {
            let ReadEvent::Message(m) = ev? else {
                continue;
            };
            let Some(msg) = channel_schema(&m.channel).and_then(|s| video_message(s, &m.data))
            else {
                continue;
            };
            let key = matches!(video_unit(&msg.payload), Some((Some(codec), unit)) if codec.is_keyframe(unit));
            if key {
                keyframes.insert(m.channel.topic.clone(), m.log_time);
            }
        }
        if keyframes.len() == video.len() {
            return Ok(keyframes.values().copied().min().unwrap_or(start));
        }
        if from == log_start {
            return Ok(log_start);
        }
        window = window.saturating_mul(4);
    }
}
