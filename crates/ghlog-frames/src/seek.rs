//! Where the decoding of video topics must begin for frames from a given log time on: at the
//! last keyframe before it (the one before that where it is an open H.265 CRA, whose leading
//! pictures refer past it), found through the MCAP index (windows read back from the start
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
/// keyframe before `start` (for an open one, the keyframe before it too): `start` itself when
/// no video topic does, the logs' first time when some topic has no such keyframe before
/// `start` (or a file has no index to read windows through).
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
        // Per topic, the keyframes of the window, each with whether it is open.
        let mut keyframes: BTreeMap<String, Vec<(u64, bool)>> = BTreeMap::new();
        for ev in set.read(&filter)? {
            let ReadEvent::Message(m) = ev? else {
                continue;
            };
            let Some(msg) = channel_schema(&m.channel).and_then(|s| video_message(s, &m.data))
            else {
                continue;
            };
            if let Some((Some(codec), unit)) = video_unit(&msg.payload) {
                if codec.is_keyframe(unit) {
                    keyframes
                        .entry(m.channel.topic.clone())
                        .or_default()
                        .push((m.log_time, codec.is_open_keyframe(unit)));
                }
            }
        }
        // The last keyframe before the start, or the one before it where the last is open:
        // its leading pictures may be at the start, and refer to the pictures before it.
        let starts: Vec<u64> = keyframes
            .values()
            .filter_map(|k| match k.as_slice() {
                [.., (t, false)] => Some(*t),
                [.., (t, _), (_, true)] => Some(*t),
                _ => None,
            })
            .collect();
        if starts.len() == video.len() {
            return Ok(starts.into_iter().min().unwrap_or(start));
        }
        if from == log_start {
            return Ok(log_start);
        }
        window = window.saturating_mul(4);
    }
}
