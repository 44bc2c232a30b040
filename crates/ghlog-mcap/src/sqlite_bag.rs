//! A ROS 2 bag's sqlite3 storage (`.db3`) read as MCAP records, as rosbag2's own MCAP storage
//! would have written them: one schema per message type (its definition from the bag's
//! `message_definitions` table, which rosbag2 writes from Iron on; for older bags ghlog's own
//! definition of the image types it reads, else an empty one), one channel per row of `topics`
//! (its QoS in the `offered_qos_profiles` metadata, as rosbag2's MCAP storage keeps it), then
//! the messages.
//!
//! The database is opened read-only. Messages are read a page of ids at a time and each
//! message's data when it is yielded, so memory holds one message: in log-time order where the
//! bag has its `timestamp` index (every rosbag2 bag does), else in the order written.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};

use mcap::records::{op, Channel, MessageHeader, Record, SchemaHeader};
use rusqlite::{Connection, OpenFlags, OptionalExtension};

use crate::bag_record::{message_head, pop_kept, Item};
use crate::ReadError;

/// Message ids read per query.
const PAGE: i64 = 1024;

/// The records of a `.db3`.
pub struct Records {
    path: PathBuf,
    db: Connection,
    /// The schemas and channels, before the first message.
    pending: VecDeque<Record<'static>>,
    /// `topics.id` to the channel's id.
    channels: HashMap<i64, u16>,
    /// Messages are read by `(timestamp, id)`; else by `id`.
    by_time: bool,
    /// The page of (id, topic id, timestamp) being yielded.
    page: VecDeque<(i64, i64, i64)>,
    /// The last (timestamp, id) read: where the next page starts.
    after: Option<(i64, i64)>,
    sequence: HashMap<u16, u32>,
    done: bool,
}

