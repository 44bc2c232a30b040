//! How much a read may ask for: the longest record a file can hold, and a read that stops at the
//! end of a file. Every reader of logs (MCAP's scan, ROS 1 bags) bounds its allocations by these.

use std::io::Read;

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
