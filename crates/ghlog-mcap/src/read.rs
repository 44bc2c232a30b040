//! Streaming reads of one or several MCAP files as one timeline, with bounded memory.
//!
//! A file with a summary and chunk indexes is read chunk by chunk through the index: chunks
//! outside the requested time range or without a requested channel are never read. A file without
//! one (a recording cut short, or written unchunked) is scanned linearly; a scan that hits the
//! cut yields every complete message before it and then a [`ReadEvent::Truncated`] warning.
//! Chunk CRCs are checked in both modes.

use std::collections::{BinaryHeap, HashMap, HashSet, VecDeque};
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{op, Record};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use mcap::{Channel, McapError, Schema, Summary};

use crate::bounds::{read_up_to, record_limit};
use crate::scan::{ends_with_magic, Scan, Scanned};
use crate::ReadError;

/// A metadata record's key-value pairs.
pub type MetadataValues = std::collections::BTreeMap<String, String>;

/// One opened MCAP file and what its summary says, if it has one.
pub struct LogFile {
    path: PathBuf,
    size: u64,
    summary: Option<Summary>,
    /// The file ends with the MCAP magic (it was not cut short).
    complete: bool,
    /// Why a file that was not cut is read by a linear scan anyway (its summary or chunk index
    /// is damaged): a warning.
    damage: Option<String>,
    /// A broken record chain in the data section of an indexed file: the offset and what is
    /// wrong (chunks from there on are not read).
    data_end: Option<(u64, String)>,
    /// The header's profile (`ros2`, `ros1`, empty when none or unreadable).
    profile: String,
    /// The header's library (the writer), empty when none or unreadable.
    library: String,
    /// The metadata and attachment records of the data section, found by walking its record
    /// chain (files with a summary; others are scanned when asked).
    top_level: Option<TopLevel>,
    /// What the file is when it is not MCAP.
    foreign: Option<crate::foreign::Kind>,
    /// How its messages' bytes are stored (a rosbag2 bag may compress each message).
    payloads: crate::bag_dir::Payloads,
}

/// Where the data section's metadata and attachment records are: (offset, length of the body).
#[derive(Debug, Clone, Default)]
struct TopLevel {
    metadata: Vec<(u64, u64)>,
    attachments: Vec<(u64, u64)>,
}

/// A log's metadata records and attachments, in file order.
#[derive(Debug, Clone, Default)]
pub struct MetadataAndAttachments {
    /// Every metadata record: its name and key-value pairs.
    pub metadata: Vec<(String, MetadataValues)>,
    /// Every attachment, without its data.
    pub attachments: Vec<AttachmentInfo>,
}

/// An attachment record of a log, without its data.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct AttachmentInfo {
    /// Its name.
    pub name: String,
    /// Its media type.
    pub media_type: String,
    /// Its log time, nanoseconds.
    pub log_time: u64,
    /// Its creation time, nanoseconds.
    pub create_time: u64,
    /// Bytes of data.
    pub data_size: u64,
}

impl std::fmt::Debug for LogFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogFile")
            .field("path", &self.path)
            .field("size", &self.size)
            .finish()
    }
}

impl LogFile {
    /// Opens a file, checks its magic and reads its summary section when it has one. A summary
    /// or chunk index that cannot be trusted is dropped (the file is then scanned linearly) and
    /// reported by [`LogFile::damage`].
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let size = crate::require_file(path)?;
        let mut file = fs_err::File::open(path).map_err(|source| ReadError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let io_err = |source: std::io::Error| ReadError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut magic = [0u8; 8];
        let got = read_up_to(&mut file, &mut magic).map_err(io_err)?;
        if got < 8 || magic != mcap::MAGIC {
            if let Some(kind) = crate::foreign::Kind::of(file.file_mut()).map_err(io_err)? {
                return Self::open_foreign(path, size, kind);
            }
            return Err(ReadError::NotMcap {
                path: path.to_path_buf(),
                reason: not_a_log(magic.get(..got).unwrap_or_default()),
            });
        }
        let complete = ends_with_magic(file.file_mut(), size).map_err(io_err)?;
        // A file cut short has no footer: a linear scan reads it and reports the cut. One that
        // was not cut but whose summary or index does not hold up is scanned too, with a warning.
        let header = check_header(file.file_mut(), size);
        let (profile, library) = header.clone().unwrap_or_default();
        let (summary, damage) = if !complete {
            (None, None)
        } else {
            if let Err(reason) = header {
                return Err(ReadError::Corrupt {
                    path: path.to_path_buf(),
                    offset: 8,
                    reason,
                });
            }
            match read_summary(file.file_mut(), size) {
                Ok(Some(summary)) => match check_chunk_indexes(file.file_mut(), size, &summary) {
                    // A summary that does not list every channel and schema its messages use
                    // is valid (every part of it is optional) but cannot stand in for the data
                    // section: the file is read by a scan, without a warning.
                    Ok(()) if summary_is_complete(&summary) => (Some(summary), None),
                    Ok(()) => (None, None),
                    Err(reason) => (None, Some(reason)),
                },
                Ok(None) => (None, None),
                // The summary repeats a channel but not its schema (which is in the data
                // section, as the spec allows): valid, read by a scan.
                Err(McapError::UnknownSchema(..)) => (None, None),
                Err(e) => (
                    None,
                    Some(format!(
                        "its summary section cannot be read ({})",
                        crate::describe_mcap_error(&e)
                    )),
                ),
            }
        };
        // The data end record closes the data section; an indexed read never passes it, so it
        // is checked here, and a bad one is yielded after the messages (as a scan meets it).
        // The same walk finds the metadata and attachment records, which the summary's indexes
        // may leave out.
        let (data_end, top_level) = match &summary {
            Some(_) => match walk_data_section(file.file_mut(), size) {
                Ok(top) => (None, Some(top)),
                Err(e) => (Some(e), None),
            },
            None => (None, None),
        };
        Ok(Self {
            path: path.to_path_buf(),
            size,
            summary,
            complete,
            damage,
            data_end,
            profile,
            library,
            top_level,
            foreign: None,
            payloads: crate::bag_dir::payloads_of(path),
        })
    }

