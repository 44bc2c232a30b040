//! The topics ghlog writes labels on: a camera's label base and the label topics under it, so
//! that a label topic is never taken for a camera.

/// Label-channel topic base for a camera topic: `/camera/image_raw/compressed` ->
/// `/camera/image_raw` (the labels go to `<base>/pseudolabel`, `<base>/segmentation`, ...).
pub fn label_base(topic: &str) -> &str {
    topic.strip_suffix("/compressed").unwrap_or(topic)
}

/// The last part of the topic of a labels' soft targets (`<base>/pseudolabel/distribution`,
/// with soft fusion).
pub const DISTRIBUTION: &str = "distribution";

/// Whether a topic is one ghlog writes labels on (`<base>/pseudolabel`, `<base>/segmentation`,
/// their `/color` overlays, their doubt maps `/agreement`, `/agreement/color`, `/confidence`,
/// the soft targets `/distribution`, `<base>/source/<name>` and its `/color` overlay): such an
/// image topic is not a camera.
pub fn is_label_topic(topic: &str) -> bool {
    let t = topic.strip_suffix("/color").unwrap_or(topic);
    let t = t
        .strip_suffix("/agreement")
        .or_else(|| topic.strip_suffix("/confidence"))
        .or_else(|| topic.strip_suffix("/distribution"))
        .unwrap_or(t);
    t.ends_with("/pseudolabel")
        || t.ends_with("/segmentation")
        || t.rsplit_once("/source/")
            .is_some_and(|(_, n)| !n.contains('/'))
}

/// What one of ghlog's own topics holds, in a user's words (`None` for any other topic).
pub fn describe_label_topic(topic: &str) -> Option<&'static str> {
    if !is_label_topic(topic) {
        return None;
    }
    let source = topic
        .strip_suffix("/color")
        .unwrap_or(topic)
        .rsplit_once("/source/")
        .is_some_and(|(_, n)| !n.contains('/'));
    Some(if topic.ends_with("/agreement/color") {
        "ghlog's doubt map over the frame (how many sources agree), a colour view"
    } else if topic.ends_with("/agreement") {
        "ghlog's doubt map: how many sources agree, per pixel"
    } else if topic.ends_with("/confidence") {
        "ghlog's doubt map: the fused confidence, per pixel (0-255)"
    } else if topic.ends_with("/distribution") {
        "ghlog's soft targets: the fused class distribution, per pixel (0-255 a class)"
    } else if source && topic.ends_with("/color") {
        "a source model's labels over the frame, a colour view"
    } else if source {
        "a source model's labels (target class ids)"
    } else if topic.ends_with("/color") {
        "ghlog's labels over the frame, a colour view"
    } else {
        "ghlog's labels (target class ids, 255 unlabelled)"
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ghlogs_own_topics_are_described_as_what_they_hold() {
        let d = |t| describe_label_topic(t).unwrap_or("-");
        assert!(d("/cam/pseudolabel").starts_with("ghlog's labels (target class ids"));
        assert!(d("/cam/segmentation").starts_with("ghlog's labels (target class ids"));
        assert!(d("/cam/pseudolabel/color").contains("colour view"));
        assert!(d("/cam/pseudolabel/agreement").contains("how many sources agree"));
        assert!(d("/cam/pseudolabel/confidence").contains("fused confidence"));
        assert!(d("/cam/pseudolabel/distribution").starts_with("ghlog's soft targets"));
        assert!(d("/cam/source/camvid").starts_with("a source model's labels"));
        assert!(d("/cam/source/camvid/color").contains("source model's labels over"));
        assert_eq!(describe_label_topic("/cam/image_raw"), None);
    }

    #[test]
    fn label_topics_are_every_topic_ghlog_writes_and_no_camera() {
        for t in [
            "/cam/pseudolabel",
            "/cam/pseudolabel/color",
            "/cam/pseudolabel/agreement",
            "/cam/pseudolabel/agreement/color",
            "/cam/pseudolabel/confidence",
            "/cam/pseudolabel/distribution",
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
