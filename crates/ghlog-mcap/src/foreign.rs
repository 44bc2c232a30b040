//! Logs that are not MCAP, read as the MCAP records they hold: a ROS 2 bag's sqlite3 storage
//! (`.db3`, the default of ROS 2 Humble and earlier, [`crate::sqlite_bag`]) and a ROS 1 bag
//! (`.bag`, format 2.0, chunks stored plain or compressed with bz2 or lz4, [`crate::ros1_bag`]).
//!
//! A log is known by its first bytes, not its name. Every reader of ghlog reads these logs
//! through [`crate::scan::Scan`], as it reads an MCAP file without a summary: the schemas and
//! channels first, then the messages, in the order the bag stores them (a `.db3` by log time
//! where its `timestamp` index allows, else as written; a ROS 1 bag chunk by chunk, as written).
//! What ghlog writes from them is MCAP, as for any input.

use std::path::Path;

use crate::bag_record::Item;
use crate::ReadError;

/// What a log that is not MCAP is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A ROS 2 bag's sqlite3 database (`.db3`).
    Ros2Sqlite3,
    /// A ROS 1 bag (format 2.0).
    Ros1,
}

/// The first bytes of a SQLite database.
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";
/// The first line of a ROS 1 bag of any version.
const ROS1_PREFIX: &[u8] = b"#ROSBAG V";

impl Kind {
    /// What a log is from its first 16 bytes (fewer if the file is shorter).
    pub fn sniff(head: &[u8]) -> Option<Self> {
        if head.starts_with(SQLITE_MAGIC) {
            Some(Kind::Ros2Sqlite3)
        } else if head.starts_with(ROS1_PREFIX) {
            Some(Kind::Ros1)
        } else {
            None
        }
    }

    /// What the file open in `file` is, from its first bytes (`file` is left at its start).
    pub fn of(file: &mut std::fs::File) -> std::io::Result<Option<Self>> {
        use std::io::{Seek, SeekFrom};
        let mut head = [0u8; 16];
        file.seek(SeekFrom::Start(0))?;
        let got = crate::bounds::read_up_to(file, &mut head)?;
        file.seek(SeekFrom::Start(0))?;
        Ok(Self::sniff(head.get(..got).unwrap_or_default()))
    }

    /// The MCAP profile of the records it is read as.
    pub fn profile(self) -> &'static str {
        match self {
            Kind::Ros2Sqlite3 => "ros2",
            Kind::Ros1 => "ros1",
        }
    }

    /// Its storage format, as `info` reports it.
    pub fn format(self) -> &'static str {
        match self {
            Kind::Ros2Sqlite3 => "ros2-sqlite3",
            Kind::Ros1 => "ros1-bag",
        }
    }

    /// What it is, in a user's words.
    pub fn describe(self) -> &'static str {
        match self {
            Kind::Ros2Sqlite3 => "a ROS 2 bag in sqlite3 storage",
            Kind::Ros1 => "a ROS 1 bag",
        }
    }
}

/// The records of one foreign log, in order.
pub enum Records {
    /// A `.db3`.
    Sqlite(Box<crate::sqlite_bag::Records>),
    /// A ROS 1 bag.
    Ros1(Box<crate::ros1_bag::Records>),
}

impl Records {
    /// Opens a log of a known kind: its tables or index are read and checked here, so a log
    /// that cannot be read fails before any message is.
    pub fn open(path: &Path, kind: Kind) -> Result<Self, ReadError> {
        Ok(match kind {
            Kind::Ros2Sqlite3 => Records::Sqlite(Box::new(crate::sqlite_bag::Records::open(path)?)),
            Kind::Ros1 => Records::Ros1(Box::new(crate::ros1_bag::Records::open(path)?)),
        })
    }

    /// The next record for which `keep(opcode, body)` holds (a message's body as far as its
    /// header: its channel first), or the cut; `None` at the end.
    pub fn next(
        &mut self,
        keep: &mut impl FnMut(u8, &[u8]) -> bool,
    ) -> Result<Option<Item>, ReadError> {
        match self {
            Records::Sqlite(r) => r.next(keep),
            Records::Ros1(r) => r.next(keep),
        }
    }
}