    /// Why the file's summary or chunk index was not used (it is read by a linear scan), if so.
    pub fn damage(&self) -> Option<&str> {
        self.damage.as_deref()
    }

    /// A `.db3` or ROS 1 bag: checked by opening its reader (its tables, its index), read by a
    /// scan as an MCAP file without a summary is, with no warning for that.
    fn open_foreign(path: &Path, size: u64, kind: crate::foreign::Kind) -> Result<Self, ReadError> {
        crate::foreign::Records::open(path, kind)?;
        Ok(Self {
            path: path.to_path_buf(),
            size,
            summary: None,
            complete: true,
            damage: None,
            data_end: None,
            profile: kind.profile().to_string(),
            library: String::new(),
            top_level: None,
            foreign: Some(kind),
            payloads: crate::bag_dir::payloads_of(path),
        })
    }

    /// What the file is when it is not MCAP (a `.db3`, a ROS 1 bag); `None` for MCAP.
    pub fn foreign(&self) -> Option<crate::foreign::Kind> {
        self.foreign
    }

    /// Whether the file ends with the MCAP magic (a recording cut short does not).
    pub fn is_complete(&self) -> bool {
        self.complete
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its size in bytes.
    pub fn size(&self) -> u64 {
        self.size
    }

    /// The summary section, if the file has a usable one.
    pub fn summary(&self) -> Option<&Summary> {
        self.summary.as_ref()
    }

    /// The metadata record `name` (its key-value pairs): the first of that name, `None` when
    /// the file has none.
    pub fn metadata(&self, name: &str) -> Result<Option<MetadataValues>, ReadError> {
        if let Some(top) = &self.top_level {
            for &(offset, len) in &top.metadata {
                let body = self.record_body(offset, len)?;
                if metadata_name(&body).as_deref() == Some(name) {
                    return self.parse_metadata(offset, &body).map(|(_, m)| Some(m));
                }
            }
            return Ok(None);
        }
        Ok(self
            .metadata_records()?
            .into_iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m))
    }

    /// The body of the record at `offset` whose body is `len` bytes.
    fn record_body(&self, offset: u64, len: u64) -> Result<Vec<u8>, ReadError> {
        let io_err = |source: std::io::Error| ReadError::Io {
            path: self.path.clone(),
            source,
        };
        if len > record_limit(self.size) as u64
            || offset.saturating_add(9).saturating_add(len) > self.size
        {
            return Err(ReadError::Corrupt {
                path: self.path.clone(),
                offset,
                reason: format!("a record of {len} bytes does not fit in the file"),
            });
        }
        let mut file = fs_err::File::open(&self.path).map_err(io_err)?;
        file.seek(SeekFrom::Start(offset + 9)).map_err(io_err)?;
        let mut body = vec![0u8; len as usize];
        file.read_exact(&mut body).map_err(io_err)?;
        Ok(body)
    }

    fn parse_metadata(
        &self,
        offset: u64,
        body: &[u8],
    ) -> Result<(String, MetadataValues), ReadError> {
        match mcap::parse_record(op::METADATA, body) {
            Ok(mcap::records::Record::Metadata(m)) => Ok((m.name, m.metadata)),
            Ok(_) => Err(ReadError::Corrupt {
                path: self.path.clone(),
                offset,
                reason: "a metadata record does not parse".into(),
            }),
            Err(cause) => Err(ReadError::Mcap {
                path: self.path.clone(),
                offset,
                cause,
            }),
        }
    }

    /// The header's profile (`ros2`, `ros1`; empty when the log has none): what an output
    /// copied from this log declares, so that ROS tools open it as they open the input.
    pub fn profile(&self) -> &str {
        &self.profile
    }

    /// The header's library (what wrote the file), empty when it names none.
    pub fn library(&self) -> &str {
        &self.library
    }

    /// Every metadata record, in file order ([`LogFile::metadata_and_attachments`]).
    pub fn metadata_records(&self) -> Result<Vec<(String, MetadataValues)>, ReadError> {
        Ok(self.metadata_and_attachments()?.metadata)
    }

    /// Every metadata record and every attachment (without its data), in file order: those
    /// the walk of the data section found (a file with a summary), else by one linear scan of
    /// its records (a file cut short: those before the cut). The summary's metadata and
    /// attachment indexes are not relied on: they are optional.
    pub fn metadata_and_attachments(&self) -> Result<MetadataAndAttachments, ReadError> {
        if let Some(top) = &self.top_level {
            let metadata = top
                .metadata
                .iter()
                .map(|&(offset, len)| self.parse_metadata(offset, &self.record_body(offset, len)?))
                .collect::<Result<Vec<_>, _>>()?;
            let mut attachments = Vec::with_capacity(top.attachments.len());
            for &(offset, len) in &top.attachments {
                let head = self.attachment_head(offset, len)?;
                attachments.push(attachment_info(&head, len).ok_or_else(|| {
                    ReadError::Corrupt {
                        path: self.path.clone(),
                        offset,
                        reason: "an attachment record's fields run past its end".into(),
                    }
                })?);
            }
            return Ok(MetadataAndAttachments {
                metadata,
                attachments,
            });
        }
        let mut reader = RecordReader::open(&self.path)?;
        let (mut metadata, mut attachments) = (Vec::new(), Vec::new());
        while let Some(ev) = reader.next_record()? {
            match ev {
                RecordEvent::Record(mcap::records::Record::Metadata(m)) => {
                    metadata.push((m.name, m.metadata));
                }
                RecordEvent::Record(mcap::records::Record::Attachment { header, data, .. }) => {
                    attachments.push(AttachmentInfo {
                        name: header.name,
                        media_type: header.media_type,
                        log_time: header.log_time,
                        create_time: header.create_time,
                        data_size: data.len() as u64,
                    })
                }
                _ => {}
            }
        }
        Ok(MetadataAndAttachments {
            metadata,
            attachments,
        })
    }

