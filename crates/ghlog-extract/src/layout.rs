//! `ghlog layout`: a Foxglove layout for the topics a log really has. Per camera (an image
//! topic that is no label topic), an image panel for the camera and one for each label view
//! ghlog wrote beside it, in this order: the pseudo-label overlay, the raw pseudo-labels (turbo
//! colour map over the class ids), the agreement view, the confidence (turbo over 0-255), the
//! segmentation overlay, the raw segmentation, then each source's prediction (its overlay where
//! the log has one). Per camera the
//! overlay and the camera are stacked on the left and the other views on the right; cameras sit
//! side by side.

use std::collections::BTreeSet;
use std::path::Path;

use ghlog_labels::topic::{is_label_topic, label_base};
use ghlog_mcap::image_msg::classify;
use ghlog_mcap::read::LogSet;
use ghlog_mcap::read::{RecordEvent, RecordReader};
use mcap::records::Record;

/// Why no layout could be made.
#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    /// The log cannot be read.
    #[error(transparent)]
    Read(#[from] ghlog_mcap::ReadError),
    /// No camera.
    #[error("`{}` has no image topic to show", .0.display())]
    NoImageTopic(std::path::PathBuf),
}

/// The image topics of a log: from its summary, else from a scan of its channel records.
fn image_topics(path: &Path) -> Result<BTreeSet<String>, LayoutError> {
    let set = LogSet::open(&[path.to_path_buf()])?;
    let image = |enc: &str, schema: Option<(&str, &str)>| {
        schema.is_some_and(|(n, e)| classify(enc, n, e).is_some())
    };
    if set.all_summarized() {
        return Ok(set
            .summary_channels()
            .into_iter()
            .filter(|(_, c)| {
                image(
                    &c.message_encoding,
                    c.schema
                        .as_ref()
                        .map(|s| (s.name.as_str(), s.encoding.as_str())),
                )
            })
            .map(|(_, c)| c.topic.clone())
            .collect());
    }
    let mut reader = RecordReader::open(path)?;
    let mut schemas = std::collections::HashMap::new();
    let mut out = BTreeSet::new();
    while let Some(ev) = reader.next_record()? {
        match ev {
            RecordEvent::Record(Record::Schema { header, .. }) => {
                schemas.insert(header.id, (header.name.clone(), header.encoding.clone()));
            }
            RecordEvent::Record(Record::Channel(c)) => {
                let s = schemas.get(&c.schema_id);
                if image(
                    &c.message_encoding,
                    s.map(|(n, e)| (n.as_str(), e.as_str())),
                ) {
                    out.insert(c.topic.clone());
                }
            }
            RecordEvent::Truncated(_) => break,
            _ => {}
        }
    }
    Ok(out)
}

/// One image panel: its id and its config.
fn panel(id: String, topic: &str, colour_map: Option<u32>) -> (String, serde_json::Value) {
    let mode = match colour_map {
        None => serde_json::json!({ "imageTopic": topic }),
        Some(max) => serde_json::json!({
            "imageTopic": topic,
            "colorMode": "colormap",
            "colorMap": "turbo",
            "minValue": 0,
            "maxValue": max,
        }),
    };
    (
        id,
        serde_json::json!({ "imageMode": mode, "cameraState": {} }),
    )
}

/// Panels split evenly, `direction` `row` or `column`, as Foxglove's nested binary splits.
fn split(ids: &[String], direction: &str) -> serde_json::Value {
    match ids {
        [] => serde_json::Value::Null,
        [one] => one.clone().into(),
        [first, second @ ..] => {
            serde_json::json!({
                "first": first,
                "second": split(second, direction),
                "direction": direction,
                "splitPercentage": 100.0 / ids.len() as f64,
            })
        }
    }
}

/// The layout of `path` (Foxglove's layout JSON).
pub fn layout(path: &Path, classes: usize) -> Result<serde_json::Value, LayoutError> {
    let topics = image_topics(path)?;
    let cameras: Vec<&String> = topics.iter().filter(|t| !is_label_topic(t)).collect();
    if cameras.is_empty() {
        return Err(LayoutError::NoImageTopic(path.to_path_buf()));
    }
    let mut config = serde_json::Map::new();
    let mut columns = Vec::new();
    let class_max = classes.max(1) as u32;
    for (k, cam) in cameras.iter().enumerate() {
        let base = label_base(cam);
        let views: Vec<(String, Option<u32>)> = [
            ("/pseudolabel/color", None),
            ("/pseudolabel", Some(class_max)),
            ("/pseudolabel/agreement/color", None),
            ("/pseudolabel/confidence", Some(255)),
            ("/segmentation/color", None),
            ("/segmentation", Some(class_max)),
        ]
        .iter()
        .map(|(sfx, map)| (format!("{base}{sfx}"), *map))
        .chain(topics.iter().filter_map(|t| {
            let name = t.strip_prefix(&format!("{base}/source/"))?;
            if name.contains('/') {
                return None;
            }
            // A source's overlay where the log has it, else its raw labels.
            let colour = format!("{t}/color");
            Some(if topics.contains(&colour) {
                (colour, None)
            } else {
                (t.clone(), Some(class_max))
            })
        }))
        .filter(|(t, _)| topics.contains(t))
        .collect();
        let mut ids = Vec::new();
        let shown = std::iter::once(((*cam).clone(), None)).chain(views);
        // The overlay, where there is one, on top; the camera next.
        let mut shown: Vec<(String, Option<u32>)> = shown.collect();
        if shown
            .get(1)
            .is_some_and(|(t, _)| t.ends_with("/pseudolabel/color"))
        {
            shown.swap(0, 1);
        }
        for (i, (topic, map)) in shown.iter().enumerate() {
            let (id, cfg) = panel(format!("Image!c{k}p{i}"), topic, *map);
            config.insert(id.clone(), cfg);
            ids.push(id);
        }
        // The overlay and the camera on the left, the other views stacked on the right.
        let (left, right) = ids.split_at(ids.len().min(2));
        columns.push(if right.is_empty() {
            split(left, "column")
        } else {
            serde_json::json!({
                "first": split(left, "column"),
                "second": split(right, "column"),
                "direction": "row",
                "splitPercentage": 50.0,
            })
        });
    }
    let layout = if columns.len() == 1 {
        columns.remove(0)
    } else {
        // Cameras side by side: nested row splits of the columns.
        let mut it = columns.into_iter().rev();
        let mut tree = it.next().unwrap_or_default();
        let mut n = 1usize;
        for col in it {
            n += 1;
            tree = serde_json::json!({
                "first": col,
                "second": tree,
                "direction": "row",
                "splitPercentage": 100.0 / n as f64,
            });
        }
        tree
    };
    Ok(serde_json::json!({
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": { "speed": 1 },
        "layout": layout,
    }))
}
