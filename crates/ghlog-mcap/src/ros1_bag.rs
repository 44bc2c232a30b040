//! A ROS 1 bag (format 2.0) read as MCAP records, as `mcap convert` lays them out: one schema per
//! message type and definition (`ros1msg`), one channel per connection (`ros1` messages, the
//! connection's `md5sum`, `callerid` and `latching` as its metadata), then the messages.
//!
//! The connections come from the bag's index (read when it is opened) and from the connection
//! records inside its chunks (a bag whose recording was cut has no index: they are learnt as
//! they come). Chunks are read one at a time, stored plain or compressed with bz2 or lz4, and
//! expanded up to the size their header declares, never past it. A bag without an index was
//! not closed (its recorder was killed): every message it holds is read, then the cut is
//! reported, as for an MCAP file cut short.
//!
//! Format: <http://wiki.ros.org/Bags/Format/2.0>.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{op, Channel, MessageHeader, Record, SchemaHeader};

use crate::bag_record::{message_head, pop_kept, Item};
use crate::ReadError;

/// The bag's first line.
const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

/// Record opcodes of the format.
mod ros1_op {
    pub const MESSAGE_DATA: u8 = 0x02;
    pub const BAG_HEADER: u8 = 0x03;
    pub const CHUNK: u8 = 0x05;
    pub const CONNECTION: u8 = 0x07;
}

/// A header's `name=value` fields.
type Fields = Vec<(Vec<u8>, Vec<u8>)>;

/// One record: its header's fields and its data.
struct Ros1Record {
    fields: Fields,
    data: Vec<u8>,
}

impl Ros1Record {
    fn field(&self, name: &str) -> Option<&[u8]> {
        self.fields
            .iter()
            .find(|(k, _)| k == name.as_bytes())
            .map(|(_, v)| v.as_slice())
    }

    fn op(&self) -> Option<u8> {
        self.field("op").and_then(|v| v.first().copied())
    }
}

/// The `name=value` fields of a record header (or a connection header).
fn fields(mut bytes: &[u8]) -> Result<Fields, String> {
    let mut out = Vec::new();
    while !bytes.is_empty() {
        let (len, rest) = take_u32(bytes).ok_or("a header field's length is cut")?;
        let len = usize::try_from(len).unwrap_or(usize::MAX);
        let field = rest
            .get(..len)
            .ok_or_else(|| format!("a header field of {len} bytes runs past its header"))?;
        let eq = field
            .iter()
            .position(|b| *b == b'=')
            .ok_or("a header field has no `=`")?;
        let (name, value) = field.split_at(eq);
        out.push((name.to_vec(), value.get(1..).unwrap_or_default().to_vec()));
        bytes = rest.get(len..).unwrap_or_default();
    }
    Ok(out)
}

fn take_u32(b: &[u8]) -> Option<(u32, &[u8])> {
    let head: [u8; 4] = b.get(..4)?.try_into().ok()?;
    Some((u32::from_le_bytes(head), b.get(4..)?))
}

fn le_u32(v: &[u8]) -> Option<u32> {
    Some(u32::from_le_bytes(v.get(..4)?.try_into().ok()?))
}

fn le_u64(v: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(v.get(..8)?.try_into().ok()?))
}

/// A `time` field (seconds, then nanoseconds) in nanoseconds.
fn time_ns(v: &[u8]) -> Option<u64> {
    let sec = u64::from(le_u32(v)?);
    let nsec = u64::from(le_u32(v.get(4..)?)?);
    Some(sec * 1_000_000_000 + nsec)
}

/// A record from memory (a chunk's records): `None` at its end.
fn record_in(bytes: &[u8], at: &mut usize) -> Result<Option<Ros1Record>, String> {
    let rest = bytes.get(*at..).unwrap_or_default();
    if rest.is_empty() {
        return Ok(None);
    }
    let cut = || "a record runs past the end of its chunk".to_string();
    let (hlen, rest) = take_u32(rest).ok_or_else(cut)?;
    let hlen = usize::try_from(hlen).unwrap_or(usize::MAX);
    let header = rest.get(..hlen).ok_or_else(cut)?;
    let (dlen, rest) = take_u32(rest.get(hlen..).unwrap_or_default()).ok_or_else(cut)?;
    let dlen = usize::try_from(dlen).unwrap_or(usize::MAX);
    let data = rest.get(..dlen).ok_or_else(cut)?;
    *at += 8 + hlen + dlen;
    Ok(Some(Ros1Record {
        fields: fields(header)?,
        data: data.to_vec(),
    }))
}