    /// The fields of an attachment record before its data (at most 64 KiB of names).
    fn attachment_head(&self, offset: u64, len: u64) -> Result<Vec<u8>, ReadError> {
        self.record_body(offset, len.min(16 + 8 + (64 << 10)))
    }

    /// Whether reads go through the chunk index (otherwise they are a linear scan).
    pub fn is_indexed(&self) -> bool {
        self.summary
            .as_ref()
            .is_some_and(|s| !s.chunk_indexes.is_empty())
    }
}

/// The opcode and length of the record at `at`; `None` when the file ends before its 9 bytes.
fn record_head(file: &mut std::fs::File, at: u64) -> std::io::Result<Option<(u8, u64)>> {
    let mut head = [0u8; 9];
    file.seek(SeekFrom::Start(at))?;
    if read_up_to(file, &mut head)? < 9 {
        return Ok(None);
    }
    let [opcode, len @ ..] = head;
    Ok(Some((opcode, u64::from_le_bytes(len))))
}

/// The header record (the first after the magic) must be a header whose two strings fit in it
/// (bytes after them are fields of later versions of the format, skipped); returns its profile
/// and library.
fn check_header(file: &mut std::fs::File, size: u64) -> Result<(String, String), String> {
    let (opcode, len) = record_head(file, 8)
        .map_err(|e| e.to_string())?
        .unwrap_or((0, 0));
    if opcode != op::HEADER || !(8..=(1 << 20)).contains(&len) || 17 + len > size {
        return Err(format!(
            "the header record is damaged (opcode {opcode:#04x}, length {len})"
        ));
    }
    let mut body = vec![0u8; len as usize];
    read_up_to(file, &mut body).map_err(|e| e.to_string())?;
    let str_len = |at: usize| {
        body.get(at..at + 4)
            .and_then(|b| b.try_into().ok())
            .map(|b| u32::from_le_bytes(b) as usize)
    };
    let fits = str_len(0).and_then(|p| {
        let lib = 4 + p;
        str_len(lib).map(|l| lib + 4 + l <= body.len())
    });
    if fits != Some(true) {
        return Err("the header record's profile and library run past its end".into());
    }
    let text = |at: usize| {
        let n = str_len(at).unwrap_or(0);
        String::from_utf8_lossy(body.get(at + 4..at + 4 + n).unwrap_or_default()).into_owned()
    };
    let profile = text(0);
    let library = text(4 + profile.len());
    Ok((profile, library))
}

/// Whether bytes read as text: UTF-8 (a character cut at the end allowed) without control
/// characters but whitespace.
fn is_text(head: &[u8]) -> bool {
    let text = match std::str::from_utf8(head) {
        Ok(t) => t,
        Err(e) if e.error_len().is_none() => head
            .get(..e.valid_up_to())
            .and_then(|h| std::str::from_utf8(h).ok())
            .unwrap_or_default(),
        Err(_) => return false,
    };
    !text.is_empty()
        && text
            .chars()
            .all(|c| !c.is_control() || c.is_ascii_whitespace())
}

/// What a file that is no log is, from its first bytes, in words a user knows: a compressed
/// file to unpack, an image or text given by mistake; else its bytes.
fn not_a_log(head: &[u8]) -> String {
    const LOGS: &str = "ghlog reads MCAP files, ROS 2 bags (`.db3`) and ROS 1 `.bag` files";
    let what = match head {
        [] => return "the file is empty".into(),
        [0x28, 0xb5, 0x2f, 0xfd, ..] => {
            "zstd-compressed (rosbag2 file compression): decompress it first (`zstd -d FILE`)"
        }
        [0x1f, 0x8b, ..] => "gzip-compressed: decompress it first (`gunzip FILE`)",
        [b'P', b'K', 3, 4, ..] => "a ZIP archive: unpack it first",
        [0x89, b'P', b'N', b'G', ..] | [0xff, 0xd8, 0xff, ..] => "an image, not a log",
        _ if is_text(head) => "a text file, not a log",
        _ => {
            let bytes: Vec<String> = head.iter().map(|b| format!("{b:02x}")).collect();
            return format!(
                "it starts with `{}`, not the MCAP magic `89 4d 43 41 50 30 0d 0a`; {LOGS}",
                bytes.join(" ")
            );
        }
    };
    format!("it is {what}; {LOGS}")
}

/// Walks the data section's records by their length fields alone (one 9-byte read per record:
/// chunks and message indexes of an indexed file), from the header to the data end record that
/// must sit directly before the summary, and notes where its metadata and attachment records
/// are. An indexed read never passes the records between its chunks; a linear scan does and
/// would fail there, so a broken chain is found here, and yielded after the messages of the
/// chunks before it (as a scan meets it).
fn walk_data_section(file: &mut std::fs::File, size: u64) -> Result<TopLevel, (u64, String)> {
    let mut footer = [0u8; 29];
    let footer_at = size.saturating_sub(8 + 29);
    let read = file
        .seek(SeekFrom::Start(footer_at))
        .and_then(|_| read_up_to(file, &mut footer));
    if !read.is_ok_and(|n| n == 29) || footer[0] != op::FOOTER {
        return Err((footer_at, "the footer record is damaged".into()));
    }
    let summary_start = u64::from_le_bytes([
        footer[9], footer[10], footer[11], footer[12], footer[13], footer[14], footer[15],
        footer[16],
    ]);
    let end = if summary_start == 0 {
        footer_at
    } else {
        summary_start
    };
    let mut top = TopLevel::default();
    let mut at = 8u64;
    loop {
        let Ok(Some((opcode, len))) = record_head(file, at) else {
            return Err((at, "a record header cannot be read".into()));
        };
        let next = at.checked_add(9).and_then(|x| x.checked_add(len));
        if opcode == op::DATA_END {
            // A data end holds its CRC (4 bytes), and may be followed by fields of later
            // versions of the format.
            if len < 4 || next != Some(end) {
                return Err((
                    at,
                    format!("the data end record is damaged (length {len}; a data end holds at least 4 bytes and ends at byte {end})"),
                ));
            }
            return Ok(top);
        }
        match next {
            Some(n) if n <= end => {
                match opcode {
                    op::METADATA => top.metadata.push((at, len)),
                    op::ATTACHMENT => top.attachments.push((at, len)),
                    _ => {}
                }
                at = n;
            }
            _ => {
                return Err((
                    at,
                    format!(
                        "a record (opcode {opcode:#04x}) of length {len} runs past the data section, which ends at byte {end}"
                    ),
                ))
            }
        }
    }
}

