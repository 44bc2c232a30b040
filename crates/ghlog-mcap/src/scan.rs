//! The one read loop over MCAP records, shared by every reader: the linear scan of a file's data
//! section ([`crate::read::LogSet`] on files without a usable index, [`crate::read::RecordReader`]
//! for the copy that `pseudolabel` and `segment` write) and the read of each chunk that an indexed
//! [`crate::read::LogSet`] seeks to, so every command gives the same verdict on the same bytes:
//!
//! - the file ends inside a record (a recording cut short): every complete record before the
//!   cut, then [`Scanned::Truncated`], a warning;
//! - anything else that is wrong (a CRC mismatch, a record that does not parse, a record longer
//!   than its chunk): an error naming the file and the byte offset, after every record before it.
//!
//! Memory is bounded by what the file can hold: a read never asks for more bytes than are left
//! in the file (or the chunk), and no record may be longer than [`record_limit`] of the file.

use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::McapError;

use crate::bag_dir::Payloads;
use crate::bounds::{read_up_to, record_limit};
use crate::ReadError;

/// What a scan yields.
#[derive(Debug)]
pub enum Scanned {
    /// A record of the data section (records inside chunks included).
    Record(Record<'static>),
    /// The file ends inside a record after this many bytes.
    Truncated(u64),
}

/// What a scan reads: a whole file, or one chunk record of it.
#[derive(Debug, Clone, Copy)]
enum Span {
    /// The data section of a whole file.
    File {
        /// The file ends with the MCAP magic: it was not cut, so a record running past its end
        /// is a bad length field, not a recording cut short.
        complete: bool,
    },
    /// One chunk record starting at this offset (an index said so, and the file holds it
    /// whole): every fault inside is reported at the chunk's offset.
    Chunk { at: u64 },
}

/// A linear scan of one file up to its data end, or of one chunk of it.
///
/// The `mcap` crate's reader (0.26) subtracts an uncompressed chunk's inner record's length
/// from what is left of its chunk without a check, so a length running past the chunk would
/// wrap around and read what follows the chunk as its records, past its CRC check. So the
/// reader never sees bytes past a chunk: in a scan, chunks are read whole (at most
/// [`record_limit`] bytes) and their records expanded from memory by a reader of their own, up
/// to the first record of an uncompressed chunk that does not fit in it (then an error); a chunk
/// span feeds its reader the chunk's bytes and no more, so such a record meets the end of its
/// input (the same error, after the same records).
pub struct Scan<R = std::io::BufReader<std::fs::File>> {
    path: PathBuf,
    file: R,
    /// The reader of the file's top-level records (chunks emitted whole, to be expanded by
    /// `inner`), or of the one chunk of a chunk span (expanded by it, as it reads).
    outer: LinearReader,
    /// The chunk whose records are being yielded (scans only).
    inner: Option<Expanding>,
    limit: usize,
    /// The offset in the file of the next byte to read.
    fed: u64,
    /// The offset where the scan's bytes end.
    end: u64,
    span: Span,
    done: bool,
    /// A log that is not MCAP (a `.db3`, a ROS 1 bag), read as the records it holds.
    foreign: Option<crate::foreign::Records>,
    /// How its messages' bytes are stored (a rosbag2 bag may compress each message).
    payloads: Payloads,
}

/// One chunk record in memory and the reader of its records.
struct Expanding {
    reader: LinearReader,
    /// The chunk record: opcode, length, body.
    bytes: Vec<u8>,
    /// Bytes of it handed to the reader.
    fed: usize,
    /// Where its faults are reported.
    at: u64,
    /// What is wrong after the records it holds: an uncompressed chunk with a record that runs
    /// past its end is cut before that record, so the records before it are read as a streaming
    /// reader reads them, and this is the error after them.
    overrun: Option<String>,
}

/// What went wrong below the scan, before it is named with the file.
enum Fault {
    Io(std::io::Error),
    Mcap(McapError),
    Corrupt(String),
}

/// One record, or a chunk to expand, or the data end.
enum Raw {
    Record(Record<'static>),
    Chunk(Vec<u8>),
    DataEnd,
}

/// A zstd frame decompressed, refused past `limit` bytes (read in a stream: a frame that claims
/// a huge size costs only what it really expands to, up to the limit).
fn unzstd(data: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    let decoder = zstd::stream::read::Decoder::new(data).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    decoder
        .take(limit as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| e.to_string())?;
    if out.len() > limit {
        return Err(format!("it expands past {limit} bytes"));
    }
    Ok(out)
}

/// Whether a file of `size` bytes ends with the MCAP magic.
pub fn ends_with_magic(file: &mut std::fs::File, size: u64) -> std::io::Result<bool> {
    use std::io::{Seek as _, SeekFrom};
    if size < 16 {
        return Ok(false);
    }
    let mut tail = [0u8; 8];
    file.seek(SeekFrom::Start(size - 8))?;
    let got = read_up_to(file, &mut tail)?;
    file.seek(SeekFrom::Start(0))?;
    Ok(got == 8 && tail == mcap::MAGIC)
}

impl Scan {
    /// Starts scanning a file (its magic is checked by the scan; a ROS 2 `.db3` or a ROS 1 bag
    /// is read as the records it holds, [`crate::foreign`]).
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let size = crate::require_file(path)?;
        let mut file = std::fs::File::open(path).map_err(|source| ReadError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let foreign = crate::foreign::Kind::of(&mut file)
            .map_err(|source| ReadError::Io {
                path: path.to_path_buf(),
                source,
            })?
            .map(|kind| crate::foreign::Records::open(path, kind))
            .transpose()?;
        let complete = ends_with_magic(&mut file, size).map_err(|source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let limit = record_limit(size);
        Ok(Self {
            path: path.to_path_buf(),
            file: std::io::BufReader::with_capacity(1 << 20, file),
            outer: LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_emit_chunks(true)
                    .with_record_length_limit(limit),
            ),
            inner: None,
            limit,
            fed: 0,
            end: size,
            span: Span::File { complete },
            done: false,
            foreign,
            payloads: crate::bag_dir::payloads_of(path),
        })
    }
}

impl<R: Read> Scan<R> {
    /// Scans the chunk record of `len` bytes at offset `at` of the `size`-byte file at `path`,
    /// read from `file`, which must stand at `at`: its CRC is checked and its records are
    /// yielded decompressed (and its messages' bytes, where `payloads` says they are stored
    /// compressed).
    pub fn chunk(
        path: &Path,
        file: R,
        [size, at, len]: [u64; 3],
        payloads: Payloads,
    ) -> Result<Self, ReadError> {
        let limit = record_limit(size);
        if usize::try_from(len).map_or(true, |l| l > limit) {
            return Err(ReadError::Mcap {
                path: path.to_path_buf(),
                offset: at,
                cause: McapError::ChunkTooLarge(len),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            file,
            // Its bytes end at the chunk's end: a record running past it finds the end of the
            // input, not the records after the chunk.
            outer: chunk_reader(limit),
            inner: None,
            limit,
            fed: at,
            end: at.saturating_add(len),
            span: Span::Chunk { at },
            done: false,
            foreign: None,
            payloads,
        })
    }

    /// The offset in the file of the next byte to read.
    pub fn offset(&self) -> u64 {
        self.fed
    }

    /// The next record for which `keep(opcode, body)` holds (others are passed over without a
    /// copy), a message with its bytes as serialized (decompressed where the bag compressed
    /// each message); `None` at the data end.
    pub fn next_record(
        &mut self,
        keep: impl FnMut(u8, &[u8]) -> bool,
    ) -> Result<Option<Scanned>, ReadError> {
        let next = self.next_stored(keep)?;
        let Some(Scanned::Record(Record::Message { header, data })) = next else {
            return Ok(next);
        };
        let data = match self.payloads {
            Payloads::Plain => data,
            Payloads::Zstd => {
                let bytes = unzstd(&data, self.limit).map_err(|reason| ReadError::Corrupt {
                    path: self.path.clone(),
                    offset: self.fed,
                    reason: format!(
                        "the message on channel {} at log time {} does not decompress (the bag's `metadata.yaml` says each message is zstd-compressed): {reason}",
                        header.channel_id, header.log_time
                    ),
                })?;
                std::borrow::Cow::Owned(bytes)
            }
        };
        Ok(Some(Scanned::Record(Record::Message { header, data })))
    }

    /// [`Scan::next_record`] with messages' bytes as the file stores them.
    fn next_stored(
        &mut self,
        mut keep: impl FnMut(u8, &[u8]) -> bool,
    ) -> Result<Option<Scanned>, ReadError> {
        if let Some(records) = &mut self.foreign {
            return Ok(match records.next(&mut keep)? {
                Some(crate::bag_record::Item::Record(r)) => Some(Scanned::Record(r)),
                Some(crate::bag_record::Item::Truncated(at)) => Some(Scanned::Truncated(at)),
                None => None,
            });
        }
        loop {
            if self.done {
                return Ok(None);
            }
            if let Some(chunk) = &mut self.inner {
                let (bytes, fed) = (&chunk.bytes, &mut chunk.fed);
                let from_memory = |buf: &mut [u8]| {
                    let rest = bytes.get(*fed..).unwrap_or_default();
                    let n = buf.len().min(rest.len());
                    if let (Some(to), Some(from)) = (buf.get_mut(..n), rest.get(..n)) {
                        to.copy_from_slice(from);
                    }
                    *fed += n;
                    Ok(n)
                };
                match next_raw(&mut chunk.reader, from_memory, &mut keep) {
                    Ok(Some(Raw::Record(r))) => return Ok(Some(Scanned::Record(r))),
                    // The chunk's records are done (a chunk holds no chunk and no data end).
                    Ok(Some(Raw::Chunk(_) | Raw::DataEnd) | None) => {
                        if let Some(reason) = chunk.overrun.take() {
                            let at = chunk.at;
                            self.done = true;
                            return Err(self.error(at, Fault::Corrupt(reason)));
                        }
                        self.inner = None;
                    }
                    Err(fault) => {
                        let at = chunk.at;
                        self.done = true;
                        return Err(self.error(at, fault));
                    }
                }
                continue;
            }
            let (file, fed, end) = (&mut self.file, &mut self.fed, self.end);
            let from_file = |buf: &mut [u8]| {
                // Never more than the file still holds: a huge length field asks for bytes
                // that are not there, and gets the end of the file instead.
                let left = usize::try_from(end.saturating_sub(*fed)).unwrap_or(usize::MAX);
                let n = buf.len().min(left);
                let got = read_up_to(file, buf.get_mut(..n).unwrap_or_default())?;
                *fed += got as u64;
                Ok(got)
            };
            let complete = matches!(self.span, Span::File { complete: true });
            match next_raw(&mut self.outer, from_file, &mut keep) {
                Ok(Some(Raw::Record(r))) => return Ok(Some(Scanned::Record(r))),
                Ok(Some(Raw::Chunk(bytes))) => {
                    let at = self.fed;
                    self.inner = Some(expanding(bytes, at, self.limit));
                }
                // The summary section repeats what came before; what is wrong with it is
                // judged once, by `LogFile::open`.
                Ok(Some(Raw::DataEnd) | None) => {
                    self.done = true;
                    return Ok(None);
                }
                // A chunk span ends at its chunk's end, which a record ran past; or the file
                // ended inside the chunk.
                Err(Fault::Mcap(McapError::UnexpectedEof))
                    if matches!(self.span, Span::Chunk { .. }) =>
                {
                    self.done = true;
                    let fault = if self.fed >= self.end {
                        Fault::Corrupt("a record in the chunk runs past the chunk's end".into())
                    } else {
                        Fault::Mcap(McapError::UnexpectedEof)
                    };
                    return Err(self.error(self.fed, fault));
                }
                // The file ended inside a record (every byte was read): a cut, not corruption,
                // unless the file's end magic says nothing was cut.
                Err(Fault::Mcap(McapError::UnexpectedEof)) if self.fed >= self.end && complete => {
                    self.done = true;
                    return Err(ReadError::Corrupt {
                        path: self.path.clone(),
                        offset: self.fed,
                        reason: "a record runs past the end of the file, which ends with its \
                                 closing magic (a bad length field, not a recording cut short)"
                            .into(),
                    });
                }
                Err(Fault::Mcap(McapError::UnexpectedEof)) if self.fed >= self.end => {
                    self.done = true;
                    return Ok(Some(Scanned::Truncated(self.fed)));
                }
                Err(Fault::Mcap(McapError::BadMagic)) => {
                    self.done = true;
                    return Err(ReadError::NotMcap {
                        path: self.path.clone(),
                        reason: "it does not start with the MCAP magic".into(),
                    });
                }
                // Anything else, a record running past the end of its (complete) chunk
                // included, is corruption.
                Err(fault) => {
                    self.done = true;
                    return Err(self.error(self.fed, fault));
                }
            }
        }
    }

    /// A fault at `offset` of the file, named with it (at the chunk for a chunk span).
    fn error(&self, offset: u64, fault: Fault) -> ReadError {
        let offset = match self.span {
            Span::Chunk { at } => at,
            Span::File { .. } => offset,
        };
        let path = self.path.clone();
        match fault {
            Fault::Io(source) => ReadError::Io { path, source },
            Fault::Mcap(cause) => ReadError::Mcap {
                path,
                offset,
                cause,
            },
            Fault::Corrupt(reason) => ReadError::Corrupt {
                path,
                offset,
                reason,
            },
        }
    }
}

/// Drives `reader` with bytes from `read` (which fills a buffer and says how many bytes it put
/// there; 0 at the end) to its next record for which `keep` holds, a chunk record (copied) or
/// the data end; `None` when its input ends between records.
fn next_raw(
    reader: &mut LinearReader,
    mut read: impl FnMut(&mut [u8]) -> std::io::Result<usize>,
    keep: &mut impl FnMut(u8, &[u8]) -> bool,
) -> Result<Option<Raw>, Fault> {
    loop {
        let Some(event) = reader.next_event() else {
            return Ok(None);
        };
        match event.map_err(Fault::Mcap)? {
            LinearReadEvent::ReadRequest(need) => {
                let got = read(reader.insert(need)).map_err(Fault::Io)?;
                reader.notify_read(got);
            }
            LinearReadEvent::Record { opcode, data } => match opcode {
                op::DATA_END => return Ok(Some(Raw::DataEnd)),
                op::CHUNK => return Ok(Some(Raw::Chunk(chunk_record(data)))),
                _ if !keep(opcode, data) => {}
                _ => {
                    let record = mcap::parse_record(opcode, data).map_err(Fault::Mcap)?;
                    return Ok(Some(Raw::Record(record.into_owned())));
                }
            },
        }
    }
}

/// The records of a chunk body whose compression is none (`None` for a compressed chunk, or a
/// header the `mcap` reader will refuse itself): read by hand, since the `mcap` crate's record
/// parser reserves a string's declared length before reading it.
fn uncompressed_records(body: &[u8]) -> Option<&[u8]> {
    // Start and end time, uncompressed size (8 bytes each), CRC (4), compression (length, bytes),
    // records length (8), records.
    let u32_at = |at: usize| {
        body.get(at..at + 4)?
            .try_into()
            .ok()
            .map(u32::from_le_bytes)
    };
    let compression = usize::try_from(u32_at(28)?).ok()?;
    if compression != 0 {
        return None;
    }
    let records_len = body.get(32..40)?.try_into().ok().map(u64::from_le_bytes)?;
    let records_len = usize::try_from(records_len).ok()?;
    body.get(40..40usize.checked_add(records_len)?)
}

/// A chunk record (opcode, length, body) from its body.
fn chunk_record(body: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(9 + body.len());
    bytes.push(op::CHUNK);
    bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
    bytes.extend_from_slice(body);
    bytes
}

/// The reader of a chunk record's records. Those of an uncompressed chunk are checked to fit
/// in it first (every record's 9 bytes of opcode and length, then its body, must end inside the
/// chunk's records); if one does not, the chunk is cut before it (without its CRC, which covers
/// the bytes cut off) and the reader ends with that error.
fn expanding(mut bytes: Vec<u8>, at: u64, limit: usize) -> Expanding {
    let mut overrun = None;
    if let Some(records) = uncompressed_records(bytes.get(9..).unwrap_or_default()) {
        let total = records.len();
        let mut fit = 0;
        while let Some(rest) = records.get(fit..).filter(|r| !r.is_empty()) {
            let len = rest
                .get(1..9)
                .and_then(|b| b.try_into().ok())
                .map(u64::from_le_bytes)
                .and_then(|l| usize::try_from(l).ok())
                .and_then(|l| l.checked_add(9))
                .filter(|&l| l <= rest.len());
            let Some(len) = len else {
                overrun = Some(format!(
                    "a record in the chunk runs past the chunk's end ({} of its {total} bytes \
                     of records left)",
                    rest.len()
                ));
                break;
            };
            fit += len;
        }
        if overrun.is_some() {
            cut_uncompressed_chunk(&mut bytes, fit);
        }
    }
    Expanding {
        reader: chunk_reader(limit),
        bytes,
        fed: 0,
        at,
        overrun,
    }
}

/// A reader of a chunk record's records (no magic around it), CRC-checked.
fn chunk_reader(limit: usize) -> LinearReader {
    LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(limit),
    )
}

/// Cuts an uncompressed chunk record (opcode, length, body) to the first `fit` bytes of its
/// records: its length, uncompressed size and records length say so, and its CRC is 0 (none).
fn cut_uncompressed_chunk(bytes: &mut Vec<u8>, fit: usize) {
    // Opcode and length (9), start and end time (16), then the uncompressed size, CRC,
    // compression "" (4) and records length; the records start at 9 + 40.
    let fit64 = fit as u64;
    bytes.truncate(49 + fit);
    let body_len = (40 + fit) as u64;
    for (range, value) in [(1..9, body_len), (25..33, fit64), (41..49, fit64)] {
        if let Some(field) = bytes.get_mut(range) {
            field.copy_from_slice(&value.to_le_bytes());
        }
    }
    if let Some(crc) = bytes.get_mut(33..37) {
        crc.copy_from_slice(&[0; 4]);
    }
}