impl Records {
    /// Opens the database read-only and reads its topics and message definitions.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let sql = |source| ReadError::Sqlite {
            path: path.to_path_buf(),
            source,
        };
        let db = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sql)?;
        let has_table = |name: &str| -> Result<bool, rusqlite::Error> {
            db.query_row(
                "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = ?1",
                [name],
                |r| r.get::<_, i64>(0),
            )
            .map(|n| n > 0)
        };
        for table in ["topics", "messages"] {
            if !has_table(table).map_err(sql)? {
                return Err(ReadError::Bag {
                    path: path.to_path_buf(),
                    reason: format!(
                        "it is a SQLite database but not a ROS 2 bag: it has no `{table}` table"
                    ),
                });
            }
        }
        let columns: Vec<String> = {
            let mut s = db.prepare("PRAGMA table_info(topics)").map_err(sql)?;
            let names = s
                .query_map([], |r| r.get::<_, String>(1))
                .map_err(sql)?
                .collect::<Result<Vec<_>, _>>()
                .map_err(sql)?;
            names
        };
        let qos = if columns.iter().any(|c| c == "offered_qos_profiles") {
            "offered_qos_profiles"
        } else {
            "''"
        };
        // A type's definition: the bag's own where it has them.
        let mut definitions: HashMap<String, (String, String)> = HashMap::new();
        if has_table("message_definitions").map_err(sql)? {
            let mut s = db
                .prepare("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")
                .map_err(sql)?;
            let rows = s
                .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
                .map_err(sql)?;
            for row in rows {
                let (ty, encoding, text): (String, String, String) = row.map_err(sql)?;
                if !text.is_empty() {
                    definitions.insert(ty, (encoding, text));
                }
            }
        }
        let mut s = db
            .prepare(&format!(
                "SELECT id, name, type, serialization_format, {qos} FROM topics ORDER BY id"
            ))
            .map_err(sql)?;
        let topics = s
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, String>(3)?,
                    r.get::<_, String>(4)?,
                ))
            })
            .map_err(sql)?
            .collect::<Result<Vec<_>, _>>()
            .map_err(sql)?;
        drop(s);
        let mut pending = VecDeque::new();
        let mut schemas: HashMap<String, u16> = HashMap::new();
        let mut channels = HashMap::new();
        for (topic_id, name, ty, format, qos) in topics {
            let too_many = || ReadError::Bag {
                path: path.to_path_buf(),
                reason: "it has more than 65535 topics".into(),
            };
            let schema_id = match schemas.get(&ty) {
                Some(id) => *id,
                None => {
                    let id = u16::try_from(schemas.len() + 1).map_err(|_| too_many())?;
                    let (encoding, data) = definition(&ty, &definitions);
                    pending.push_back(Record::Schema {
                        header: SchemaHeader {
                            id,
                            name: ty.clone(),
                            encoding,
                        },
                        data: data.into(),
                    });
                    schemas.insert(ty, id);
                    id
                }
            };
            let id = u16::try_from(channels.len() + 1).map_err(|_| too_many())?;
            let mut metadata = BTreeMap::new();
            if !qos.is_empty() {
                metadata.insert("offered_qos_profiles".to_string(), qos);
            }
            pending.push_back(Record::Channel(Channel {
                id,
                schema_id,
                topic: name,
                message_encoding: format,
                metadata,
            }));
            channels.insert(topic_id, id);
        }
        let by_time = db
            .query_row(
                "SELECT count(*) FROM sqlite_master WHERE type = 'index' AND tbl_name = 'messages' \
                 AND sql LIKE '%(timestamp%'",
                [],
                |r| r.get::<_, i64>(0),
            )
            .map_err(sql)?
            > 0;
        Ok(Self {
            path: path.to_path_buf(),
            db,
            pending,
            channels,
            by_time,
            page: VecDeque::new(),
            after: None,
            sequence: HashMap::new(),
            done: false,
        })
    }

    fn sql(&self, source: rusqlite::Error) -> ReadError {
        ReadError::Sqlite {
            path: self.path.clone(),
            source,
        }
    }

    /// Reads the next page of message ids.
    fn fill(&mut self) -> Result<(), ReadError> {
        let (ts, id) = self.after.unwrap_or((i64::MIN, i64::MIN));
        let row = |r: &rusqlite::Row<'_>| Ok((r.get(0)?, r.get(1)?, r.get(2)?));
        let rows = if self.by_time {
            let mut s = self
                .db
                .prepare_cached(
                    "SELECT id, topic_id, timestamp FROM messages \
                     WHERE timestamp >= ?1 AND (timestamp > ?1 OR id > ?2) \
                     ORDER BY timestamp, id LIMIT ?3",
                )
                .map_err(|e| self.sql(e))?;
            let rows = s
                .query_map([ts, id, PAGE], row)
                .map_err(|e| self.sql(e))?
                .collect::<Result<VecDeque<(i64, i64, i64)>, _>>();
            rows
        } else {
            let mut s = self
                .db
                .prepare_cached(
                    "SELECT id, topic_id, timestamp FROM messages WHERE id > ?1 ORDER BY id LIMIT ?2",
                )
                .map_err(|e| self.sql(e))?;
            let rows = s
                .query_map([id, PAGE], row)
                .map_err(|e| self.sql(e))?
                .collect::<Result<VecDeque<(i64, i64, i64)>, _>>();
            rows
        };
        self.page = rows.map_err(|e| self.sql(e))?;
        // Each page starts after the last: a damaged index that gives a message again (or out
        // of order) would read the log forever. The keys must rise strictly.
        // The page's order: (timestamp, id) through the index, else id alone.
        let by_time = self.by_time;
        let key = |(ts, id): (i64, i64)| if by_time { (ts, id) } else { (0, id) };
        let mut last = self.after;
        for &(id, _, ts) in &self.page {
            if last.is_some_and(|l| key((ts, id)) <= key(l)) {
                return Err(ReadError::Bag {
                    path: self.path.clone(),
                    reason: format!(
                        "the `messages` table is damaged: its index gives message {id} (timestamp {ts}) out of order or again"
                    ),
                });
            }
            last = Some((ts, id));
        }
        if let Some((id, _, ts)) = self.page.back() {
            self.after = Some((*ts, *id));
        } else {
            self.done = true;
        }
        Ok(())
    }

    /// The next record `keep` wants.
    pub fn next(
        &mut self,
        keep: &mut impl FnMut(u8, &[u8]) -> bool,
    ) -> Result<Option<Item>, ReadError> {
        if let Some(r) = pop_kept(&mut self.pending, keep) {
            return Ok(Some(Item::Record(r)));
        }
        loop {
            if self.page.is_empty() {
                if self.done {
                    return Ok(None);
                }
                self.fill()?;
                continue;
            }
            let Some((id, topic, ts)) = self.page.pop_front() else {
                continue;
            };
            let Some(&channel_id) = self.channels.get(&topic) else {
                return Err(ReadError::Bag {
                    path: self.path.clone(),
                    reason: format!(
                        "message {id} names topic id {topic}, which its `topics` table does not list"
                    ),
                });
            };
            let log_time = u64::try_from(ts).map_err(|_| ReadError::Bag {
                path: self.path.clone(),
                reason: format!("message {id} has a negative timestamp ({ts})"),
            })?;
            let seq = self.sequence.entry(channel_id).or_insert(0);
            *seq = seq.wrapping_add(1);
            let header = MessageHeader {
                channel_id,
                sequence: *seq,
                log_time,
                publish_time: log_time,
            };
            if !keep(op::MESSAGE, &message_head(&header)) {
                continue;
            }
            let data: Option<Vec<u8>> = self
                .db
                .prepare_cached("SELECT data FROM messages WHERE id = ?1")
                .and_then(|mut s| s.query_row([id], |r| r.get(0)).optional())
                .map_err(|e| self.sql(e))?;
            let Some(data) = data else { continue };
            return Ok(Some(Item::Record(Record::Message {
                header,
                data: data.into(),
            })));
        }
    }
}