/// Whether a summary lists every channel (with its schema) that its statistics and chunk
/// indexes name, so that it can stand in for the data section's channel records. Every part of
/// a summary is optional: one that leaves channels out is valid, and the file is then read by a
/// scan.
fn summary_is_complete(summary: &Summary) -> bool {
    let known = |id: &u16| summary.channels.contains_key(id);
    let stats_ok = summary.stats.as_ref().is_none_or(|st| {
        st.channel_message_counts.keys().all(known)
            && usize::try_from(st.channel_count).is_ok_and(|n| n <= summary.channels.len())
    });
    let chunks_ok = summary
        .chunk_indexes
        .iter()
        .all(|ci| ci.message_index_offsets.keys().all(known));
    // Chunks without message indexes or statistics name no channel: the summary must list
    // some, or the chunks are where they are.
    let named = summary.stats.is_some()
        || summary
            .chunk_indexes
            .iter()
            .any(|ci| !ci.message_index_offsets.is_empty());
    let listed = named || summary.chunk_indexes.is_empty() || !summary.channels.is_empty();
    stats_ok && chunks_ok && listed
}

/// The name of a metadata record from its body (`None` when it does not parse).
fn metadata_name(body: &[u8]) -> Option<String> {
    let len = usize::try_from(u32::from_le_bytes(body.get(..4)?.try_into().ok()?)).ok()?;
    let name = body.get(4..4usize.checked_add(len)?)?;
    String::from_utf8(name.to_vec()).ok()
}

/// An attachment's fields before its data, from the start of its body (`data_size` is the
/// record's: its data length field, or what the body holds when that runs past it).
fn attachment_info(head: &[u8], body_len: u64) -> Option<AttachmentInfo> {
    let u64_at = |at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(
            head.get(at..at.checked_add(8)?)?.try_into().ok()?,
        ))
    };
    let string_at = |at: usize| -> Option<(String, usize)> {
        let len = usize::try_from(u32::from_le_bytes(
            head.get(at..at.checked_add(4)?)?.try_into().ok()?,
        ))
        .ok()?;
        let start = at.checked_add(4)?;
        let end = start.checked_add(len)?;
        Some((String::from_utf8(head.get(start..end)?.to_vec()).ok()?, end))
    };
    let log_time = u64_at(0)?;
    let create_time = u64_at(8)?;
    let (name, after_name) = string_at(16)?;
    let (media_type, after_media) = string_at(after_name)?;
    let data_size = u64_at(after_media)?;
    // The data and its CRC must fit in the record (what follows them is padding).
    let fits = (after_media as u64)
        .checked_add(8)
        .and_then(|x| x.checked_add(data_size))
        .and_then(|x| x.checked_add(4))
        .is_some_and(|x| x <= body_len);
    fits.then_some(AttachmentInfo {
        name,
        media_type,
        log_time,
        create_time,
        data_size,
    })
}

/// Every chunk index entry must point at a chunk record of its length inside the file: an index
/// that points elsewhere would blame an intact chunk for its own damage.
fn check_chunk_indexes(
    file: &mut std::fs::File,
    size: u64,
    summary: &Summary,
) -> Result<(), String> {
    for (i, ci) in summary.chunk_indexes.iter().enumerate() {
        let end = ci.chunk_start_offset.checked_add(ci.chunk_length);
        if ci.chunk_start_offset < 8 || end.is_none_or(|e| e > size) || ci.chunk_length < 9 {
            return Err(format!(
                "chunk index {i} points to bytes {}..+{} of a {size}-byte file",
                ci.chunk_start_offset, ci.chunk_length
            ));
        }
        let head = record_head(file, ci.chunk_start_offset).ok().flatten();
        if !head.is_some_and(|(opcode, len)| {
            opcode == op::CHUNK && len.checked_add(9) == Some(ci.chunk_length)
        }) {
            return Err(format!(
                "chunk index {i} points to byte {}, where there is no chunk of {} bytes",
                ci.chunk_start_offset, ci.chunk_length
            ));
        }
    }
    Ok(())
}

fn read_summary(file: &mut std::fs::File, size: u64) -> Result<Option<Summary>, McapError> {
    let mut reader = SummaryReader::new_with_options(
        mcap::sans_io::summary_reader::SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(record_limit(size)),
    );
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need))?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Chooses channels to read.
pub type ChannelPredicate = Arc<dyn Fn(&Channel<'_>) -> bool + Send + Sync>;

/// Which messages to read.
#[derive(Clone, Default)]
pub struct ReadFilter {
    /// Channels to read; `None` reads every channel.
    pub channels: Option<ChannelPredicate>,
    /// First log time to read (inclusive), nanoseconds.
    pub start_ns: Option<u64>,
    /// Last log time to read (inclusive), nanoseconds.
    pub end_ns: Option<u64>,
}

impl ReadFilter {
    /// Every image channel ([`crate::image_msg::channel_schema`]), at every time.
    pub fn images() -> Self {
        Self {
            channels: Some(Arc::new(|c: &Channel<'_>| {
                crate::image_msg::channel_schema(c).is_some()
            })),
            ..Self::default()
        }
    }

    fn wants_time(&self, t: u64) -> bool {
        self.start_ns.is_none_or(|s| t >= s) && self.end_ns.is_none_or(|e| t <= e)
    }

    fn wants_channel(&self, channel: &Channel<'_>) -> bool {
        self.channels.as_ref().is_none_or(|p| p(channel))
    }
}

