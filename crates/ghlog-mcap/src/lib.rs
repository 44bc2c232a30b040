//! MCAP input and output for ghlog: streaming reads of one or many logs as one timeline, and
//! decoders and encoders for the image messages of ROS 2, ROS 1 and Foxglove.
//!
//! The decoders work on bytes and never read past them: every length in a message is checked,
//! and a bad message is an error value, not a panic.
//!
//! ```
//! use ghlog_mcap::image_msg::{classify, decode_image, encode_image, Family, ImageMessage, ImagePayload, RawImage, Stamp};
//! use std::borrow::Cow;
//!
//! let msg = ImageMessage {
//!     stamp: Stamp { sec: 1, nsec: 0 },
//!     frame_id: Cow::Borrowed("camera"),
//!     payload: ImagePayload::Raw(RawImage {
//!         width: 1, height: 1, encoding: Cow::Borrowed("mono8"),
//!         is_bigendian: false, step: 1, data: Cow::Borrowed(&[42]),
//!     }),
//! };
//! let bytes = encode_image(Family::Ros2, &msg);
//! let schema = classify("cdr", "sensor_msgs/msg/Image", "ros2msg").unwrap();
//! assert_eq!(decode_image(schema, &bytes).unwrap(), msg);
//! ```
#![deny(missing_docs)]
// Every byte this crate reads comes from a log: no indexing that could panic (checked by
// `clippy::indexing_slicing`, denied in CI, and no `#[allow]` of it here).
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod bag;
pub mod bag_dir;
pub mod bag_record;
pub mod bounds;
pub mod foreign;
pub mod image_msg;
pub mod inputs;
pub mod label_msg;
pub mod limits;
pub mod progress;
pub mod protobuf;
pub mod read;
pub mod ros1_bag;
pub mod ros_wire;
pub mod scan;
pub mod schemas;
pub mod select;
pub mod sqlite_bag;
pub mod time;
pub mod write;

use std::path::PathBuf;

/// How a job failed, for an engine deciding what to do with it (`docs/fleet.md`): every
/// library error of ghlog says which it is (`failure()`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Failure {
    /// Retrying can help (I/O, a lost file system, an interrupted write).
    Retry,
    /// The input is bad (not MCAP, corrupt, no image topic, changed since the plan): retrying
    /// cannot help.
    BadInput,
    /// Anything else (a wrong models config, a missing runtime): not retried either.
    Error,
}

impl ReadError {
    /// How this failure should be treated.
    pub fn failure(&self) -> Failure {
        match self {
            ReadError::Open { .. } | ReadError::Io { .. } => Failure::Retry,
            _ => Failure::BadInput,
        }
    }
}