/// A type's schema encoding and definition: the bag's, else ghlog's own for the image types it
/// reads, else an empty `ros2msg` one (the messages are still read; a tool that needs the
/// definition finds none, as in the bag).
fn definition(ty: &str, bag: &HashMap<String, (String, String)>) -> (String, Vec<u8>) {
    if let Some((encoding, text)) = bag.get(ty) {
        let encoding = match encoding.as_str() {
            "ros2idl" => "ros2idl",
            _ => "ros2msg",
        };
        return (encoding.to_string(), text.clone().into_bytes());
    }
    let data = crate::image_msg::classify("cdr", ty, "ros2msg")
        .filter(|s| s.family == crate::image_msg::Family::Ros2)
        .map(|s| crate::schemas::image_schema(s.family, s.kind).data)
        .unwrap_or_default();
    ("ros2msg".to_string(), data)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Humble-style database: no definitions; with the `timestamp` index or without it.
    fn db(path: &Path, index: bool) {
        let db = Connection::open(path).unwrap();
        db.execute_batch(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
               serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
               timestamp INTEGER NOT NULL, data BLOB NOT NULL);
             INSERT INTO topics VALUES (7, '/image', 'sensor_msgs/msg/Image', 'cdr', 'qos');
             INSERT INTO topics VALUES (9, '/rosout', 'rcl_interfaces/msg/Log', 'cdr', '');
             INSERT INTO messages VALUES (1, 7, 300, x'01');
             INSERT INTO messages VALUES (2, 9, 100, x'02');
             INSERT INTO messages VALUES (3, 7, 200, x'03');",
        )
        .unwrap();
        if index {
            db.execute_batch("CREATE INDEX timestamp_idx ON messages (timestamp ASC);")
                .unwrap();
        }
    }

    fn messages(path: &Path) -> Vec<(u16, u64, Vec<u8>)> {
        let mut r = Records::open(path).unwrap();
        let mut out = Vec::new();
        while let Some(Item::Record(rec)) = r.next(&mut |_, _| true).unwrap() {
            if let Record::Message { header, data } = rec {
                out.push((header.channel_id, header.log_time, data.into_owned()));
            }
        }
        out
    }

    #[test]
    fn messages_come_in_log_time_order_with_the_index_and_as_written_without() {
        let d = tempfile::tempdir().unwrap();
        let (with, without) = (d.path().join("a.db3"), d.path().join("b.db3"));
        db(&with, true);
        db(&without, false);
        let times = |m: &[(u16, u64, Vec<u8>)]| m.iter().map(|x| x.1).collect::<Vec<_>>();
        assert_eq!(times(&messages(&with)), [100, 200, 300]);
        assert_eq!(times(&messages(&without)), [300, 100, 200]);
        let m = messages(&with);
        assert_eq!((m[0].0, m[0].2.as_slice()), (2, &[2u8][..]));
    }

    #[test]
    fn an_image_type_without_a_definition_gets_ghlogs() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.db3");
        db(&p, true);
        let mut r = Records::open(&p).unwrap();
        let mut schemas = Vec::new();
        while let Some(Item::Record(rec)) = r.next(&mut |_, _| true).unwrap() {
            if let Record::Schema { header, data } = rec {
                schemas.push((header.name, data.len()));
            }
        }
        assert_eq!(schemas[0].0, "sensor_msgs/msg/Image");
        assert!(schemas[0].1 > 0);
        assert_eq!(schemas[1], ("rcl_interfaces/msg/Log".to_string(), 0));
        // A message whose topic is not in `topics` is an error, not a panic.
        let db = Connection::open(&p).unwrap();
        db.execute("INSERT INTO messages VALUES (4, 99, 400, x'00')", [])
            .unwrap();
        drop(db);
        let mut r = Records::open(&p).unwrap();
        let err = loop {
            match r.next(&mut |_, _| true) {
                Ok(Some(_)) => {}
                Ok(None) => panic!("no error"),
                Err(e) => break e.to_string(),
            }
        };
        assert!(err.contains("topic id 99"), "{err}");
    }
}