/// A message read from a log.
#[derive(Debug, Clone)]
pub struct LogMessage {
    /// Index of the file in the [`LogSet`].
    pub file: usize,
    /// The message's channel, with its schema.
    pub channel: Arc<Channel<'static>>,
    /// The message's sequence number.
    pub sequence: u32,
    /// Log time, nanoseconds.
    pub log_time: u64,
    /// Publish time, nanoseconds.
    pub publish_time: u64,
    /// The serialized message.
    pub data: Vec<u8>,
}

/// What a read yields: messages in log-time order, and warnings where a file ends early.
#[derive(Debug)]
pub enum ReadEvent {
    /// A message.
    Message(LogMessage),
    /// A file ended in the middle of a record: every complete message before the cut has been
    /// yielded; nothing after it exists.
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes of the file read before the cut was detected.
        offset: u64,
        /// Messages read from this file before the cut.
        messages: u64,
        /// What the reader saw.
        reason: String,
    },
    /// A file's summary or chunk index is damaged: its messages are read by a linear scan.
    Damaged {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// The image messages of a read, each with its image schema (messages of other channels are
/// passed over); the warnings of the other events (a file cut short, a damaged index) are
/// added to `warnings`.
pub fn image_messages<'w, I, E>(
    events: I,
    warnings: &'w mut Vec<String>,
) -> impl Iterator<Item = Result<(LogMessage, crate::image_msg::ImageSchema), E>> + 'w
where
    I: IntoIterator<Item = Result<ReadEvent, E>>,
    I::IntoIter: 'w,
{
    events.into_iter().filter_map(move |ev| match ev {
        Err(e) => Some(Err(e)),
        Ok(ReadEvent::Message(m)) => {
            crate::image_msg::channel_schema(&m.channel).map(|s| Ok((m, s)))
        }
        Ok(other) => {
            warnings.extend(other.warning());
            None
        }
    })
}

impl ReadEvent {
    /// The warning text of a non-message event (`None` for a message).
    pub fn warning(&self) -> Option<String> {
        match self {
            ReadEvent::Message(_) => None,
            ReadEvent::Truncated {
                path,
                offset,
                messages,
                reason,
            } => Some(format!(
                "`{}` is truncated after byte {offset}; the {messages} complete messages before the cut were read: {reason}",
                path.display()
            )),
            ReadEvent::Damaged { path, reason } => Some(format!(
                "`{}`: {reason}; read by a linear scan instead",
                path.display()
            )),
        }
    }
}

/// Several MCAP files (a split bag, or logs given together) read as one timeline.
#[derive(Debug)]
pub struct LogSet {
    pub(crate) files: Vec<LogFile>,
}

impl LogSet {
    /// The files, in the order given (directories expanded).
    pub fn files(&self) -> &[LogFile] {
        &self.files
    }

    /// Every channel of every file that has a summary; files without one contribute their
    /// channels as they are met while reading.
    pub fn summary_channels(&self) -> Vec<(usize, Arc<Channel<'static>>)> {
        let mut out = Vec::new();
        for (i, f) in self.files.iter().enumerate() {
            if let Some(s) = &f.summary {
                let mut chans: Vec<_> = s.channels.values().cloned().collect();
                chans.sort_by_key(|c| c.id);
                out.extend(chans.into_iter().map(|c| (i, c)));
            }
        }
        out
    }

    /// Whether every file has a summary with statistics (so channels and counts are known
    /// without reading messages).
    pub fn all_summarized(&self) -> bool {
        self.files
            .iter()
            .all(|f| f.summary.as_ref().is_some_and(|s| s.stats.is_some()))
    }

    /// The earliest message log time of all files: from the summaries, or for a file without
    /// one, from its first message. `None` when no file holds a message.
    pub fn start_time(&self) -> Result<Option<u64>, ReadError> {
        let mut start: Option<u64> = None;
        for (i, f) in self.files.iter().enumerate() {
            let first = match f.summary.as_ref().and_then(|s| s.stats.as_ref()) {
                Some(stats) if stats.message_count > 0 => Some(stats.message_start_time),
                Some(_) => None,
                None => {
                    let mut stream = FileStream::new(i, f, ReadFilter::default())?;
                    let mut first = None;
                    while let Some(ev) = stream.next_event()? {
                        if let ReadEvent::Message(m) = ev {
                            first = Some(m.log_time);
                            break;
                        }
                    }
                    first
                }
            };
            if let Some(t) = first {
                start = Some(start.map_or(t, |s: u64| s.min(t)));
            }
        }
        Ok(start)
    }

    /// The latest message log time of all files: from the summaries, or for a file without
    /// one, by reading it through. `None` when no file holds a message.
    pub fn end_time(&self) -> Result<Option<u64>, ReadError> {
        let mut end: Option<u64> = None;
        for (i, f) in self.files.iter().enumerate() {
            let last = match f.summary.as_ref().and_then(|s| s.stats.as_ref()) {
                Some(stats) if stats.message_count > 0 => Some(stats.message_end_time),
                Some(_) => None,
                None => {
                    let mut stream = FileStream::new(i, f, ReadFilter::default())?;
                    let mut last: Option<u64> = None;
                    while let Some(ev) = stream.next_event()? {
                        if let ReadEvent::Message(m) = ev {
                            last = Some(last.map_or(m.log_time, |l| l.max(m.log_time)));
                        }
                    }
                    last
                }
            };
            if let Some(t) = last {
                end = Some(end.map_or(t, |e: u64| e.max(t)));
            }
        }
        Ok(end)
    }

    /// Streams messages of all files merged by log time (ties keep file order).
    pub fn read(&self, filter: &ReadFilter) -> Result<MergedStream<'_>, ReadError> {
        let mut streams = Vec::with_capacity(self.files.len());
        for (i, f) in self.files.iter().enumerate() {
            streams.push(FileStream::new(i, f, filter.clone())?);
        }
        let mut merged = MergedStream {
            streams,
            heads: BinaryHeap::new(),
            pending: VecDeque::new(),
            error: None,
        };
        for i in 0..merged.streams.len() {
            merged.advance(i)?;
        }
        Ok(merged)
    }
}

