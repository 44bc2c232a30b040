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

use mcap::records::op;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::sans_io::message_reader::{MessageReadEvent, MessageReader};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use mcap::{Channel, McapError, Summary};

use crate::ReadError;

/// Records longer than this are refused instead of allocated (a corrupt length field would
/// otherwise ask for terabytes).
const RECORD_LENGTH_LIMIT: usize = 1 << 30;

/// One opened MCAP file and what its summary says, if it has one.
pub struct LogFile {
    path: PathBuf,
    size: u64,
    summary: Option<Summary>,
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
    /// Opens a file, checks its magic and reads its summary section when it has one.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let mut file = fs_err::File::open(path).map_err(|source| ReadError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let io_err = |source: std::io::Error| ReadError::Io {
            path: path.to_path_buf(),
            source,
        };
        let size = file.metadata().map_err(io_err)?.len();
        let mut magic = [0u8; 8];
        let got = read_up_to(&mut file, &mut magic).map_err(io_err)?;
        if got < 8 || magic != mcap::MAGIC {
            let head: Vec<String> = magic[..got].iter().map(|b| format!("{b:02x}")).collect();
            return Err(ReadError::NotMcap {
                path: path.to_path_buf(),
                reason: if got == 0 {
                    "the file is empty".into()
                } else {
                    format!(
                        "it starts with `{}`, not the MCAP magic `89 4d 43 41 50 30 0d 0a`",
                        head.join(" ")
                    )
                },
            });
        }
        // A file without a readable footer and summary (cut short, or a footer that points
        // nowhere) is still readable by a linear scan, which reports what is wrong with it.
        let summary = read_summary(file.file_mut(), size).ok().flatten();
        Ok(Self {
            path: path.to_path_buf(),
            size,
            summary,
        })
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

    /// The metadata record `name` (its key-value pairs), read through the summary's metadata
    /// index; `None` when the file has no summary or no such record.
    pub fn metadata(
        &self,
        name: &str,
    ) -> Result<Option<std::collections::BTreeMap<String, String>>, ReadError> {
        let Some(index) = self
            .summary
            .as_ref()
            .and_then(|s| s.metadata_indexes.iter().find(|m| m.name == name))
        else {
            return Ok(None);
        };
        let io_err = |source: std::io::Error| ReadError::Io {
            path: self.path.clone(),
            source,
        };
        if index.length > RECORD_LENGTH_LIMIT as u64 || index.offset + index.length > self.size {
            return Err(ReadError::Mcap {
                path: self.path.clone(),
                offset: index.offset,
                source: McapError::BadIndex,
            });
        }
        let mut file = fs_err::File::open(&self.path).map_err(io_err)?;
        file.seek(SeekFrom::Start(index.offset)).map_err(io_err)?;
        let mut buf = vec![0u8; index.length as usize];
        file.read_exact(&mut buf).map_err(io_err)?;
        let local = mcap::records::MetadataIndex {
            offset: 0,
            length: index.length,
            name: index.name.clone(),
        };
        let m = mcap::read::metadata(&buf, &local).map_err(|source| ReadError::Mcap {
            path: self.path.clone(),
            offset: index.offset,
            source,
        })?;
        Ok(Some(m.metadata))
    }

    /// Whether reads go through the chunk index (otherwise they are a linear scan).
    pub fn is_indexed(&self) -> bool {
        self.summary
            .as_ref()
            .is_some_and(|s| !s.chunk_indexes.is_empty())
    }
}

fn read_up_to(file: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match file.read(&mut buf[got..])? {
            0 => break,
            n => got += n,
        }
    }
    Ok(got)
}

