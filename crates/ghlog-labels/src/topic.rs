//! The topics ghlog writes labels on: a camera's label base and the label topics under it, so
//! that a label topic is never taken for a camera.

/// Label-channel topic base for a camera topic: `/camera/image_raw/compressed` ->
/// `/camera/image_raw` (the labels go to `<base>/pseudolabel`, `<base>/segmentation`, ...).
pub fn label_base(topic: &str) -> &str {
    topic.strip_suffix("/compressed").unwrap_or(topic)
}

/// Whether a topic is one ghlog writes labels on (`<base>/pseudolabel`, `<base>/segmentation`,
/// their `/color` overlays, their doubt maps `/agreement`, `/agreement/color`, `/confidence`,
/// `<base>/source/<name>` and its `/color` overlay): such an image topic is not a camera.
pub fn is_label_topic(topic: &str) -> bool {
    let t = topic.strip_suffix("/color").unwrap_or(topic);
    let t = t
        .strip_suffix("/agreement")
        .or_else(|| topic.strip_suffix("/confidence"))
        .unwrap_or(t);
    t.ends_with("/pseudolabel")
        || t.ends_with("/segmentation")
        || t.rsplit_once("/source/")
            .is_some_and(|(_, n)| !n.contains('/'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_topics_are_every_topic_ghlog_writes_and_no_camera() {
        for t in [
            "/cam/pseudolabel",
            "/cam/pseudolabel/color",
            "/cam/pseudolabel/agreement",
            "/cam/pseudolabel/agreement/color",
            "/cam/pseudolabel/confidence",
            "/cam/segmentation/confidence",
            "/cam/source/camvid",
            "/cam/source/camvid/color",
        ] {
            assert!(is_label_topic(t), "{t}");
        }
        for t in [
            "/cam/image_raw",
            "/cam/color",
            "/cam/confidence",
            "/cam/agreement/color",
            "/cam/source/a/b",
        ] {
            assert!(!is_label_topic(t), "{t}");
        }
    }
}