/// Sorts `bag_10.mcap` after `bag_9.mcap`.
pub(crate) fn natural_key(p: &Path) -> Vec<(String, u64)> {
    let name = p
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut out = Vec::new();
    let mut text = String::new();
    let mut num = String::new();
    for ch in name.chars() {
        if ch.is_ascii_digit() {
            num.push(ch);
        } else {
            if !num.is_empty() {
                out.push((std::mem::take(&mut text), num.parse().unwrap_or(u64::MAX)));
                num.clear();
            }
            text.push(ch);
        }
    }
    out.push((text, num.parse().unwrap_or(0)));
    out
}

/// A k-way merge of per-file streams by log time.
pub struct MergedStream<'a> {
    streams: Vec<FileStream<'a>>,
    heads: BinaryHeap<std::cmp::Reverse<(u64, usize, u64)>>,
    pending: VecDeque<ReadEvent>,
    /// An error met while refilling a head: yielded after the message that was held.
    error: Option<ReadError>,
}

struct Head {
    message: LogMessage,
}

impl MergedStream<'_> {
    fn advance(&mut self, i: usize) -> Result<(), ReadError> {
        // `i` is a stream's index: the heads hold only the indices of `streams`.
        let Some(stream) = self.streams.get_mut(i) else {
            return Ok(());
        };
        loop {
            match stream.next_event()? {
                None => return Ok(()),
                Some(ReadEvent::Message(m)) => {
                    let order = stream.yielded;
                    self.heads.push(std::cmp::Reverse((m.log_time, i, order)));
                    stream.head = Some(Head { message: m });
                    return Ok(());
                }
                Some(warning) => self.pending.push_back(warning),
            }
        }
    }
}

impl Iterator for MergedStream<'_> {
    type Item = Result<ReadEvent, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Some(w) = self.pending.pop_front() {
            return Some(Ok(w));
        }
        if let Some(e) = self.error.take() {
            self.heads.clear();
            return Some(Err(e));
        }
        let std::cmp::Reverse((_, i, _)) = self.heads.pop()?;
        let head = self.streams.get_mut(i)?.head.take()?;
        if let Err(e) = self.advance(i) {
            self.error = Some(e);
        }
        Some(Ok(ReadEvent::Message(head.message)))
    }
}

/// A schema record as the reader keeps it.
fn owned_schema(
    header: mcap::records::SchemaHeader,
    data: std::borrow::Cow<'static, [u8]>,
) -> Arc<Schema<'static>> {
    Arc::new(Schema {
        id: header.id,
        name: header.name,
        encoding: header.encoding,
        data,
    })
}

/// A channel record with its schema (one of `schemas`; none for schema id 0).
fn resolved_channel(
    c: mcap::records::Channel,
    schemas: &HashMap<u16, Arc<Schema<'static>>>,
) -> Result<Arc<Channel<'static>>, McapError> {
    let schema = match c.schema_id {
        0 => None,
        id => Some(
            schemas
                .get(&id)
                .cloned()
                .ok_or_else(|| McapError::UnknownSchema(c.topic.clone(), id))?,
        ),
    };
    Ok(Arc::new(Channel {
        id: c.id,
        topic: c.topic,
        schema,
        message_encoding: c.message_encoding,
        metadata: c.metadata,
    }))
}

enum Mode {
    Indexed {
        /// Chunk indexes still to read, in message start time order.
        chunks: VecDeque<mcap::records::ChunkIndex>,
        /// The summary's schemas and channels, and those the chunks define besides.
        schemas: HashMap<u16, Arc<Schema<'static>>>,
        channels: HashMap<u16, Arc<Channel<'static>>>,
        wanted: Option<HashSet<u16>>,
        ready: VecDeque<LogMessage>,
        /// An error met in a chunk: yielded once the messages before it are.
        failed: Option<ReadError>,
    },
    Linear {
        scan: Box<Scan>,
        schemas: HashMap<u16, Arc<Schema<'static>>>,
        channels: HashMap<u16, Arc<Channel<'static>>>,
        /// The filter's verdict per channel id, computed once.
        verdicts: HashMap<u16, bool>,
        /// Warnings still to yield (a damaged summary first, a cut at the end).
        warned_damage: bool,
        ended: bool,
    },
    /// Nothing more to read.
    Done,
}

/// Messages of one file, in log-time order (indexed) or file order (linear scan).
struct FileStream<'a> {
    index: usize,
    log: &'a LogFile,
    file: std::io::BufReader<std::fs::File>,
    filter: ReadFilter,
    mode: Mode,
    yielded: u64,
    head: Option<Head>,
}

impl<'a> FileStream<'a> {
    fn new(index: usize, log: &'a LogFile, filter: ReadFilter) -> Result<Self, ReadError> {
        let file = std::fs::File::open(&log.path).map_err(|source| ReadError::Open {
            path: log.path.clone(),
            source,
        })?;
        let mode = match &log.summary {
            Some(summary) if !summary.chunk_indexes.is_empty() => {
                let wanted: Option<HashSet<u16>> = filter.channels.as_ref().map(|_| {
                    summary
                        .channels
                        .values()
                        .filter(|c| filter.wants_channel(c))
                        .map(|c| c.id)
                        .collect()
                });
                let broken_at = log.data_end.as_ref().map_or(u64::MAX, |(at, _)| *at);
                let mut chunks: Vec<_> = summary
                    .chunk_indexes
                    .iter()
                    .filter(|ci| ci.chunk_start_offset < broken_at)
                    .filter(|ci| {
                        filter.start_ns.is_none_or(|s| ci.message_end_time >= s)
                            && filter.end_ns.is_none_or(|e| ci.message_start_time <= e)
                            && wanted.as_ref().is_none_or(|w| {
                                // Writers that omit message indexes leave this map empty: then
                                // the chunk must be read to know.
                                ci.message_index_offsets.is_empty()
                                    || ci.message_index_offsets.keys().any(|id| w.contains(id))
                            })
                    })
                    .cloned()
                    .collect();
                chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
                Mode::Indexed {
                    chunks: chunks.into(),
                    schemas: summary.schemas.clone(),
                    channels: summary.channels.clone(),
                    wanted,
                    ready: VecDeque::new(),
                    failed: None,
                }
            }
            _ => Mode::Linear {
                scan: Box::new(Scan::open(&log.path)?),
                schemas: HashMap::new(),
                channels: HashMap::new(),
                verdicts: HashMap::new(),
                warned_damage: false,
                ended: false,
            },
        };
        Ok(Self {
            index,
            log,
            file: std::io::BufReader::with_capacity(1 << 20, file),
            filter,
            mode,
            yielded: 0,
            head: None,
        })
    }

