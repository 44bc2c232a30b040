//! The topics a labelled camera frame gets, in the order its messages are written: the one list
//! the writer writes by and a resumed run reads a killed run's output back by.

use ghlog_infer::config::Source;

use crate::settings::PseudolabelSettings;

pub(crate) use ghlog_labels::topic::DISTRIBUTION;

/// The topic suffixes of a frame's label messages (appended to the camera's label base):
/// `/<name>`, `/<name>/color`; with soft fusion `/<name>/distribution` (the soft targets,
/// always raw `8UC<classes>`); with maps `/<name>/agreement`, `/<name>/agreement/color`,
/// `/<name>/confidence`; with `keep_sources` `/source/<source>` and its overlay
/// `/source/<source>/color` for each source; the `/color` views only when the run writes
/// them.
pub(crate) fn frame_suffixes(settings: &PseudolabelSettings, sources: &[Source]) -> Vec<String> {
    let name = &settings.label_name;
    let mut out = vec![format!("/{name}"), format!("/{name}/color")];
    if settings.fusion == ghlog_fuse::Fusion::Soft {
        out.push(format!("/{name}/{DISTRIBUTION}"));
    }
    if settings.maps {
        for map in ["agreement", "agreement/color", "confidence"] {
            out.push(format!("/{name}/{map}"));
        }
    }
    if settings.keep_sources {
        for s in sources {
            out.push(format!("/source/{}", s.name));
            out.push(format!("/source/{}/color", s.name));
        }
    }
    if settings.view_format.out(settings.view_quality).is_none() {
        out.retain(|t| !t.ends_with("/color"));
    }
    out
}

/// A topic's label base and the place of its suffix in `suffixes` (the longest that fits), or
/// `None` for a topic that is no frame's.
pub(crate) fn split_topic<'t>(topic: &'t str, suffixes: &[String]) -> Option<(&'t str, usize)> {
    suffixes
        .iter()
        .enumerate()
        .filter_map(|(i, sfx)| {
            topic
                .strip_suffix(sfx.as_str())
                .map(|base| (base, i, sfx.len()))
        })
        .max_by_key(|&(_, _, len)| len)
        .map(|(base, i, _)| (base, i))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_longest_suffix_names_the_slot() {
        let sfx: Vec<String> = [
            "/pseudolabel",
            "/pseudolabel/color",
            "/pseudolabel/agreement",
            "/pseudolabel/agreement/color",
            "/pseudolabel/confidence",
            "/source/a",
            "/source/a/color",
        ]
        .map(String::from)
        .to_vec();
        assert_eq!(split_topic("/cam/pseudolabel", &sfx), Some(("/cam", 0)));
        assert_eq!(
            split_topic("/cam/pseudolabel/color", &sfx),
            Some(("/cam", 1))
        );
        assert_eq!(
            split_topic("/cam/pseudolabel/agreement/color", &sfx),
            Some(("/cam", 3))
        );
        assert_eq!(split_topic("/cam/source/a", &sfx), Some(("/cam", 5)));
        assert_eq!(split_topic("/cam/source/a/color", &sfx), Some(("/cam", 6)));
        assert_eq!(split_topic("/cam/source/b", &sfx), None);
        assert_eq!(split_topic("/cam/image_raw", &sfx), None);
    }
}
