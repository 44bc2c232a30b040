//! Writing a new log that holds every record of an input log unchanged (schemas and channels
//! with their ids, messages, metadata, attachments) plus new channels, atomically: the output is
//! written under a temporary name beside the destination and renamed when complete.

use std::collections::BTreeMap;
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};

use mcap::records::{op, MessageHeader, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::image_msg::{Family, ImageKind};
use crate::schemas::image_schema;
use crate::ReadError;

/// Why writing failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The file system refused.
    #[error("cannot write `{path}`")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP writer refused a record.
    #[error("cannot write `{path}`: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: mcap::McapError,
    },
    /// A new channel id collides with one of the input.
    #[error("the input uses channel id {0}, which ghlog needs for a new channel")]
    ChannelIdTaken(u16),
}

/// Label-channel topic base for a camera topic: `/camera/image_raw/compressed` ->
/// `/camera/image_raw` (the labels go to `<base>/pseudolabel`, `<base>/segmentation`, ...).
pub fn label_base(topic: &str) -> &str {
    topic.strip_suffix("/compressed").unwrap_or(topic)
}

/// A topic as a file-name part of a training sample: `/camera/image_raw/compressed` ->
/// `camera_image_raw_compressed` (samples are `<slug>_<log_time_ns>`).
pub fn sample_slug(topic: &str) -> String {
    topic
        .trim_matches('/')
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Writes a file whole or not at all: through `.<name>.<pid>.tmp` beside it, then a rename
/// (two processes writing the same file never share a temporary file).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    fs_err::write(&tmp, bytes)?;
    fs_err::rename(&tmp, path)
}

/// Temporary files that runs of the job `tag` left for `dest` (killed before their rename),
/// largest first: those whose writer is gone (their lock is free), never a file another run is
/// still writing.
pub fn partials_of(dest: &Path, tag: &str) -> Vec<PathBuf> {
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let prefix = format!(".{name}.{tag}.");
    let dir = match dest.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut found: Vec<(u64, PathBuf)> = std::fs::read_dir(&dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    let pid = n.strip_prefix(&prefix)?.strip_suffix(".tmp")?.to_string();
                    if pid.parse::<u32>().ok()? == std::process::id() {
                        return None;
                    }
                    let f = std::fs::File::open(e.path()).ok()?;
                    f.try_lock().ok()?;
                    Some((e.metadata().map(|m| m.len()).unwrap_or(0), e.path()))
                })
                .collect()
        })
        .unwrap_or_default();
    found.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    found.into_iter().map(|(_, p)| p).collect()
}

/// A log being written: a copy of an input plus new channels.
pub struct LogWriter {
    writer: Option<mcap::Writer<BufWriter<std::fs::File>>>,
    tmp: PathBuf,
    dest: PathBuf,
    /// Ids of new channels count down from here, away from the low ids recorders use.
    next_channel: u16,
    new_channels: BTreeMap<u16, String>,
    schemas: BTreeMap<(Family, ImageKind), u16>,
}

impl LogWriter {
    /// Starts writing `dest` (through `.<dest>.<pid>.tmp`), zstd-compressed chunks.
    pub fn create(dest: &Path) -> Result<Self, WriteError> {
        Self::create_tagged(dest, "")
    }