/// Why a message's bytes could not be read as an image.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// A field runs past the end of the message.
    #[error("`{field}` runs past the end of the message (at byte {offset})")]
    Truncated {
        /// The field being read.
        field: &'static str,
        /// Byte offset in the message.
        offset: usize,
    },
    /// A field holds a value that cannot be right.
    #[error("`{field}` at byte {offset}: {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// Byte offset in the message.
        offset: usize,
        /// What is wrong.
        reason: String,
    },
    /// Raw image data shorter than its rows.
    #[error("image data is {actual} bytes but {height} rows of step {step} need {expected} (claimed {width}x{height})")]
    DataTooShort {
        /// Claimed width.
        width: u32,
        /// Claimed height.
        height: u32,
        /// Claimed step.
        step: u32,
        /// `step * height`.
        expected: u64,
        /// Bytes present.
        actual: u64,
    },
    /// `step` smaller than one row of pixels.
    #[error("step {step} is smaller than a row of {width} `{encoding}` pixels ({row} bytes)")]
    StepTooSmall {
        /// Claimed step.
        step: u32,
        /// Claimed width.
        width: u32,
        /// The encoding.
        encoding: String,
        /// Bytes a row needs.
        row: u64,
    },
    /// A raw encoding ghlog does not convert.
    #[error(
        "raw encoding `{encoding}` is not one ghlog converts to pixels (it converts {supported})"
    )]
    UnsupportedEncoding {
        /// The encoding.
        encoding: String,
        /// The encodings that are converted.
        supported: &'static str,
    },
    /// A video access unit that gave no frame: before the topic's first keyframe, damaged (or
    /// after damage, before the next keyframe), or of a codec this build cannot decode.
    #[error("video frame not decoded: {0}")]
    Video(String),
    /// A compressed payload that is not JPEG, PNG or WebP.
    #[error(
        "compressed payload (format `{format}`) is not JPEG, PNG or WebP: it starts with `{magic}`"
    )]
    UnsupportedCompressed {
        /// The message's format string.
        format: String,
        /// The first bytes, in hex.
        magic: String,
    },
    /// An image without pixels.
    #[error("the image is empty ({width}x{height})")]
    Empty {
        /// Claimed width.
        width: u32,
        /// Claimed height.
        height: u32,
    },
    /// An image with more pixels than `--max-pixels` (read from its header, before decoding).
    #[error("the image is {width}x{height} ({:.1} Mpx), over the limit of {:.1} Mpx (`--max-pixels`)", *.width as f64 * *.height as f64 / 1e6, *.limit as f64 / 1e6)]
    TooLarge {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// The limit in pixels.
        limit: u64,
    },
    /// The image codec failed on the payload.
    #[error("cannot decode the compressed image: {0}")]
    Codec(String),
}

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file cannot be opened.
    #[error("cannot open `{path}`")]
    Open {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A directory given as input holds no log file (in it or in its sub-folders).
    #[error("directory `{path}` holds no log file (`.mcap`, `.db3` or ROS 1 `.bag`), nor do its sub-folders{}", .other.as_ref().map(|o| format!("; {o}")).unwrap_or_default())]
    EmptyDirectory {
        /// The directory.
        path: PathBuf,
        /// What it holds instead that ghlog does not read (a bag file compressed whole), with
        /// how to make it readable.
        other: Option<String>,
    },
    /// The file is not MCAP.
    #[error("`{path}` is not an MCAP file: {reason}")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What was found instead.
        reason: String,
    },
    /// The MCAP structure is broken (bad CRC, bad record, ...).
    #[error(
        "`{path}` is corrupt near byte {offset}: {}",
        describe_mcap_error(cause)
    )]
    Mcap {
        /// The file.
        path: PathBuf,
        /// Byte offset of the chunk, or bytes read so far in a linear scan.
        offset: u64,
        /// What the MCAP reader reported.
        cause: mcap::McapError,
    },
    /// The structure is broken in a way the MCAP reader does not name.
    #[error("`{path}` is corrupt near byte {offset}: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Byte offset.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// The input is not a regular file (a pipe, FIFO, socket or device).
    #[error("`{path}` is a {kind}, not a file: ghlog reads MCAP files that can be seeked; save the stream to a file first")]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is.
        kind: &'static str,
    },
    /// A ROS 2 bag's sqlite3 database that SQLite cannot read.
    #[error("`{path}` (a ROS 2 bag in sqlite3 storage) cannot be read")]
    Sqlite {
        /// The file.
        path: PathBuf,
        /// What SQLite reported.
        #[source]
        source: rusqlite::Error,
    },
    /// A ROS bag (sqlite3 storage or ROS 1) whose contents do not hold up.
    #[error("`{path}` is not a readable ROS bag: {reason}")]
    Bag {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An I/O error while reading.
    #[error("read error in `{path}`")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

/// The MCAP reader's error as one plain line: parse errors of its record decoder carry a
/// colourised backtrace with build paths, which is no help to a user.
pub fn describe_mcap_error(e: &mcap::McapError) -> String {
    let text = e.to_string();
    let mut plain = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            // An ANSI escape: `ESC [ ... letter`.
            if chars.peek() == Some(&'[') {
                chars.next();
                for d in chars.by_ref() {
                    if d.is_ascii_alphabetic() {
                        break;
                    }
                }
            }
            continue;
        }
        plain.push(c);
    }
    let first = plain
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('╺') && !l.starts_with('━'))
        .unwrap_or("unreadable record")
        .to_string();
    match e {
        mcap::McapError::Parse(_) => format!("a record cannot be parsed ({first})"),
        _ => first,
    }
}

/// Refuses an input that is not a regular file: a FIFO or `<(...)` cannot be read twice (the
/// summary, then the data), and would hang or read garbage.
pub fn require_file(path: &std::path::Path) -> Result<u64, ReadError> {
    use std::os::unix::fs::FileTypeExt as _;
    let meta = std::fs::metadata(path).map_err(|source| ReadError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let ft = meta.file_type();
    let kind = if ft.is_file() {
        return Ok(meta.len());
    } else if ft.is_fifo() {
        "pipe (FIFO)"
    } else if ft.is_socket() {
        "socket"
    } else if ft.is_char_device() || ft.is_block_device() {
        "device"
    } else if ft.is_dir() {
        "directory"
    } else {
        "special file"
    };
    Err(ReadError::NotAFile {
        path: path.to_path_buf(),
        kind,
    })
}