    fn next_event(&mut self) -> Result<Option<ReadEvent>, ReadError> {
        let event = match &mut self.mode {
            Mode::Indexed { .. } => self.next_indexed()?.map(ReadEvent::Message),
            Mode::Linear { .. } => self.next_linear()?,
            Mode::Done => None,
        };
        if matches!(event, Some(ReadEvent::Message(_))) {
            self.yielded += 1;
        }
        Ok(event)
    }

    fn next_indexed(&mut self) -> Result<Option<LogMessage>, ReadError> {
        loop {
            let Mode::Indexed {
                chunks,
                ready,
                failed,
                ..
            } = &mut self.mode
            else {
                return Ok(None);
            };
            // Chunks may overlap in time (a writer that writes a frame's labels after later
            // frames, as ghlog's own outputs do): a chunk that starts at or before the next
            // message queued is merged in first, so messages come in log time order.
            let merge_next = failed.is_none()
                && chunks.front().is_some_and(|c| {
                    ready
                        .front()
                        .is_none_or(|m| c.message_start_time <= m.log_time)
                });
            if !merge_next {
                if let Some(m) = ready.pop_front() {
                    return Ok(Some(m));
                }
                if let Some(e) = failed.take() {
                    chunks.clear();
                    return Err(e);
                }
            }
            let Some(chunk) = chunks.pop_front() else {
                if let Some((offset, reason)) = self.log.data_end.clone() {
                    // Once: the stream ends with it.
                    *failed = None;
                    self.mode = Mode::Done;
                    return Err(ReadError::Corrupt {
                        path: self.log.path.clone(),
                        offset,
                        reason,
                    });
                }
                return Ok(None);
            };
            self.load_chunk(&chunk)?;
        }
    }

    /// Reads one chunk record, lets the linear reader check its CRC and decompress it, and
    /// merges its wanted messages into those queued, by log time (ties: the earlier chunk's
    /// first, then the chunk's own order).
    fn load_chunk(&mut self, chunk: &mcap::records::ChunkIndex) -> Result<(), ReadError> {
        let mut found = Vec::new();
        let result = self.read_chunk(chunk, &mut found);
        // The messages before a fault come first, like in a linear scan.
        found.sort_by_key(|m| m.log_time);
        if let Mode::Indexed { ready, failed, .. } = &mut self.mode {
            let overlaps = matches!((ready.back(), found.first()), (Some(a), Some(b)) if b.log_time < a.log_time);
            ready.extend(found);
            if overlaps {
                // A stable sort: equal log times keep the order they were queued in.
                ready.make_contiguous().sort_by_key(|m| m.log_time);
            }
            *failed = result.err();
        }
        Ok(())
    }

    fn read_chunk(
        &mut self,
        chunk: &mcap::records::ChunkIndex,
        found: &mut Vec<LogMessage>,
    ) -> Result<(), ReadError> {
        let at = chunk.chunk_start_offset;
        let path = &self.log.path;
        self.file
            .seek(SeekFrom::Start(at))
            .map_err(|source| ReadError::Io {
                path: path.clone(),
                source,
            })?;
        let mut scan = Scan::chunk(
            path,
            &mut self.file,
            [self.log.size, at, chunk.chunk_length],
            self.log.payloads,
        )?;
        let (index, filter) = (self.index, &self.filter);
        let Mode::Indexed {
            schemas,
            channels,
            wanted,
            ..
        } = &mut self.mode
        else {
            return Ok(());
        };
        // A chunk whose message index names a channel the summary does not list, or that has
        // no message index, may define channels of its own: its schemas and channels are read
        // too (a complete summary's chunks are not: that parse would cost every read).
        let learn = chunk.message_index_offsets.is_empty()
            || chunk
                .message_index_offsets
                .keys()
                .any(|id| !channels.contains_key(id));
        loop {
            // Messages of channels the filter rejects are passed over without a copy.
            let keep = |opcode: u8, data: &[u8]| {
                (learn && (opcode == op::SCHEMA || opcode == op::CHANNEL))
                    || (opcode == op::MESSAGE
                        && data
                            .get(..2)
                            .and_then(|b| b.try_into().ok())
                            .map(u16::from_le_bytes)
                            .is_none_or(|id| wanted.as_ref().is_none_or(|w| w.contains(&id))))
            };
            let Some(Scanned::Record(record)) = scan.next_record(keep)? else {
                return Ok(());
            };
            match record {
                mcap::records::Record::Schema { header, data } => {
                    schemas
                        .entry(header.id)
                        .or_insert_with(|| owned_schema(header, data));
                }
                mcap::records::Record::Channel(c) if !channels.contains_key(&c.id) => {
                    let channel =
                        resolved_channel(c, schemas).map_err(|cause| ReadError::Mcap {
                            path: path.clone(),
                            offset: at,
                            cause,
                        })?;
                    if let Some(w) = wanted.as_mut() {
                        if filter.wants_channel(&channel) {
                            w.insert(channel.id);
                        }
                    }
                    channels.insert(channel.id, channel);
                }
                mcap::records::Record::Message { header, data } => {
                    if !filter.wants_time(header.log_time) {
                        continue;
                    }
                    let channel = channels.get(&header.channel_id).cloned().ok_or_else(|| {
                        ReadError::Mcap {
                            path: path.clone(),
                            offset: at,
                            cause: McapError::UnknownChannel(header.sequence, header.channel_id),
                        }
                    })?;
                    found.push(LogMessage {
                        file: index,
                        channel,
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: data.into_owned(),
                    });
                }
                _ => {}
            }
        }
    }

