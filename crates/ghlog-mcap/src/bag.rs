//! rosbag2 bag directories (what `ros2 bag record` writes): a `metadata.yaml` and the bag's
//! files, one recording split into several. What is read of an input bag's `metadata.yaml` is
//! [`crate::bag_dir`]'s; an output bag gets its own `metadata.yaml`, made here from the input's
//! with the output's topics, counts, times and files, so that `ros2 bag info` and `rosbags`
//! read it.

use std::path::{Path, PathBuf};

use serde_yaml::{Mapping, Value};

use crate::read::LogFile;
use crate::ReadError;

use crate::bag_dir::at;
pub use crate::bag_dir::{bag_of, is_bag, listed_files, payloads_of, Payloads, METADATA_YAML};

/// Why an output bag's `metadata.yaml` could not be written.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// An output file could not be read back.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The description could not be serialised.
    #[error("cannot write `{path}`")]
    Yaml {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: serde_yaml::Error,
    },
    /// The description could not be written.
    #[error(transparent)]
    Write(#[from] ghlog_output::OutputError),
}

fn ns(v: u64) -> Value {
    Value::Number(v.into())
}

fn map(pairs: Vec<(&str, Value)>) -> Value {
    let mut m = Mapping::new();
    for (k, v) in pairs {
        m.insert(Value::String(k.into()), v);
    }
    Value::Mapping(m)
}

/// Writes `out_dir/metadata.yaml` for the bag files `files` (in `out_dir`, in order), from the
/// input bag's `metadata.yaml` (its version, ROS distribution, QoS of the copied topics and
/// anything else kept; counts, times, topics and files replaced by the output's own).
pub fn write_metadata(input_bag: &Path, out_dir: &Path, files: &[PathBuf]) -> Result<(), BagError> {
    let mut doc = std::fs::read_to_string(input_bag.join(METADATA_YAML))
        .ok()
        .and_then(|t| serde_yaml::from_str::<Value>(&t).ok())
        .filter(|d| at(d, &["rosbag2_bagfile_information"]).is_some_and(Value::is_mapping))
        .unwrap_or_else(|| {
            map(vec![(
                "rosbag2_bagfile_information",
                map(vec![("version", ns(5))]),
            )])
        });
    // The input's topic entries, for their QoS and type hashes.
    let old_topics: Vec<Value> = at(
        &doc,
        &["rosbag2_bagfile_information", "topics_with_message_count"],
    )
    .and_then(Value::as_sequence)
    .cloned()
    .unwrap_or_default();
    let mut topics: std::collections::BTreeMap<String, (String, String, u64)> = Default::default();
    let mut file_entries = Vec::new();
    let (mut start, mut end, mut total) = (u64::MAX, 0u64, 0u64);
    for f in files {
        let log = LogFile::open(f)?;
        let (mut f_start, mut f_end, mut f_count) = (u64::MAX, 0u64, 0u64);
        if let Some(summary) = log.summary() {
            if let Some(stats) = &summary.stats {
                f_count = stats.message_count;
                if f_count > 0 {
                    f_start = stats.message_start_time;
                    f_end = stats.message_end_time;
                }
                for c in summary.channels.values() {
                    let n = stats
                        .channel_message_counts
                        .get(&c.id)
                        .copied()
                        .unwrap_or(0);
                    let ty = c
                        .schema
                        .as_ref()
                        .map(|s| s.name.clone())
                        .unwrap_or_default();
                    let e = topics.entry(c.topic.clone()).or_insert((
                        ty,
                        c.message_encoding.clone(),
                        0,
                    ));
                    e.2 += n;
                }
            }
        }
        if f_count > 0 {
            start = start.min(f_start);
            end = end.max(f_end);
        }
        total += f_count;
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        file_entries.push((name, f_start, f_end, f_count));
    }
    let start = if start == u64::MAX { 0 } else { start };
    let info = doc
        .get_mut("rosbag2_bagfile_information")
        .and_then(Value::as_mapping_mut)
        .unwrap_or_else(|| unreachable!("checked to be a mapping above"));
    let set = |info: &mut Mapping, k: &str, v: Value| {
        info.insert(Value::String(k.into()), v);
    };
    set(info, "storage_identifier", Value::String("mcap".into()));
    set(
        info,
        "starting_time",
        map(vec![("nanoseconds_since_epoch", ns(start))]),
    );
    set(
        info,
        "duration",
        map(vec![("nanoseconds", ns(end.saturating_sub(start)))]),
    );
    set(info, "message_count", ns(total));
    let topic_entries = topics
        .into_iter()
        .map(|(name, (ty, encoding, count))| {
            let old = old_topics.iter().find(|t| {
                at(t, &["topic_metadata", "name"]).and_then(Value::as_str) == Some(name.as_str())
            });
            let metadata = match old {
                Some(t) => at(t, &["topic_metadata"]).cloned().unwrap_or_default(),
                None => {
                    // A new topic's type hash (rosbag2 version 8 on) as an input topic of its
                    // type has it.
                    let hash = old_topics
                        .iter()
                        .find(|t| {
                            at(t, &["topic_metadata", "type"]).and_then(Value::as_str)
                                == Some(ty.as_str())
                        })
                        .and_then(|t| at(t, &["topic_metadata", "type_description_hash"])?.as_str())
                        .unwrap_or_default()
                        .to_string();
                    map(vec![
                        ("name", Value::String(name)),
                        ("type", Value::String(ty)),
                        ("serialization_format", Value::String(encoding)),
                        ("offered_qos_profiles", Value::String(String::new())),
                        ("type_description_hash", Value::String(hash)),
                    ])
                }
            };
            map(vec![
                ("topic_metadata", metadata),
                ("message_count", ns(count)),
            ])
        })
        .collect();
    set(
        info,
        "topics_with_message_count",
        Value::Sequence(topic_entries),
    );
    set(info, "compression_format", Value::String(String::new()));
    set(info, "compression_mode", Value::String(String::new()));
    set(
        info,
        "relative_file_paths",
        Value::Sequence(
            file_entries
                .iter()
                .map(|e| Value::String(e.0.clone()))
                .collect(),
        ),
    );
    let entries = file_entries
        .into_iter()
        .map(|(name, s, e, n)| {
            let s = if s == u64::MAX { 0 } else { s };
            map(vec![
                ("path", Value::String(name)),
                (
                    "starting_time",
                    map(vec![("nanoseconds_since_epoch", ns(s))]),
                ),
                (
                    "duration",
                    map(vec![("nanoseconds", ns(e.saturating_sub(s)))]),
                ),
                ("message_count", ns(n)),
            ])
        })
        .collect();
    set(info, "files", Value::Sequence(entries));
    let path = out_dir.join(METADATA_YAML);
    let text = serde_yaml::to_string(&doc).map_err(|source| BagError::Yaml {
        path: path.clone(),
        source,
    })?;
    Ok(ghlog_output::write_file(&path, text.as_bytes(), true)?)
}
