//! Names of outputs.

/// A topic as a flat, safe file-name part, the one spelling of every output named for a
/// topic: extract's directories, the training samples (`<slug>_<log_time_ns>`):
/// `/camera/image_raw/compressed` becomes `camera_image_raw_compressed`; anything but ASCII
/// letters, digits, `-`, `_` and `.` becomes `_`, leading dots go (no `..`, no hidden
/// names), and an empty result is `root`.
pub fn topic_slug(topic: &str) -> String {
    let slug: String = topic
        .trim_matches('/')
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let slug = slug.trim_start_matches('.').to_string();
    if slug.is_empty() {
        "root".into()
    } else {
        slug
    }
}