    fn next_linear(&mut self) -> Result<Option<ReadEvent>, ReadError> {
        let Mode::Linear {
            scan,
            schemas,
            channels,
            verdicts,
            warned_damage,
            ended,
        } = &mut self.mode
        else {
            return Ok(None);
        };
        if !*warned_damage {
            *warned_damage = true;
            if let Some(reason) = &self.log.damage {
                return Ok(Some(ReadEvent::Damaged {
                    path: self.log.path.clone(),
                    reason: reason.clone(),
                }));
            }
        }
        if *ended {
            return Ok(None);
        }
        let filter = &self.filter;
        loop {
            // Messages of channels the filter rejects are passed over without a copy.
            let keep = |opcode: u8, data: &[u8]| {
                opcode != op::MESSAGE
                    || data
                        .get(..2)
                        .and_then(|b| b.try_into().ok())
                        .map(u16::from_le_bytes)
                        .is_none_or(|id| verdicts.get(&id).copied().unwrap_or(true))
            };
            let record = match scan.next_record(keep)? {
                Some(Scanned::Record(r)) => r,
                Some(Scanned::Truncated(at)) => {
                    *ended = true;
                    return Ok(Some(ReadEvent::Truncated {
                        path: self.log.path.clone(),
                        offset: at,
                        messages: self.yielded,
                        reason: "the file ends in the middle of a record (recording cut short?)"
                            .into(),
                    }));
                }
                None => {
                    *ended = true;
                    if self.log.complete {
                        return Ok(None);
                    }
                    // The data section is whole, but the summary and footer after it are not.
                    return Ok(Some(ReadEvent::Truncated {
                        path: self.log.path.clone(),
                        offset: self.log.size,
                        messages: self.yielded,
                        reason: "the file ends before its footer (recording cut short?)".into(),
                    }));
                }
            };
            let offset = scan.offset();
            let err = |cause| ReadError::Mcap {
                path: self.log.path.clone(),
                offset,
                cause,
            };
            match record {
                mcap::records::Record::Schema { header, data } => {
                    schemas.insert(header.id, owned_schema(header, data));
                }
                mcap::records::Record::Channel(c) => {
                    let channel = resolved_channel(c, schemas).map_err(err)?;
                    verdicts.insert(channel.id, filter.wants_channel(&channel));
                    channels.insert(channel.id, channel);
                }
                mcap::records::Record::Message { header, data } => {
                    let channel = channels.get(&header.channel_id).cloned().ok_or_else(|| {
                        err(McapError::UnknownChannel(
                            header.sequence,
                            header.channel_id,
                        ))
                    })?;
                    if !filter.wants_time(header.log_time) {
                        continue;
                    }
                    return Ok(Some(ReadEvent::Message(LogMessage {
                        file: self.index,
                        channel,
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: data.into_owned(),
                    })));
                }
                _ => {}
            }
        }
    }
}

/// Every record of a file in order (records inside chunks included, the summary section left
/// out), read in a stream through the same scan as [`LogSet`]'s, so the verdict on
/// a damaged file is the same: a cut is [`RecordEvent::Truncated`], a damaged summary or index
/// [`RecordEvent::Damaged`] (warnings), anything else an error after every record before it.
pub struct RecordReader {
    scan: Scan,
    size: u64,
    complete: bool,
    damage: Option<String>,
    ended: bool,
}

/// What [`RecordReader`] yields.
#[derive(Debug)]
pub enum RecordEvent {
    /// A record.
    Record(Record<'static>),
    /// The file ends inside a record, or before its footer, after this many bytes.
    Truncated(u64),
    /// The file's summary or chunk index is damaged (what is wrong); its records are read all
    /// the same.
    Damaged(String),
}

impl RecordReader {
    /// Opens a file (its magic, footer and summary are checked as [`LogFile::open`] does).
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let log = LogFile::open(path)?;
        Ok(Self {
            scan: Scan::open(path)?,
            size: log.size(),
            complete: log.is_complete(),
            damage: log.damage().map(String::from),
            ended: false,
        })
    }

    /// The next record.
    pub fn next_record(&mut self) -> Result<Option<RecordEvent>, ReadError> {
        if let Some(reason) = self.damage.take() {
            return Ok(Some(RecordEvent::Damaged(reason)));
        }
        if self.ended {
            return Ok(None);
        }
        match self.scan.next_record(|_, _| true)? {
            Some(Scanned::Record(r)) => Ok(Some(RecordEvent::Record(r))),
            Some(Scanned::Truncated(at)) => {
                self.ended = true;
                Ok(Some(RecordEvent::Truncated(at)))
            }
            None => {
                self.ended = true;
                Ok((!self.complete).then_some(RecordEvent::Truncated(self.size)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_that_is_no_log_is_named_for_what_it_is() {
        for (head, needle) in [
            (&b""[..], "the file is empty"),
            (&b"# Video "[..], "a text file"),
            (&b"{\"a\": \xc3"[..], "a text file"),
            (&[0x28, 0xb5, 0x2f, 0xfd, 0, 0, 0, 0][..], "zstd -d"),
            (&[0x1f, 0x8b, 8, 0, 0, 0, 0, 0][..], "gunzip"),
            (&[0x89, b'P', b'N', b'G', 13, 10, 26, 10][..], "an image"),
            (
                &[0, 1, 2, 3, 0xfe, 5, 6, 7][..],
                "`00 01 02 03 fe 05 06 07`",
            ),
        ] {
            let reason = not_a_log(head);
            assert!(reason.contains(needle), "{head:?}: {reason}");
        }
    }
}