/// The records of a ROS 1 bag.
pub struct Records {
    path: PathBuf,
    file: std::io::BufReader<std::fs::File>,
    size: u64,
    /// The offset of the next top-level record.
    pos: u64,
    /// Where the records end: the index's offset, or the file's end for a bag without one.
    end: u64,
    /// The bag has no index (it was not closed): its end is a cut.
    cut: bool,
    limit: usize,
    /// The chunk whose records are being yielded, and where in it.
    chunk: Option<(Vec<u8>, usize, u64)>,
    pending: VecDeque<Record<'static>>,
    /// Connection id to channel id.
    channels: HashMap<u32, u16>,
    /// (type, md5sum, definition) to schema id.
    schemas: HashMap<(String, String, String), u16>,
    sequence: HashMap<u16, u32>,
    done: bool,
}

impl Records {
    /// Opens a bag: its version line, its header and its index's connections are read here.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let size = crate::require_file(path)?;
        let file = std::fs::File::open(path).map_err(|source| ReadError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let mut me = Self {
            path: path.to_path_buf(),
            file: std::io::BufReader::with_capacity(1 << 20, file),
            size,
            pos: 0,
            end: size,
            cut: false,
            limit: crate::bounds::record_limit(size),
            chunk: None,
            pending: VecDeque::new(),
            channels: HashMap::new(),
            schemas: HashMap::new(),
            sequence: HashMap::new(),
            done: false,
        };
        let mut magic = [0u8; 13];
        let got = crate::bounds::read_up_to(&mut me.file, &mut magic).map_err(|e| me.io(e))?;
        if magic.get(..got) != Some(MAGIC) {
            let line: String = String::from_utf8_lossy(magic.get(..got).unwrap_or_default())
                .trim_end()
                .to_string();
            return Err(me.corrupt(
                0,
                format!("it starts with `{line}`: ghlog reads ROS 1 bags of format 2.0 (`#ROSBAG V2.0`); older bags need `rosbag fix` or `rosbag reindex` first"),
            ));
        }
        me.pos = MAGIC.len() as u64;
        let header = match me.top_record()? {
            Some(r) if r.op() == Some(ros1_op::BAG_HEADER) => r,
            _ => {
                return Err(me.corrupt(
                    me.pos,
                    "its bag header record is missing or cut short".into(),
                ))
            }
        };
        let index = header.field("index_pos").and_then(le_u64).unwrap_or(0);
        let after_header = me.pos;
        if index == 0 || index > size || index < after_header {
            // Not closed (the header still says 0), or cut after it was closed.
            me.cut = true;
        } else {
            me.seek(index)?;
            me.pos = index;
            while let Some(r) = me.top_record()? {
                if r.op() == Some(ros1_op::CONNECTION) {
                    me.connection(&r)?;
                }
            }
            me.end = index;
        }
        me.seek(after_header)?;
        me.pos = after_header;
        Ok(me)
    }

    fn io(&self, source: std::io::Error) -> ReadError {
        ReadError::Io {
            path: self.path.clone(),
            source,
        }
    }

    fn corrupt(&self, offset: u64, reason: String) -> ReadError {
        ReadError::Corrupt {
            path: self.path.clone(),
            offset,
            reason,
        }
    }

    fn seek(&mut self, at: u64) -> Result<(), ReadError> {
        self.file
            .seek(SeekFrom::Start(at))
            .map(|_| ())
            .map_err(|e| self.io(e))
    }

    /// `n` bytes from the file at the current position; `Ok(None)` if the file ends first.
    fn bytes(&mut self, n: u64) -> Result<Option<Vec<u8>>, ReadError> {
        if self.pos.saturating_add(n) > self.size {
            return Ok(None);
        }
        let mut buf = Vec::new();
        (&mut self.file)
            .take(n)
            .read_to_end(&mut buf)
            .map_err(|e| self.io(e))?;
        if (buf.len() as u64) < n {
            return Ok(None);
        }
        self.pos += n;
        Ok(Some(buf))
    }

