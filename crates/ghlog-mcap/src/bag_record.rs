//! What a bag that is not MCAP yields when it is read as MCAP records ([`crate::foreign`]), and
//! the helpers its readers share.

use std::collections::VecDeque;

use mcap::records::{MessageHeader, Record};

/// What a foreign log yields.
#[derive(Debug)]
pub enum Item {
    /// A schema, channel or message record.
    Record(Record<'static>),
    /// The log ends early (a recording cut short) after this many bytes.
    Truncated(u64),
}

/// The bytes of a message record's header as MCAP lays them out: what `keep` looks at.
pub(crate) fn message_head(header: &MessageHeader) -> [u8; 22] {
    let mut b = [0u8; 22];
    let parts: [&[u8]; 4] = [
        &header.channel_id.to_le_bytes(),
        &header.sequence.to_le_bytes(),
        &header.log_time.to_le_bytes(),
        &header.publish_time.to_le_bytes(),
    ];
    let mut at = 0;
    for p in parts {
        if let Some(to) = b.get_mut(at..at + p.len()) {
            to.copy_from_slice(p);
        }
        at += p.len();
    }
    b
}

/// Schemas and channels waiting to be yielded before the next message, with what `keep`
/// says of them.
pub(crate) fn pop_kept(
    pending: &mut VecDeque<Record<'static>>,
    keep: &mut impl FnMut(u8, &[u8]) -> bool,
) -> Option<Record<'static>> {
    while let Some(r) = pending.pop_front() {
        if keep(r.opcode(), &[]) {
            return Some(r);
        }
    }
    None
}
