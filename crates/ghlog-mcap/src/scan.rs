//! The one linear read of a file's data section, shared by every reader that scans
//! ([`crate::read::LogSet`] on files without a usable index, [`crate::write::RecordReader`] for
//! the copy that `pseudolabel` and `segment` write), so every command gives the same verdict on
//! the same bytes:
//!
//! - the file ends inside a record (a recording cut short): every complete record before the
//!   cut, then [`Scanned::Truncated`], a warning;
//! - anything else that is wrong (a CRC mismatch, a record that does not parse, a record longer
//!   than its chunk): an error naming the file and the byte offset, after every record before it.
//!
//! Memory is bounded by what the file can hold: a read never asks for more bytes than are left
//! in the file, and no record may be longer than [`record_limit`] of the file.

use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::McapError;

use crate::ReadError;

/// No record is longer than this, whatever the file.
const RECORD_LENGTH_CAP: u64 = 1 << 30;
/// Records inside compressed chunks may be longer than a small file (a flat image compresses
/// well): up to this much is allowed whatever the file's size.
const COMPRESSED_ALLOWANCE: u64 = 64 << 20;

/// The longest record a file of `size` bytes can hold: its size (or, for the records that
/// compressed chunks expand to, 64 MiB if that is more), never more than 1 GiB. A length field
/// beyond that is corruption, reported before anything is allocated.
pub fn record_limit(size: u64) -> usize {
    usize::try_from(size.clamp(COMPRESSED_ALLOWANCE, RECORD_LENGTH_CAP)).unwrap_or(usize::MAX)
}

/// What a scan yields.
#[derive(Debug)]
pub enum Scanned {
    /// A record of the data section (records inside chunks included).
    Record(Record<'static>),
    /// The file ends inside a record after this many bytes.
    Truncated(u64),
}

/// A linear scan of one file, up to its data end.
pub struct Scan {
    path: PathBuf,
    file: std::io::BufReader<std::fs::File>,
    reader: LinearReader,
    fed: u64,
    size: u64,
    /// The file ends with the MCAP magic: it was not cut, so a record running past its end is
    /// a bad length field, not a recording cut short.
    complete: bool,
    done: bool,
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
    /// Starts scanning a file (its magic is checked by the scan).
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let size = crate::require_file(path)?;
        let mut file = std::fs::File::open(path).map_err(|source| ReadError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let complete = ends_with_magic(&mut file, size).map_err(|source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            file: std::io::BufReader::with_capacity(1 << 20, file),
            reader: LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_validate_chunk_crcs(true)
                    .with_record_length_limit(record_limit(size)),
            ),
            fed: 0,
            size,
            complete,
            done: false,
        })
    }

    /// Bytes of the file read so far.
    pub fn offset(&self) -> u64 {
        self.fed
    }

    /// The next record for which `keep(opcode, body)` holds (others are passed over without a
    /// copy); `None` at the data end.
    pub fn next_record(
        &mut self,
        mut keep: impl FnMut(u8, &[u8]) -> bool,
    ) -> Result<Option<Scanned>, ReadError> {
        loop {
            if self.done {
                return Ok(None);
            }
            let Some(event) = self.reader.next_event() else {
                self.done = true;
                return Ok(None);
            };
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    // Never more than the file still holds: a huge length field asks for bytes
                    // that are not there, and gets the end of the file instead.
                    let left =
                        usize::try_from(self.size.saturating_sub(self.fed)).unwrap_or(usize::MAX);
                    let buf = self.reader.insert(need.min(left));
                    let got = read_up_to(&mut self.file, buf).map_err(|source| ReadError::Io {
                        path: self.path.clone(),
                        source,
                    })?;
                    self.fed += got as u64;
                    self.reader.notify_read(got);
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    if opcode == op::DATA_END {
                        // The summary section repeats what came before; what is wrong with it is
                        // judged once, by `LogFile::open`.
                        self.done = true;
                        return Ok(None);
                    }
                    if !keep(opcode, data) {
                        continue;
                    }
                    let record =
                        mcap::parse_record(opcode, data).map_err(|cause| ReadError::Mcap {
                            path: self.path.clone(),
                            offset: self.fed,
                            cause,
                        })?;
                    return Ok(Some(Scanned::Record(record.into_owned())));
                }
                // The file ended inside a record (every byte was read): a cut, not corruption,
                // unless the file's end magic says nothing was cut.
                Err(McapError::UnexpectedEof) if self.fed >= self.size && self.complete => {
                    self.done = true;
                    return Err(ReadError::Corrupt {
                        path: self.path.clone(),
                        offset: self.fed,
                        reason: "a record runs past the end of the file, which ends with its \
                                 closing magic (a bad length field, not a recording cut short)"
                            .into(),
                    });
                }
                Err(McapError::UnexpectedEof) if self.fed >= self.size => {
                    self.done = true;
                    return Ok(Some(Scanned::Truncated(self.fed)));
                }
                Err(McapError::BadMagic) => {
                    self.done = true;
                    return Err(ReadError::NotMcap {
                        path: self.path.clone(),
                        reason: "it does not start with the MCAP magic".into(),
                    });
                }
                // Anything else, a record running past the end of its (complete) chunk
                // included, is corruption.
                Err(cause) => {
                    self.done = true;
                    return Err(ReadError::Mcap {
                        path: self.path.clone(),
                        offset: self.fed,
                        cause,
                    });
                }
            }
        }
    }
}

/// Reads until `buf` is full or the file ends.
pub fn read_up_to(file: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while let Some(rest) = buf.get_mut(got..).filter(|r| !r.is_empty()) {
        match file.read(rest) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}