fn read_summary(file: &mut std::fs::File, size: u64) -> Result<Option<Summary>, McapError> {
    let mut reader = SummaryReader::new_with_options(
        mcap::sans_io::summary_reader::SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(RECORD_LENGTH_LIMIT),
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
}

/// Several MCAP files (a split bag, or logs given together) read as one timeline.
#[derive(Debug)]
pub struct LogSet {
    files: Vec<LogFile>,
}

impl LogSet {
    /// Opens files and directories; a directory contributes its `*.mcap` files, sorted by name
    /// (rosbag2 names its splits `<bag>_0.mcap`, `<bag>_1.mcap`, ...).
    pub fn open(inputs: &[PathBuf]) -> Result<Self, ReadError> {
        let mut paths = Vec::new();
        for input in inputs {
            if input.is_dir() {
                let mut found: Vec<PathBuf> = fs_err::read_dir(input)
                    .map_err(|e| ReadError::Open {
                        path: input.clone(),
                        source: e,
                    })?
                    .filter_map(|entry| entry.ok().map(|e| e.path()))
                    .filter(|p| p.extension().is_some_and(|e| e == "mcap") && p.is_file())
                    .collect();
                if found.is_empty() {
                    return Err(ReadError::EmptyDirectory {
                        path: input.clone(),
                    });
                }
                found.sort_by_key(|p| natural_key(p));
                paths.extend(found);
            } else {
                paths.push(input.clone());
            }
        }
        let files = paths
            .iter()
            .map(|p| LogFile::open(p))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { files })
    }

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
fn natural_key(p: &Path) -> Vec<(String, u64)> {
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
        loop {
            match self.streams[i].next_event()? {
                None => return Ok(()),
                Some(ReadEvent::Message(m)) => {
                    let order = self.streams[i].yielded;
                    self.heads.push(std::cmp::Reverse((m.log_time, i, order)));
                    self.streams[i].head = Some(Head { message: m });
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
        let head = self.streams[i].head.take()?;
        if let Err(e) = self.advance(i) {
            self.error = Some(e);
        }
        Some(Ok(ReadEvent::Message(head.message)))
    }
}

enum Mode {
    Indexed {
        /// Chunk indexes still to read, in message start time order.
        chunks: VecDeque<mcap::records::ChunkIndex>,
        channels: HashMap<u16, Arc<Channel<'static>>>,
        wanted: Option<HashSet<u16>>,
        ready: VecDeque<LogMessage>,
    },
    Linear {
        reader: Box<MessageReader>,
        fed: u64,
        done: bool,
        /// The filter's verdict per channel id, computed once.
        verdicts: HashMap<u16, bool>,
    },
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
                let mut chunks: Vec<_> = summary
                    .chunk_indexes
                    .iter()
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
                    channels: summary.channels.clone(),
                    wanted,
                    ready: VecDeque::new(),
                }
            }
            _ => Mode::Linear {
                reader: Box::new(MessageReader::new_with_options(
                    LinearReaderOptions::default()
                        .with_validate_chunk_crcs(true)
                        .with_record_length_limit(RECORD_LENGTH_LIMIT),
                )),
                fed: 0,
                done: false,
                verdicts: HashMap::new(),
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

    fn mcap_error(&self, offset: u64, source: McapError) -> ReadError {
        ReadError::Mcap {
            path: self.log.path.clone(),
            offset,
            source,
        }
    }

    fn next_event(&mut self) -> Result<Option<ReadEvent>, ReadError> {
        let event = match &mut self.mode {
            Mode::Indexed { .. } => self.next_indexed()?.map(ReadEvent::Message),
            Mode::Linear { .. } => self.next_linear()?,
        };
        if matches!(event, Some(ReadEvent::Message(_))) {
            self.yielded += 1;
        }
        Ok(event)
    }

    fn next_indexed(&mut self) -> Result<Option<LogMessage>, ReadError> {
        loop {
            let Mode::Indexed { chunks, ready, .. } = &mut self.mode else {
                return Ok(None);
            };
            if let Some(m) = ready.pop_front() {
                return Ok(Some(m));
            }
            let Some(chunk) = chunks.pop_front() else {
                return Ok(None);
            };
            self.load_chunk(&chunk)?;
        }
    }

    /// Reads one chunk record, lets the linear reader check its CRC and decompress it, and
    /// queues its wanted messages sorted by log time.
    fn load_chunk(&mut self, chunk: &mcap::records::ChunkIndex) -> Result<(), ReadError> {
        let offset = chunk.chunk_start_offset;
        let len = usize::try_from(chunk.chunk_length)
            .ok()
            .filter(|&l| l <= RECORD_LENGTH_LIMIT)
            .ok_or_else(|| self.mcap_error(offset, McapError::ChunkTooLarge(chunk.chunk_length)))?;
        let io_err = |source| ReadError::Io {
            path: self.log.path.clone(),
            source,
        };
        self.file.seek(SeekFrom::Start(offset)).map_err(io_err)?;
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_skip_end_magic(true)
                .with_validate_chunk_crcs(true)
                .with_record_length_limit(RECORD_LENGTH_LIMIT),
        );
        let mut remaining = len;
        let mut found = Vec::new();
        let (index, filter) = (self.index, &self.filter);
        let Mode::Indexed {
            channels, wanted, ..
        } = &self.mode
        else {
            return Ok(());
        };
        while let Some(event) = reader.next_event() {
            let event = event.map_err(|e| ReadError::Mcap {
                path: self.log.path.clone(),
                offset,
                source: e,
            })?;
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(remaining);
                    let buf = reader.insert(n);
                    let got = read_up_to(&mut self.file, buf).map_err(|source| ReadError::Io {
                        path: self.log.path.clone(),
                        source,
                    })?;
                    remaining -= got;
                    reader.notify_read(got);
                }
                LinearReadEvent::Record {
                    opcode: op::MESSAGE,
                    data,
                } => {
                    let record =
                        mcap::parse_record(op::MESSAGE, data).map_err(|e| ReadError::Mcap {
                            path: self.log.path.clone(),
                            offset,
                            source: e,
                        })?;
                    let mcap::records::Record::Message { header, data } = record else {
                        continue;
                    };
                    if wanted
                        .as_ref()
                        .is_some_and(|w| !w.contains(&header.channel_id))
                        || !filter.wants_time(header.log_time)
                    {
                        continue;
                    }
                    let channel = channels.get(&header.channel_id).cloned().ok_or_else(|| {
                        ReadError::Mcap {
                            path: self.log.path.clone(),
                            offset,
                            source: McapError::UnknownChannel(header.sequence, header.channel_id),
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
                LinearReadEvent::Record { .. } => {}
            }
        }
        found.sort_by_key(|m| m.log_time);
        if let Mode::Indexed { ready, .. } = &mut self.mode {
            ready.extend(found);
        }
        Ok(())
    }

    fn next_linear(&mut self) -> Result<Option<ReadEvent>, ReadError> {
        loop {
            let Mode::Linear {
                reader,
                fed,
                done,
                verdicts,
            } = &mut self.mode
            else {
                return Ok(None);
            };
            if *done {
                return Ok(None);
            }
            let Some(event) = reader.next_event() else {
                *done = true;
                return Ok(None);
            };
            match event {
                Ok(MessageReadEvent::ReadRequest(need)) => {
                    let buf = reader.insert(need);
                    let got = read_up_to(&mut self.file, buf).map_err(|source| ReadError::Io {
                        path: self.log.path.clone(),
                        source,
                    })?;
                    *fed += got as u64;
                    reader.notify_read(got);
                }
                Ok(MessageReadEvent::Message(m)) => {
                    let filter = &self.filter;
                    let wanted = *verdicts
                        .entry(m.channel.id)
                        .or_insert_with(|| filter.wants_channel(&m.channel));
                    if !wanted || !filter.wants_time(m.log_time) {
                        continue;
                    }
                    return Ok(Some(ReadEvent::Message(LogMessage {
                        file: self.index,
                        channel: m.channel,
                        sequence: m.sequence,
                        log_time: m.log_time,
                        publish_time: m.publish_time,
                        data: m.data.into_owned(),
                    })));
                }
                Err(McapError::UnexpectedEof | McapError::UnexpectedEoc)
                    if *fed >= self.log.size =>
                {
                    *done = true;
                    let messages = self.yielded;
                    return Ok(Some(ReadEvent::Truncated {
                        path: self.log.path.clone(),
                        offset: *fed,
                        messages,
                        reason: "the file ends in the middle of a record (recording cut short?)"
                            .into(),
                    }));
                }
                Err(e) => {
                    let offset = *fed;
                    *done = true;
                    return Err(self.mcap_error(offset, e));
                }
            }
        }
    }
}