    /// The top-level record at `pos`: `None` at `end`; a record running past the file's end is
    /// a cut (`Truncated` is then reported by the caller), past `end` corruption.
    fn top_record(&mut self) -> Result<Option<Ros1Record>, ReadError> {
        if self.pos >= self.end {
            return Ok(None);
        }
        // Records are read in sequence from where the last ended (a seek would drop the
        // buffer).
        let start = self.pos;
        let Some(len) = self.bytes(4)? else {
            return self.cut_at(start);
        };
        let hlen = u64::from(le_u32(&len).unwrap_or(0));
        let Some(header) = self.bytes(hlen)? else {
            return self.cut_at(start);
        };
        let Some(len) = self.bytes(4)? else {
            return self.cut_at(start);
        };
        let dlen = u64::from(le_u32(&len).unwrap_or(0));
        if usize::try_from(dlen).map_or(true, |d| d > self.limit) {
            return Err(self.corrupt(
                start,
                format!("a record claims {dlen} bytes of data, more than the bag can hold"),
            ));
        }
        let Some(data) = self.bytes(dlen)? else {
            return self.cut_at(start);
        };
        if self.pos > self.end {
            return Err(self.corrupt(start, "a record runs into the bag's index".into()));
        }
        let fields = fields(&header).map_err(|reason| self.corrupt(start, reason))?;
        Ok(Some(Ros1Record { fields, data }))
    }

    /// The file ends inside the record at `start`.
    fn cut_at(&mut self, start: u64) -> Result<Option<Ros1Record>, ReadError> {
        if self.end < self.size {
            return Err(self.corrupt(start, "a record runs past the end of the file".into()));
        }
        self.cut = true;
        self.pos = self.size;
        self.end = start;
        Ok(None)
    }

    /// Learns a connection record (schema and channel queued, once).
    fn connection(&mut self, r: &Ros1Record) -> Result<(), ReadError> {
        let at = self.pos;
        let conn = r
            .field("conn")
            .and_then(le_u32)
            .ok_or_else(|| self.corrupt(at, "a connection record has no `conn` field".into()))?;
        if self.channels.contains_key(&conn) {
            return Ok(());
        }
        let topic = String::from_utf8_lossy(r.field("topic").unwrap_or_default()).into_owned();
        let header = fields(&r.data).map_err(|reason| self.corrupt(at, reason))?;
        let get = |name: &str| {
            header
                .iter()
                .find(|(k, _)| k == name.as_bytes())
                .map(|(_, v)| String::from_utf8_lossy(v).into_owned())
        };
        let ty = get("type").unwrap_or_default();
        let md5 = get("md5sum").unwrap_or_default();
        let definition = get("message_definition").unwrap_or_default();
        let path = self.path.clone();
        let too_many = move || ReadError::Corrupt {
            path: path.clone(),
            offset: at,
            reason: "it has more than 65535 connections".into(),
        };
        let key = (ty.clone(), md5.clone(), definition.clone());
        let schema_id = match self.schemas.get(&key) {
            Some(id) => *id,
            None => {
                let id = u16::try_from(self.schemas.len() + 1).map_err(|_| too_many())?;
                self.pending.push_back(Record::Schema {
                    header: SchemaHeader {
                        id,
                        name: ty,
                        encoding: "ros1msg".into(),
                    },
                    data: definition.into_bytes().into(),
                });
                self.schemas.insert(key, id);
                id
            }
        };
        let id = u16::try_from(self.channels.len() + 1).map_err(|_| too_many())?;
        let mut metadata = BTreeMap::new();
        metadata.insert("md5sum".to_string(), md5);
        for k in ["callerid", "latching"] {
            if let Some(v) = get(k) {
                metadata.insert(k.to_string(), v);
            }
        }
        self.pending.push_back(Record::Channel(Channel {
            id,
            schema_id,
            topic: get("topic").unwrap_or(topic),
            message_encoding: "ros1".into(),
            metadata,
        }));
        self.channels.insert(conn, id);
        Ok(())
    }

