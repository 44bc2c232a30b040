//! Writing a new log that holds every record of an input log unchanged (schemas and channels
//! with their ids, messages, metadata, attachments) plus new channels, atomically: the output is
//! written under a temporary name beside the destination and renamed when complete.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record};

use crate::image_msg::{Family, ImageKind};
use crate::schemas::image_schema;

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
    /// The output appeared while it was written (another run) and `--overwrite` was not given.
    #[error("`{0}` exists: another run wrote it first (pass `--overwrite` to replace it)")]
    Exists(PathBuf),
    /// A new channel id collides with one of the input.
    #[error("the input uses channel id {0}, which ghlog needs for a new channel")]
    ChannelIdTaken(u16),
}

impl WriteError {
    /// How this failure should be treated: the file system's trouble, worth a retry.
    pub fn failure(&self) -> crate::Failure {
        crate::Failure::Retry
    }
}

/// The metadata record rosbag2 writes into its MCAP files.
pub const ROSBAG2_METADATA: &str = "rosbag2";

/// A log being written: a copy of an input plus new channels.
pub struct LogWriter {
    writer: Option<mcap::Writer<BufWriter<std::fs::File>>>,
    /// The temporary file; removed when the writer is dropped unfinished.
    tmp: Option<ghlog_output::TempFile>,
    tmp_path: PathBuf,
    overwrite: bool,
    /// Ids of new channels count down from here, away from the low ids recorders use.
    next_channel: u16,
    new_channels: BTreeMap<u16, String>,
    /// Channel ids of the input (from its summary, and as its channel records are copied):
    /// never given to a new channel.
    input_channels: std::collections::BTreeSet<u16>,
    schemas: BTreeMap<(Family, ImageKind), u16>,
}

impl LogWriter {
    /// Starts writing `dest` (through a temporary file beside it), zstd-compressed chunks; it
    /// is published without replacing a file that is there.
    pub fn create(dest: &Path) -> Result<Self, WriteError> {
        Self::create_tagged(dest, "", false, "")
    }

    /// [`LogWriter::create`] through `.<dest>.<tag>.<pid>.tmp` (a tag naming the job, so a
    /// later run of the same job can find what a killed one wrote: [`ghlog_output::partials_of`]); `overwrite`
    /// lets [`LogWriter::finish`] replace an existing `dest`; `profile` is the input's header
    /// profile (`ros2`, ...), which the copy keeps so that ROS tools read it as they read the
    /// input.
    pub fn create_tagged(
        dest: &Path,
        tag: &str,
        overwrite: bool,
        profile: &str,
    ) -> Result<Self, WriteError> {
        // The process id in the name: two runs of the same job (a duplicated shard) never write
        // into one temporary file; without `overwrite` the second to finish fails.
        let mut tmp = ghlog_output::TempFile::create(dest, tag).map_err(|e| match e {
            ghlog_output::OutputError::Io { path, source } => WriteError::Io { path, source },
            other => WriteError::Io {
                path: dest.to_path_buf(),
                source: std::io::Error::other(other.to_string()),
            },
        })?;
        let tmp_path = tmp.path().to_path_buf();
        let file = tmp.file().try_clone().map_err(|source| WriteError::Io {
            path: tmp_path.clone(),
            source,
        })?;
        // zstd level 1: output sizes measured equal to level 3's on pseudo-labelled logs, for
        // less CPU time taken from the models.
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            // Compressed on the writing thread: zstd's own worker threads would only compete
            // with the pipeline's for the same cores.
            .compression_threads(0)
            .profile(profile)
            .library(concat!("ghlog ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|source| WriteError::Mcap {
                path: tmp_path.clone(),
                source,
            })?;
        Ok(Self {
            writer: Some(writer),
            tmp: Some(tmp),
            tmp_path,
            overwrite,
            next_channel: u16::MAX,
            new_channels: BTreeMap::new(),
            input_channels: Default::default(),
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
            path: self.tmp_path.clone(),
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
                self.input_channels.insert(c.id);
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
            // rosbag2's record describes the input's messages and topics (counts, duration);
            // copied, it would misdescribe the output, so it is dropped (ROS 2 tools read the
            // output's own summary instead).
            Record::Metadata(m) if m.name == ROSBAG2_METADATA => Ok(()),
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

    /// Channel ids the input uses (its summary's): new channels never take them, even when the
    /// input's channel records come after the new channel is added.
    pub fn reserve_input_channels(&mut self, ids: impl IntoIterator<Item = u16>) {
        self.input_channels.extend(ids);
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
        // Counting down from the top, past every id the input uses (a log ghlog wrote before
        // has its own label channels there).
        let mut id = self.next_channel;
        while self.input_channels.contains(&id) || self.new_channels.contains_key(&id) {
            id = id.checked_sub(1).ok_or(WriteError::ChannelIdTaken(0))?;
        }
        self.next_channel = id.saturating_sub(1);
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

    /// Finishes the file and publishes it under its name (without `overwrite`, never over a
    /// file that appeared meanwhile: [`WriteError::Exists`]).
    pub fn finish(mut self) -> Result<PathBuf, WriteError> {
        let mut writer = self
            .writer
            .take()
            .unwrap_or_else(|| unreachable!("finish called twice"));
        writer.finish().map_err(|e| self.mcap_err(e))?;
        let buf = writer.into_inner();
        buf.into_inner().map_err(|e| WriteError::Io {
            path: self.tmp_path.clone(),
            source: e.into_error(),
        })?;
        let overwrite = self.overwrite;
        let mut tmp = self
            .tmp
            .take()
            .unwrap_or_else(|| unreachable!("finish called twice"));
        // A long run's output reaches the disk before it gets its name.
        tmp.sync().map_err(|e| match e {
            ghlog_output::OutputError::Io { path, source } => WriteError::Io { path, source },
            other => WriteError::Io {
                path: self.tmp_path.clone(),
                source: std::io::Error::other(other.to_string()),
            },
        })?;
        tmp.publish(overwrite).map_err(|e| match e {
            ghlog_output::OutputError::Exists(p) => WriteError::Exists(p),
            ghlog_output::OutputError::Io { path, source } => WriteError::Io { path, source },
            ghlog_output::OutputError::IsInput(p) => WriteError::Exists(p),
        })
    }
}
