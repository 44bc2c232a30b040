//! Which lines of a manifest a shard runs: `k % N == I`, with `I` from the flag or from the
//! array index an engine sets.

use std::path::Path;

use crate::plan::{read_manifest, Entry};
use crate::FleetError;

/// The variables an engine sets to an array task's index, in the order they are looked at.
pub const INDEX_VARS: [&str; 3] = [
    "JOB_COMPLETION_INDEX",
    "SLURM_ARRAY_TASK_ID",
    "AWS_BATCH_JOB_ARRAY_INDEX",
];

/// The entries of shard `index` of `count` (default 1) of a manifest; without an index, the
/// first of [`INDEX_VARS`] that is set (or 0 when there is one shard).
pub fn select(
    manifest: &Path,
    index: Option<usize>,
    count: Option<usize>,
) -> Result<Vec<Entry>, FleetError> {
    let (index, count) = shard_of(index, count)?;
    Ok(read_manifest(manifest)?
        .into_iter()
        .filter(|e| e.index % count == index)
        .collect())
}

/// This shard's `(index, count)`: `count` defaults to 1, `index` to the first of
/// [`INDEX_VARS`] that is set (or 0 when there is one shard). Also what `ghlog experiment`
/// spreads its cells by.
pub fn shard_of(index: Option<usize>, count: Option<usize>) -> Result<(usize, usize), FleetError> {
    let count = count.unwrap_or(1);
    if count == 0 {
        return Err(FleetError::Usage(
            "`--shard-count` must be at least 1".into(),
        ));
    }
    let index = match index {
        Some(i) => i,
        None => {
            let from_env = INDEX_VARS.iter().find_map(|v| {
                std::env::var(v)
                    .ok()
                    .map(|s| (v, s.trim().parse::<usize>().map_err(|_| s)))
            });
            match from_env {
                Some((_, Ok(i))) => i,
                Some((v, Err(s))) => {
                    return Err(FleetError::Usage(format!("`{v}={s}` is not a shard index")))
                }
                None if count == 1 => 0,
                None => {
                    return Err(FleetError::Usage(format!(
                        "no shard index: pass `--shard-index I` or set one of {}",
                        INDEX_VARS.join(", ")
                    )))
                }
            }
        }
    };
    if index >= count {
        return Err(FleetError::Usage(format!(
            "shard index {index} is not below the shard count {count}"
        )));
    }
    Ok((index, count))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn shards_take_every_nth_line_and_bad_options_are_usage_errors() {
        let d = tempfile::tempdir().unwrap();
        let m = d.path().join("m.jsonl");
        let lines: String = (0..5)
            .map(|i| {
                serde_json::to_string(&Entry {
                    index: i,
                    path: format!("/l{i}.mcap").into(),
                    size: 1,
                    sha256: "0".repeat(64),
                    output: "/o".into(),
                })
                .unwrap()
                    + "\n"
            })
            .collect();
        std::fs::write(&m, lines).unwrap();
        let idx = |i, n| -> Vec<usize> {
            select(&m, Some(i), Some(n))
                .unwrap()
                .iter()
                .map(|e| e.index)
                .collect()
        };
        assert_eq!(idx(1, 2), vec![1, 3]);
        assert_eq!(idx(0, 1), vec![0, 1, 2, 3, 4]);
        assert!(matches!(
            select(&m, Some(2), Some(2)),
            Err(FleetError::Usage(_))
        ));
        assert!(matches!(
            select(&m, Some(0), Some(0)),
            Err(FleetError::Usage(_))
        ));
    }
}