    /// A chunk's records, expanded.
    fn expand(&self, r: &Ros1Record, at: u64) -> Result<Vec<u8>, ReadError> {
        let compression = String::from_utf8_lossy(r.field("compression").unwrap_or(b"none"));
        let size = r
            .field("size")
            .and_then(le_u32)
            .ok_or_else(|| self.corrupt(at, "a chunk has no `size` field".into()))?;
        let size = u64::from(size);
        if usize::try_from(size).map_or(true, |s| s > self.limit) {
            return Err(self.corrupt(
                at,
                format!("a chunk claims {size} bytes, more than ghlog reads in one chunk"),
            ));
        }
        let mut out = Vec::new();
        let read = match compression.as_ref() {
            "none" => return Ok(r.data.clone()),
            "bz2" => bzip2::read::BzDecoder::new(r.data.as_slice())
                .take(size + 1)
                .read_to_end(&mut out),
            "lz4" => lz4::Decoder::new(r.data.as_slice())
                .and_then(|d| d.take(size + 1).read_to_end(&mut out)),
            other => {
                return Err(self.corrupt(
                    at,
                    format!(
                        "a chunk is compressed with `{other}`; ROS 1 bags use none, bz2 or lz4"
                    ),
                ))
            }
        };
        read.map_err(|e| self.corrupt(at, format!("a {compression} chunk does not expand ({e})")))?;
        if out.len() as u64 != size {
            return Err(self.corrupt(
                at,
                format!(
                    "a {compression} chunk expands to {} bytes; its header says {size}",
                    out.len()
                ),
            ));
        }
        Ok(out)
    }

    /// A message data record as an MCAP message.
    fn message(&mut self, r: Ros1Record, at: u64) -> Result<(MessageHeader, Vec<u8>), ReadError> {
        let conn = r.field("conn").and_then(le_u32);
        let time = r.field("time").and_then(time_ns);
        let (Some(conn), Some(log_time)) = (conn, time) else {
            return Err(self.corrupt(
                at,
                "a message record lacks its `conn` or `time` field".into(),
            ));
        };
        let Some(&channel_id) = self.channels.get(&conn) else {
            return Err(self.corrupt(
                at,
                format!("a message of connection {conn} comes before that connection's record"),
            ));
        };
        let seq = self.sequence.entry(channel_id).or_insert(0);
        *seq = seq.wrapping_add(1);
        Ok((
            MessageHeader {
                channel_id,
                sequence: *seq,
                log_time,
                publish_time: log_time,
            },
            r.data,
        ))
    }