    /// [`LogWriter::create`] through `.<dest>.<tag>.<pid>.tmp` (a tag naming the job, so a
    /// later run of the same job can find what a killed one wrote: [`partials_of`]).
    pub fn create_tagged(dest: &Path, tag: &str) -> Result<Self, WriteError> {
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        // The process id in the name: two runs of the same job (a duplicated shard) never write
        // into one temporary file; whichever renames last wins, with a whole file.
        let tag = if tag.is_empty() {
            String::new()
        } else {
            format!("{tag}.")
        };
        let tmp = dest.with_file_name(format!(".{name}.{tag}{}.tmp", std::process::id()));
        let file = std::fs::File::create(&tmp).map_err(|source| WriteError::Io {
            path: tmp.clone(),
            source,
        })?;
        // Held until the file is closed (or the process dies): a later run resumes from, and
        // removes, only temporary files nobody holds (see `partials_of`).
        file.try_lock().map_err(|e| WriteError::Io {
            path: tmp.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
        // zstd level 1: output sizes measured equal to level 3's on pseudo-labelled logs, for
        // less CPU time taken from the models.
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            // Compressed on the writing thread: zstd's own worker threads would only compete
            // with the pipeline's for the same cores.
            .compression_threads(0)
            .library(concat!("ghlog ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|source| WriteError::Mcap {
                path: tmp.clone(),
                source,
            })?;
        Ok(Self {
            writer: Some(writer),
            tmp,
            dest: dest.to_path_buf(),
            next_channel: u16::MAX,
            new_channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
        })
    }

    fn w(&mut self) -> &mut mcap::Writer<BufWriter<std::fs::File>> {
        // Present until `finish` consumes it.
        self.writer
            .as_mut()
            .unwrap_or_else(|| unreachable!("LogWriter used after finish"))
    }

    fn mcap_err(&self, source: mcap::McapError) -> WriteError {
        WriteError::Mcap {
            path: self.tmp.clone(),
            source,
        }
    }

    /// Copies a record of the input: schemas, channels (same ids), messages, metadata,
    /// attachments. Index and summary records are rebuilt by the writer, so they are skipped.
    pub fn copy(&mut self, record: &Record<'_>) -> Result<(), WriteError> {
        let result = match record {
            Record::Schema { header, data } => self
                .w()
                .add_schema_with_id(header.id, &header.name, &header.encoding, data)
                .map(|_| ()),
            Record::Channel(c) => {
                if self.new_channels.contains_key(&c.id) {
                    return Err(WriteError::ChannelIdTaken(c.id));
                }
                self.w()
                    .add_channel_with_id(
                        c.id,
                        c.schema_id,
                        &c.topic,
                        &c.message_encoding,
                        &c.metadata,
                    )
                    .map(|_| ())
            }
            Record::Message { header, data } => self.w().write_to_known_channel(header, data),
            Record::Metadata(m) => self.w().write_metadata(m),
            Record::Attachment { header, data, .. } => self.w().attach(&mcap::Attachment {
                log_time: header.log_time,
                create_time: header.create_time,
                name: header.name.clone(),
                media_type: header.media_type.clone(),
                data: std::borrow::Cow::Borrowed(data),
            }),
            _ => Ok(()),
        };
        result.map_err(|e| self.mcap_err(e))
    }

    /// Adds an image channel of a family on a topic; returns its id.
    pub fn add_image_channel(
        &mut self,
        topic: &str,
        family: Family,
        kind: ImageKind,
    ) -> Result<u16, WriteError> {
        let schema_id = match self.schemas.get(&(family, kind)) {
            Some(id) => *id,
            None => {
                let s = image_schema(family, kind);
                let id = self
                    .w()
                    .add_schema(s.name, s.encoding, &s.data)
                    .map_err(|e| self.mcap_err(e))?;
                self.schemas.insert((family, kind), id);
                id
            }
        };
        let id = self.next_channel;
        self.next_channel -= 1;
        let encoding = image_schema(family, kind).message_encoding;
        self.w()
            .add_channel_with_id(id, schema_id, topic, encoding, &BTreeMap::new())
            .map_err(|e| self.mcap_err(e))?;
        self.new_channels.insert(id, topic.to_string());
        Ok(id)
    }

    /// Writes a message on a channel added with [`Self::add_image_channel`].
    pub fn write(&mut self, header: &MessageHeader, data: &[u8]) -> Result<(), WriteError> {
        self.w()
            .write_to_known_channel(header, data)
            .map_err(|e| self.mcap_err(e))
    }

    /// Writes a metadata record.
    pub fn metadata(
        &mut self,
        name: &str,
        values: BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        let m = mcap::records::Metadata {
            name: name.to_string(),
            metadata: values,
        };
        self.w().write_metadata(&m).map_err(|e| self.mcap_err(e))
    }

    /// Finishes the file and renames it into place.
    pub fn finish(mut self) -> Result<PathBuf, WriteError> {
        let mut writer = self
            .writer
            .take()
            .unwrap_or_else(|| unreachable!("finish called twice"));
        writer.finish().map_err(|e| self.mcap_err(e))?;
        let buf = writer.into_inner();
        let file = buf.into_inner().map_err(|e| WriteError::Io {
            path: self.tmp.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(|source| WriteError::Io {
            path: self.tmp.clone(),
            source,
        })?;
        std::fs::rename(&self.tmp, &self.dest).map_err(|source| WriteError::Io {
            path: self.dest.clone(),
            source,
        })?;
        Ok(self.dest.clone())
    }
}

impl Drop for LogWriter {
    /// An unfinished output (an error, a panic, Ctrl-C unwinding) leaves nothing behind.
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Every record of a file in order (records inside chunks included, the summary section left
/// out), read in a stream. A file cut short ends with [`RecordEvent::Truncated`].
pub struct RecordReader {
    path: PathBuf,
    file: std::io::BufReader<std::fs::File>,
    reader: LinearReader,
    fed: u64,
    size: u64,
    done: bool,
}

/// What [`RecordReader`] yields.
#[derive(Debug)]
pub enum RecordEvent {
    /// A record.
    Record(Record<'static>),
    /// The file ends inside a record after this many bytes.
    Truncated(u64),
}

impl RecordReader {
    /// Opens a file (its magic is checked by the reader).
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let file = std::fs::File::open(path).map_err(|source| ReadError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let size = file
            .metadata()
            .map_err(|source| ReadError::Io {
                path: path.to_path_buf(),
                source,
            })?
            .len();
        Ok(Self {
            path: path.to_path_buf(),
            file: std::io::BufReader::with_capacity(1 << 20, file),
            reader: LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_validate_chunk_crcs(true)
                    .with_record_length_limit(1 << 30),
            ),
            fed: 0,
            size,
            done: false,
        })
    }

    /// The next record.
    pub fn next_record(&mut self) -> Result<Option<RecordEvent>, ReadError> {
        loop {
            if self.done {
                return Ok(None);
            }
            let Some(event) = self.reader.next_event() else {
                self.done = true;
                return Ok(None);
            };
            match event {
                Ok(LinearReadEvent::ReadRequest(n)) => {
                    let buf = self.reader.insert(n);
                    let mut got = 0;
                    while got < buf.len() {
                        match self.file.read(&mut buf[got..]) {
                            Ok(0) => break,
                            Ok(k) => got += k,
                            Err(source) => {
                                return Err(ReadError::Io {
                                    path: self.path.clone(),
                                    source,
                                })
                            }
                        }
                    }
                    self.fed += got as u64;
                    self.reader.notify_read(got);
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    if opcode == op::DATA_END {
                        // The summary section repeats what came before.
                        self.done = true;
                        return Ok(None);
                    }
                    let record =
                        mcap::parse_record(opcode, data).map_err(|source| ReadError::Mcap {
                            path: self.path.clone(),
                            offset: self.fed,
                            source,
                        })?;
                    return Ok(Some(RecordEvent::Record(record.into_owned())));
                }
                Err(mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc)
                    if self.fed >= self.size =>
                {
                    self.done = true;
                    return Ok(Some(RecordEvent::Truncated(self.fed)));
                }
                Err(source) => {
                    self.done = true;
                    if matches!(source, mcap::McapError::BadMagic) {
                        return Err(ReadError::NotMcap {
                            path: self.path.clone(),
                            reason: "it does not start with the MCAP magic".into(),
                        });
                    }
                    return Err(ReadError::Mcap {
                        path: self.path.clone(),
                        offset: self.fed,
                        source,
                    });
                }
            }
        }
    }
}