    /// The next record `keep` wants.
    pub fn next(
        &mut self,
        keep: &mut impl FnMut(u8, &[u8]) -> bool,
    ) -> Result<Option<Item>, ReadError> {
        loop {
            if let Some(r) = pop_kept(&mut self.pending, keep) {
                return Ok(Some(Item::Record(r)));
            }
            if self.done {
                return Ok(None);
            }
            // The next record: the current chunk's, else the next top-level one.
            let (r, at) = if let Some((bytes, mut cursor, at)) = self.chunk.take() {
                let r =
                    record_in(&bytes, &mut cursor).map_err(|reason| self.corrupt(at, reason))?;
                let Some(r) = r else { continue };
                self.chunk = Some((bytes, cursor, at));
                (r, at)
            } else {
                let at = self.pos;
                let Some(r) = self.top_record()? else {
                    self.done = true;
                    if self.cut {
                        return Ok(Some(Item::Truncated(self.pos.min(self.size))));
                    }
                    return Ok(None);
                };
                (r, at)
            };
            match r.op() {
                // Chunks are top-level records only.
                Some(ros1_op::CHUNK) if self.chunk.is_none() => {
                    let bytes = self.expand(&r, at)?;
                    self.chunk = Some((bytes, 0, at));
                }
                Some(ros1_op::CONNECTION) => self.connection(&r)?,
                Some(ros1_op::MESSAGE_DATA) => {
                    let (header, data) = self.message(r, at)?;
                    if keep(op::MESSAGE, &message_head(&header)) {
                        return Ok(Some(Item::Record(Record::Message {
                            header,
                            data: data.into(),
                        })));
                    }
                }
                // Index data, chunk info and anything newer: not messages.
                _ => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(name: &str, value: &[u8]) -> Vec<u8> {
        let mut f = name.as_bytes().to_vec();
        f.push(b'=');
        f.extend_from_slice(value);
        let mut out = (f.len() as u32).to_le_bytes().to_vec();
        out.extend(f);
        out
    }

    fn record(fields: &[(&str, &[u8])], data: &[u8]) -> Vec<u8> {
        let header: Vec<u8> = fields.iter().flat_map(|(k, v)| field(k, v)).collect();
        let mut out = (header.len() as u32).to_le_bytes().to_vec();
        out.extend(header);
        out.extend((data.len() as u32).to_le_bytes());
        out.extend(data);
        out
    }

    fn connection() -> Vec<u8> {
        let data: Vec<u8> = [
            field("topic", b"/chatter"),
            field("type", b"std_msgs/String"),
            field("md5sum", b"992ce8a1687cec8c8bd883ec73ca41d1"),
            field("message_definition", b"string data\n"),
        ]
        .concat();
        record(
            &[
                ("op", &[0x07]),
                ("conn", &0u32.to_le_bytes()),
                ("topic", b"/chatter"),
            ],
            &data,
        )
    }

    /// A bag of one plain chunk (a connection, two messages) and its index.
    fn bag() -> Vec<u8> {
        let mut chunk = connection();
        for (sec, text) in [(1u32, "hi"), (2, "ho")] {
            let mut time = sec.to_le_bytes().to_vec();
            time.extend(5u32.to_le_bytes());
            let mut msg = (text.len() as u32).to_le_bytes().to_vec();
            msg.extend(text.as_bytes());
            chunk.extend(record(
                &[
                    ("op", &[0x02]),
                    ("conn", &0u32.to_le_bytes()),
                    ("time", &time),
                ],
                &msg,
            ));
        }
        let chunk = record(
            &[
                ("op", &[0x05]),
                ("compression", b"none"),
                ("size", &(chunk.len() as u32).to_le_bytes()),
            ],
            &chunk,
        );
        let header_len = record(&[("op", &[0x03]), ("index_pos", &0u64.to_le_bytes())], &[]).len();
        let index_pos = (MAGIC.len() + header_len + chunk.len()) as u64;
        let mut out = MAGIC.to_vec();
        out.extend(record(
            &[("op", &[0x03]), ("index_pos", &index_pos.to_le_bytes())],
            &[],
        ));
        out.extend(chunk);
        out.extend(connection());
        out
    }

    fn read(bytes: &[u8]) -> Result<(Vec<Record<'static>>, bool), ReadError> {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("b.bag");
        std::fs::write(&p, bytes).unwrap();
        let mut r = Records::open(&p)?;
        let mut out = Vec::new();
        while let Some(item) = r.next(&mut |_, _| true)? {
            match item {
                Item::Record(rec) => out.push(rec),
                Item::Truncated(_) => return Ok((out, true)),
            }
        }
        Ok((out, false))
    }

    #[test]
    fn a_bag_is_read_as_a_schema_a_channel_and_its_messages() {
        let (records, cut) = read(&bag()).unwrap();
        assert!(!cut);
        assert_eq!(records.len(), 4, "{records:?}");
        let Record::Channel(c) = &records[1] else {
            panic!("{records:?}")
        };
        assert_eq!(
            (c.topic.as_str(), c.message_encoding.as_str()),
            ("/chatter", "ros1")
        );
        let Record::Message { header, data } = &records[3] else {
            panic!("{records:?}")
        };
        assert_eq!(header.log_time, 2_000_000_005);
        assert_eq!(&data[4..], b"ho");
    }

    /// Every cut and every flipped byte gives records, a cut or an error: never a panic.
    #[test]
    fn no_cut_or_damage_panics() {
        let whole = bag();
        for n in 0..whole.len() {
            let _ = read(&whole[..n]);
            let mut flipped = whole.clone();
            flipped[n] ^= 0xff;
            let _ = read(&flipped);
        }
        // A bag cut inside its chunk: no index to read, the messages before the cut, the cut.
        let in_chunk = whole.len() - connection().len() - 10;
        let (records, cut) = read(&whole[..in_chunk]).unwrap();
        assert!(cut);
        assert!(records.len() < 4);
    }
}
