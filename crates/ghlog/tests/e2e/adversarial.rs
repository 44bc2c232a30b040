//! A permanent mutation suite for the `ghlog` binary. Six small generated logs (ROS 2 PNG and
//! raw, Foxglove protobuf JPEG, ROS 1 raw in uncompressed chunks, and two unchunked logs) are
//! mutated 300 times from a fixed seed: single byte overwrites, bit flips, truncation at every
//! top-level record boundary and inside chunks, length fields set to huge or smaller values (of
//! top-level records, of a chunk's own fields, and of records inside an uncompressed chunk with
//! its CRC recomputed), insertions and deletions. Every mutant goes through `ghlog info`,
//! `ghlog extract` and `ghlog pseudolabel` under a wall-clock timeout and an address-space
//! limit.
//!
//! Proves that no mutant makes ghlog crash (a signal, a panic), hang, exit with a code other
//! than 0, 1 or 3, exceed a stated peak RSS, leave a temporary file, leave a pseudo-label output
//! after an error, write outside its output, or modify its input; and that extract and
//! pseudolabel, which both read every frame, reach the same structural verdict (both fail or
//! neither does, both mention truncation or neither does), with `info` failing or warning
//! whenever both of them name a byte offset in their error and `info` reads the whole file (an
//! unchunked seed; on an indexed file `info` reads the summary and first frames only, like
//! `mcap info`, so a bad CRC in a later chunk is not its to find).
//!
//! The summary line (`adversarial: 300 mutants, ...`) is on stderr: run with `--nocapture` to
//! see it when the test passes.

use std::collections::BTreeMap;
use std::fs;
use std::os::unix::process::ExitStatusExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use crate::common::{runtime_available, s, workspace};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;

/// Mutants per run of the suite.
const MUTANTS: usize = 300;
/// Seed of the mutation PRNG: every run of the suite makes the same mutants.
const PRNG_SEED: u64 = 0x6768_6c6f_6721_0001;
/// A run still going after this is a hang (a healthy run on these logs takes about a second).
const HANG_AFTER: Duration = Duration::from_secs(20);
/// Address-space limit of every run (`prlimit --as`, 4 GiB): an allocation sized by a corrupt
/// length field fails instead of taking the machine.
const ADDRESS_SPACE_BYTES: u64 = 4_294_967_296;
/// Peak RSS bound of `ghlog info` and `ghlog extract` on these logs.
const INFO_EXTRACT_RSS_MIB: f64 = 512.0;
/// Peak RSS bound of `ghlog pseudolabel` (ONNX Runtime and three models loaded).
const PSEUDOLABEL_RSS_MIB: f64 = 1024.0;
/// 0 ok, 1 error, 3 finished with warnings.
const EXIT_CODES: [i32; 3] = [0, 1, 3];

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const OP_FOOTER: u8 = 0x02;
const OP_CHUNK: u8 = 0x06;
const OP_DATA_END: u8 = 0x0F;

/// SplitMix64 (Steele, Lea and Flood 2014): tiny, and the same numbers on every platform.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (the modulo bias is irrelevant here).
    fn below(&mut self, n: usize) -> usize {
        assert!(n > 0, "empty range");
        (self.next_u64() % n as u64) as usize
    }

    /// Uniform in `lo..=hi`.
    fn between(&mut self, lo: usize, hi: usize) -> usize {
        lo + self.below(hi - lo + 1)
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// CRC-32 (IEEE, reflected), the checksum MCAP uses.
fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &byte in data {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

/// A record: where its opcode byte is, the opcode, and the body length.
#[derive(Clone, Copy)]
struct Rec {
    at: usize,
    op: u8,
    len: u64,
}

impl Rec {
    fn body(&self) -> usize {
        self.at + 9
    }

    fn end(&self) -> usize {
        self.body() + self.len as usize
    }
}

/// The records between `start` and `end` (opcode u8, length u64 little endian, body), up to and
/// including a footer.
fn walk(b: &[u8], start: usize, end: usize) -> Vec<Rec> {
    let mut out = Vec::new();
    let mut at = start;
    while at + 9 <= end {
        let rec = Rec {
            at,
            op: b[at],
            len: u64_at(b, at + 1),
        };
        assert!(rec.end() <= end, "seed record at {at} runs past {end}");
        out.push(rec);
        if rec.op == OP_FOOTER {
            break;
        }
        at = rec.end();
    }
    out
}

/// The fields of a chunk record that hold lengths.
struct Chunk {
    rec: Rec,
    uncompressed_size_at: usize,
    crc_at: usize,
    compression_len_at: usize,
    /// Whether the records are compressed (else a parser reads them straight from the file).
    compressed: bool,
    records_len_at: usize,
    records: std::ops::Range<usize>,
}

impl Chunk {
    /// Body: message_start_time u64, message_end_time u64, uncompressed_size u64,
    /// uncompressed_crc u32, compression (u32 length + bytes), records (u64 length + bytes).
    fn parse(b: &[u8], rec: Rec) -> Self {
        let body = rec.body();
        let compression_len_at = body + 28;
        let compression_len = u32_at(b, compression_len_at) as usize;
        let records_len_at = compression_len_at + 4 + compression_len;
        let start = records_len_at + 8;
        let records = start..start + u64_at(b, records_len_at) as usize;
        assert!(records.end <= rec.end(), "chunk at {} is malformed", rec.at);
        Self {
            rec,
            uncompressed_size_at: body + 16,
            crc_at: body + 24,
            compression_len_at,
            compressed: compression_len > 0,
            records_len_at,
            records,
        }
    }
}

/// A generated log and its structure.
struct Seed {
    name: &'static str,
    bytes: Vec<u8>,
    /// Top-level records, header to footer.
    records: Vec<Rec>,
    chunks: Vec<Chunk>,
}

impl Seed {
    fn parse(name: &'static str, bytes: Vec<u8>) -> Self {
        assert!(bytes.starts_with(MAGIC), "{name}: no MCAP magic");
        let records = walk(&bytes, MAGIC.len(), bytes.len());
        let footer = *records.last().unwrap();
        assert_eq!(footer.op, OP_FOOTER, "{name}: no footer");
        assert_eq!(&bytes[footer.end()..], MAGIC, "{name}: no closing magic");
        let chunks = records
            .iter()
            .filter(|r| r.op == OP_CHUNK)
            .map(|r| Chunk::parse(&bytes, *r))
            .collect();
        Self {
            name,
            bytes,
            records,
            chunks,
        }
    }

    /// Every cut between top-level records: after the opening magic, before each record, and
    /// before the closing magic.
    fn boundaries(&self) -> Vec<usize> {
        let mut cuts: Vec<usize> = self.records.iter().map(|r| r.at).collect();
        cuts.push(self.records.last().unwrap().end());
        cuts
    }
}

fn seed_logs(dir: &Path) -> Vec<Seed> {
    fs::create_dir_all(dir).unwrap();
    let small = |family: Family, encoding: FrameEncoding, frames: u32| {
        LogSpec::new(family, encoding).frames(frames).size(64, 48)
    };
    let mut ros1 = small(Family::Ros1, FrameEncoding::Raw("bgr8"), 5);
    // Uncompressed chunks of about one frame each: cuts between chunks, and length fields inside
    // a chunk that the record parser reads straight from the file.
    ros1.compression = None;
    ros1.chunk_size = 8 * 1024;
    // Unchunked, no summary: the scan path, and no chunk CRC between a flipped byte and the
    // message and image decoders.
    let mut ros2_jpeg = small(Family::Ros2, FrameEncoding::Jpeg, 4);
    ros2_jpeg.chunked = false;
    let mut json_png = small(Family::FoxgloveJson, FrameEncoding::Png, 4);
    json_png.chunked = false;
    let specs = [
        ("ros2-png", small(Family::Ros2, FrameEncoding::Png, 5)),
        (
            "ros2-rgb8",
            small(Family::Ros2, FrameEncoding::Raw("rgb8"), 4),
        ),
        (
            "foxglove-protobuf-jpeg",
            small(Family::FoxgloveProtobuf, FrameEncoding::Jpeg, 6),
        ),
        ("ros1-bgr8-plain-chunks", ros1),
        ("ros2-jpeg-unchunked", ros2_jpeg),
        ("foxglove-json-png-unchunked", json_png),
    ];
    specs
        .into_iter()
        .map(|(name, spec)| {
            let path = dir.join(format!("{name}.mcap"));
            write_log(&path, &spec).unwrap();
            Seed::parse(name, fs::read(&path).unwrap())
        })
        .collect()
}

#[derive(Clone, Copy)]
enum Kind {
    ByteOverwrite,
    BitFlip,
    TruncateAtRecord,
    TruncateInChunk,
    LengthEdit,
    Insert,
    Delete,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::ByteOverwrite => "byte-overwrite",
            Kind::BitFlip => "bit-flip",
            Kind::TruncateAtRecord => "truncate-at-record",
            Kind::TruncateInChunk => "truncate-in-chunk",
            Kind::LengthEdit => "length-edit",
            Kind::Insert => "insert",
            Kind::Delete => "delete",
        }
    }
}

/// The kinds drawn at random; truncation at record boundaries is enumerated instead.
const RANDOM_KINDS: [Kind; 6] = [
    Kind::ByteOverwrite,
    Kind::BitFlip,
    Kind::TruncateInChunk,
    Kind::LengthEdit,
    Kind::Insert,
    Kind::Delete,
];

struct Mutant {
    kind: Kind,
    seed: &'static str,
    detail: String,
    bytes: Vec<u8>,
}

/// Every top-level record boundary of every seed (at most half the budget; evenly spread
/// if there were more), then the random kinds in turn until there are [`MUTANTS`].
fn mutants(seeds: &[Seed], rng: &mut SplitMix64) -> Vec<Mutant> {
    let mut out = Vec::with_capacity(MUTANTS);
    let cuts: Vec<(usize, usize)> = seeds
        .iter()
        .enumerate()
        .flat_map(|(i, seed)| seed.boundaries().into_iter().map(move |c| (i, c)))
        .collect();
    let take = cuts.len().min(MUTANTS / 2);
    for k in 0..take {
        let (i, cut) = cuts[k * cuts.len() / take];
        let seed = &seeds[i];
        out.push(Mutant {
            kind: Kind::TruncateAtRecord,
            seed: seed.name,
            detail: format!("cut to {cut} of {} bytes", seed.bytes.len()),
            bytes: seed.bytes[..cut].to_vec(),
        });
    }
    let mut k = 0;
    while out.len() < MUTANTS {
        let kind = RANDOM_KINDS[k % RANDOM_KINDS.len()];
        k += 1;
        out.push(random_mutant(kind, seeds, rng));
    }
    out
}

fn random_mutant(kind: Kind, seeds: &[Seed], rng: &mut SplitMix64) -> Mutant {
    let chunked: Vec<&Seed> = seeds.iter().filter(|s| !s.chunks.is_empty()).collect();
    assert!(!chunked.is_empty(), "no seed has chunks");
    let (seed, detail, bytes) = match kind {
        Kind::ByteOverwrite => {
            let seed = rng.pick(seeds);
            let mut b = seed.bytes.clone();
            let at = rng.below(b.len());
            let old = b[at];
            b[at] = old ^ rng.between(1, 255) as u8;
            let detail = format!("byte {at}: {old:#04x} -> {:#04x}", b[at]);
            (seed.name, detail, b)
        }
        Kind::BitFlip => {
            let seed = rng.pick(seeds);
            let mut b = seed.bytes.clone();
            let at = rng.below(b.len());
            let bit = rng.below(8);
            b[at] ^= 1u8 << bit;
            (seed.name, format!("bit {bit} of byte {at}"), b)
        }
        Kind::TruncateInChunk => {
            let seed = *rng.pick(&chunked);
            let c = rng.pick(&seed.chunks);
            let cut = c.rec.at + rng.between(1, c.rec.end() - c.rec.at - 1);
            let detail = format!(
                "cut to {cut} of {} bytes, inside the chunk at {}..{}",
                seed.bytes.len(),
                c.rec.at,
                c.rec.end()
            );
            (seed.name, detail, seed.bytes[..cut].to_vec())
        }
        Kind::LengthEdit => length_edit(seeds, &chunked, rng),
        Kind::Insert => {
            let seed = rng.pick(seeds);
            let at = rng.below(seed.bytes.len() + 1);
            let n = rng.between(1, 16);
            let extra: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            let b = [&seed.bytes[..at], &extra[..], &seed.bytes[at..]].concat();
            (seed.name, format!("{n} random bytes inserted at {at}"), b)
        }
        Kind::Delete => {
            let seed = rng.pick(seeds);
            let n = rng.between(1, 16);
            let at = rng.below(seed.bytes.len() - n + 1);
            let b = [&seed.bytes[..at], &seed.bytes[at + n..]].concat();
            (seed.name, format!("{n} bytes deleted at {at}"), b)
        }
        Kind::TruncateAtRecord => unreachable!("record boundaries are enumerated, not drawn"),
    };
    Mutant {
        kind,
        seed,
        detail,
        bytes,
    }
}

/// A length that a reader must not trust: huge (a 1 GiB, 4 GiB or 2^64 allocation, one byte
/// past the file), or smaller than the real one (a record that ends early).
fn new_length(rng: &mut SplitMix64, old: u64, file_len: usize, max: u64) -> u64 {
    if old > 0 && rng.below(4) == 0 {
        return rng.next_u64() % old;
    }
    let huge = [
        1 << 30,
        u64::from(u32::MAX),
        file_len as u64 + 1,
        u64::MAX,
        1 << 62,
    ];
    (*rng.pick(&huge)).min(max)
}

fn length_edit(
    seeds: &[Seed],
    chunked: &[&Seed],
    rng: &mut SplitMix64,
) -> (&'static str, String, Vec<u8>) {
    let plain: Vec<&Seed> = seeds
        .iter()
        .filter(|s| s.chunks.iter().any(|c| !c.compressed))
        .collect();
    match rng.below(3) {
        // One of a chunk's own length fields.
        1 => {
            let seed = *rng.pick(chunked);
            let c = rng.pick(&seed.chunks);
            let mut b = seed.bytes.clone();
            let (field, at, wide) = *rng.pick(&[
                ("uncompressed_size", c.uncompressed_size_at, true),
                ("compression string length", c.compression_len_at, false),
                ("records length", c.records_len_at, true),
            ]);
            let old = if wide {
                u64_at(&b, at)
            } else {
                u64::from(u32_at(&b, at))
            };
            let max = if wide { u64::MAX } else { u64::from(u32::MAX) };
            let new = new_length(rng, old, b.len(), max);
            if wide {
                b[at..at + 8].copy_from_slice(&new.to_le_bytes());
            } else {
                b[at..at + 4].copy_from_slice(&(new as u32).to_le_bytes());
            }
            let detail = format!("{field} of the chunk at {}: {old} -> {new}", c.rec.at);
            (seed.name, detail, b)
        }
        // The length of a record inside an uncompressed chunk, with the chunk's CRC recomputed
        // and the data section's CRC cleared (0: not computed), so that the record parser meets
        // the edited length instead of a CRC mismatch.
        2 if !plain.is_empty() => {
            let seed = *rng.pick(&plain);
            let candidates: Vec<&Chunk> = seed.chunks.iter().filter(|c| !c.compressed).collect();
            let c = *rng.pick(&candidates);
            let inner = walk(&seed.bytes, c.records.start, c.records.end);
            let r = *rng.pick(&inner);
            let mut b = seed.bytes.clone();
            let new = new_length(rng, r.len, b.len(), u64::MAX);
            b[r.at + 1..r.at + 9].copy_from_slice(&new.to_le_bytes());
            let crc = crc32(&b[c.records.clone()]);
            b[c.crc_at..c.crc_at + 4].copy_from_slice(&crc.to_le_bytes());
            if let Some(end) = seed.records.iter().find(|x| x.op == OP_DATA_END) {
                b[end.body()..end.body() + 4].fill(0);
            }
            let detail = format!(
                "record {:#04x} at {} inside the chunk at {}: length {} -> {new} (chunk CRC recomputed)",
                r.op, r.at, c.rec.at, r.len
            );
            (seed.name, detail, b)
        }
        // A top-level record's length.
        _ => {
            let seed = rng.pick(seeds);
            let r = *rng.pick(&seed.records);
            let mut b = seed.bytes.clone();
            let new = new_length(rng, r.len, b.len(), u64::MAX);
            b[r.at + 1..r.at + 9].copy_from_slice(&new.to_le_bytes());
            let detail = format!(
                "record {:#04x} at {}: length {} -> {new}",
                r.op, r.at, r.len
            );
            (seed.name, detail, b)
        }
    }
}

/// One run of a command.
struct Run {
    code: Option<i32>,
    signal: Option<i32>,
    hung: bool,
    /// The largest `VmHWM` seen while it ran.
    peak_kib: u64,
    stderr: String,
}

impl Run {
    fn peak_mib(&self) -> f64 {
        self.peak_kib as f64 / 1024.0
    }

    fn panicked(&self) -> bool {
        self.stderr.contains("panicked") || self.stderr.contains("RUST_BACKTRACE")
    }

    fn crashed(&self) -> bool {
        !self.hung && (self.code.is_none() || self.panicked())
    }

    fn mentions_truncation(&self) -> bool {
        self.stderr.to_lowercase().contains("truncated")
    }

    fn names_offset(&self) -> bool {
        let e = self.stderr.to_lowercase();
        e.contains("offset") || e.contains("byte")
    }

    fn exit(&self) -> String {
        match (self.hung, self.code, self.signal) {
            (true, ..) => "hung".into(),
            (false, Some(c), _) => c.to_string(),
            (false, None, Some(sig)) => format!("signal {sig}"),
            (false, None, None) => "unknown".into(),
        }
    }
}

/// Stderr on one line, shortened.
fn excerpt(text: &str) -> String {
    let line = text.trim().replace('\n', " | ");
    if line.chars().count() > 300 {
        format!("{}...", line.chars().take(300).collect::<String>())
    } else {
        line
    }
}

fn vm_hwm_kib(pid: u32) -> Option<u64> {
    let status = fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

fn find_on_path(name: &str) -> Option<PathBuf> {
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// Runs ghlog under the timeout and, where `prlimit` works, the address-space limit.
struct Runner {
    prlimit: Option<PathBuf>,
    cwd: PathBuf,
}

impl Runner {
    fn new() -> Self {
        let prlimit = find_on_path("prlimit").filter(|p| {
            Command::new(p)
                .arg(format!("--as={ADDRESS_SPACE_BYTES}"))
                .arg("--")
                .arg("true")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
        });
        if prlimit.is_none() {
            eprintln!(
                "adversarial: no working `prlimit` on PATH: runs are not address-space limited"
            );
        }
        Self {
            prlimit,
            cwd: workspace(),
        }
    }

    /// Runs `ghlog ARGS`, stdout and stderr to `LABEL.stdout` / `LABEL.stderr` in `logs`.
    fn run(&self, args: &[String], logs: &Path, label: &str) -> Run {
        let ghlog = env!("CARGO_BIN_EXE_ghlog");
        // prlimit execs the command in place: the child's pid is ghlog's.
        let mut cmd = match &self.prlimit {
            Some(p) => {
                let mut c = Command::new(p);
                c.arg(format!("--as={ADDRESS_SPACE_BYTES}"))
                    .arg("--")
                    .arg(ghlog);
                c
            }
            None => Command::new(ghlog),
        };
        let stderr_path = logs.join(format!("{label}.stderr"));
        cmd.args(args)
            .current_dir(&self.cwd)
            .stdin(Stdio::null())
            .stdout(fs::File::create(logs.join(format!("{label}.stdout"))).unwrap())
            .stderr(fs::File::create(&stderr_path).unwrap());
        let mut child = cmd.spawn().unwrap();
        let pid = child.id();
        let started = Instant::now();
        let mut peak_kib = 0;
        let (status, hung) = loop {
            if let Some(kib) = vm_hwm_kib(pid) {
                peak_kib = peak_kib.max(kib);
            }
            if let Some(status) = child.try_wait().unwrap() {
                break (status, false);
            }
            let elapsed = started.elapsed();
            if elapsed > HANG_AFTER {
                let _ = child.kill();
                break (child.wait().unwrap(), true);
            }
            // Most runs are short: poll quickly at first, then every 10 ms.
            std::thread::sleep(if elapsed < Duration::from_millis(100) {
                Duration::from_millis(2)
            } else {
                Duration::from_millis(10)
            });
        };
        Run {
            code: status.code(),
            signal: status.signal(),
            hung,
            peak_kib,
            stderr: String::from_utf8_lossy(&fs::read(&stderr_path).unwrap()).into_owned(),
        }
    }
}

/// Every file under `dir` (recursively) whose name ends in `.tmp`.
fn tmp_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = fs::read_dir(&d) else {
            continue;
        };
        for e in entries {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.to_string_lossy().ends_with(".tmp") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The three runs of one log and what went wrong in them.
struct Checked {
    log: PathBuf,
    info: Run,
    extract: Run,
    pseudo: Run,
    problems: Vec<String>,
}

const STREAM_FILES: [&str; 6] = [
    "info.stdout",
    "info.stderr",
    "extract.stdout",
    "extract.stderr",
    "pseudolabel.stdout",
    "pseudolabel.stderr",
];

/// Writes `bytes` to `work/name` and runs info, extract and pseudolabel on it, outputs in `work`.
fn run_log(runner: &Runner, work: &Path, name: &str, bytes: &[u8], models: &Path) -> Checked {
    fs::create_dir_all(work).unwrap();
    let log = work.join(name);
    fs::write(&log, bytes).unwrap();
    let extract_out = work.join("extract");
    let pseudo_out = work.join("out.mcap");
    let mut problems = Vec::new();
    let mut step = |label: &str, args: Vec<String>, rss_bound_mib: f64| -> Run {
        let run = runner.run(&args, work, label);
        if run.hung {
            problems.push(format!(
                "{label}: hung (killed after {} s)",
                HANG_AFTER.as_secs()
            ));
        } else if run.code.is_none() {
            problems.push(format!(
                "{label}: killed by {}: {}",
                run.exit(),
                excerpt(&run.stderr)
            ));
        } else if !run.code.is_some_and(|c| EXIT_CODES.contains(&c)) {
            problems.push(format!(
                "{label}: exit code {}: {}",
                run.exit(),
                excerpt(&run.stderr)
            ));
        }
        if run.panicked() {
            problems.push(format!("{label}: panicked: {}", excerpt(&run.stderr)));
        }
        if run.peak_mib() > rss_bound_mib {
            problems.push(format!(
                "{label}: peak RSS {:.1} MiB over the {rss_bound_mib} MiB bound",
                run.peak_mib()
            ));
        }
        let left = tmp_files(work);
        if !left.is_empty() {
            problems.push(format!("{label}: left temporary files {left:?}"));
        }
        run
    };
    let info = step("info", vec!["info".into(), s(&log)], INFO_EXTRACT_RSS_MIB);
    let extract = step(
        "extract",
        vec![
            "extract".into(),
            s(&log),
            "-o".into(),
            s(&extract_out),
            "--format".into(),
            "png".into(),
        ],
        INFO_EXTRACT_RSS_MIB,
    );
    let pseudo = step(
        "pseudolabel",
        vec![
            "pseudolabel".into(),
            s(&log),
            "--models".into(),
            s(models),
            "-o".into(),
            s(&pseudo_out),
            "--threads".into(),
            "1".into(),
        ],
        PSEUDOLABEL_RSS_MIB,
    );
    if pseudo.code == Some(1) && pseudo_out.exists() {
        problems.push("pseudolabel exited 1 but left its output".into());
    }
    if fs::read(&log).unwrap() != bytes {
        problems.push("the input log was modified".into());
    }
    // Nothing but the log, the captured streams and the two outputs: a topic or file name from
    // the log never takes a write elsewhere.
    for e in fs::read_dir(work).unwrap() {
        let n = e.unwrap().file_name().to_string_lossy().into_owned();
        if n != name && n != "extract" && n != "out.mcap" && !STREAM_FILES.contains(&n.as_str()) {
            problems.push(format!("`{n}` written beside the outputs"));
        }
    }
    Checked {
        log,
        info,
        extract,
        pseudo,
        problems,
    }
}

/// Where the structural verdicts of one log disagree.
/// `info` reads a whole file only when it has no index (otherwise it reads the summary and the
/// first frame of each topic, like `mcap info`): only then must it see what the others see.
fn verdict_disagreements(c: &Checked, info_reads_all: bool) -> Vec<String> {
    let (info, extract, pseudo) = (&c.info, &c.extract, &c.pseudo);
    // A crash or a hang is a problem already; its exit code says nothing about the log.
    if [info, extract, pseudo].iter().any(|r| r.code.is_none()) {
        return Vec::new();
    }
    let mut out = Vec::new();
    let (extract_failed, pseudo_failed) = (extract.code == Some(1), pseudo.code == Some(1));
    if extract_failed != pseudo_failed {
        out.push(format!(
            "extract exits {}, pseudolabel exits {}: extract said `{}`; pseudolabel said `{}`",
            extract.exit(),
            pseudo.exit(),
            excerpt(&extract.stderr),
            excerpt(&pseudo.stderr)
        ));
    }
    if extract.mentions_truncation() != pseudo.mentions_truncation() {
        out.push(format!(
            "only {} mentions truncation: extract said `{}`; pseudolabel said `{}`",
            if extract.mentions_truncation() {
                "extract"
            } else {
                "pseudolabel"
            },
            excerpt(&extract.stderr),
            excerpt(&pseudo.stderr)
        ));
    }
    if info_reads_all
        && extract_failed
        && pseudo_failed
        && extract.names_offset()
        && pseudo.names_offset()
        && !matches!(info.code, Some(1 | 3))
    {
        out.push(format!(
            "extract and pseudolabel fail at a byte offset (`{}`), info exits {}",
            excerpt(&extract.stderr),
            info.exit()
        ));
    }
    out
}

struct Outcome {
    index: usize,
    label: String,
    checked: Checked,
    disagreements: Vec<String>,
}

fn check_mutant(runner: &Runner, root: &Path, models: &Path, index: usize, m: &Mutant) -> Outcome {
    let work = root.join(format!("{index:03}"));
    let name = format!("{}-{}.mcap", m.kind.name(), m.seed);
    let checked = run_log(runner, &work, &name, &m.bytes, models);
    let disagreements = verdict_disagreements(&checked, m.seed.contains("unchunked"));
    if checked.problems.is_empty() && disagreements.is_empty() {
        // Passed: its outputs are not needed (the mutant and its stderr stay).
        let _ = fs::remove_dir_all(work.join("extract"));
        let _ = fs::remove_file(work.join("out.mcap"));
    }
    Outcome {
        index,
        label: format!(
            "#{index:03} {} of {} ({}), {}",
            m.kind.name(),
            m.seed,
            m.detail,
            checked.log.display()
        ),
        checked,
        disagreements,
    }
}

fn first_20(lines: &[String]) -> String {
    lines
        .iter()
        .take(20)
        .map(|l| format!("  {l}"))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn mutated_logs_never_crash_hang_or_disagree() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let seeds = seed_logs(&dir.path().join("seeds"));
    let runner = Runner::new();

    // The seeds themselves pass cleanly under the same limits, else every verdict below is noise.
    for seed in &seeds {
        let work = dir.path().join("seed-runs").join(seed.name);
        let c = run_log(&runner, &work, "seed.mcap", &seed.bytes, &models);
        let codes = [c.info.code, c.extract.code, c.pseudo.code];
        assert!(
            c.problems.is_empty() && codes == [Some(0); 3],
            "seed `{}` must pass cleanly under the limits: exits {codes:?}, problems {:?}\n\
             info: {}\nextract: {}\npseudolabel: {}",
            seed.name,
            c.problems,
            excerpt(&c.info.stderr),
            excerpt(&c.extract.stderr),
            excerpt(&c.pseudo.stderr)
        );
    }

    let mutants = mutants(&seeds, &mut SplitMix64(PRNG_SEED));
    assert_eq!(mutants.len(), MUTANTS);
    let mut kinds: BTreeMap<&str, usize> = BTreeMap::new();
    for m in &mutants {
        *kinds.entry(m.kind.name()).or_default() += 1;
    }

    let root = dir.path().join("mutants");
    let next = AtomicUsize::new(0);
    let outcomes = Mutex::new(Vec::with_capacity(MUTANTS));
    let workers = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .clamp(1, 4);
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| loop {
                let index = next.fetch_add(1, Ordering::Relaxed);
                let Some(mutant) = mutants.get(index) else {
                    break;
                };
                let outcome = check_mutant(&runner, &root, &models, index, mutant);
                outcomes.lock().unwrap().push(outcome);
            });
        }
    });
    let mut outcomes = outcomes.into_inner().unwrap();
    outcomes.sort_by_key(|o| o.index);

    let runs: Vec<&Run> = outcomes
        .iter()
        .flat_map(|o| [&o.checked.info, &o.checked.extract, &o.checked.pseudo])
        .collect();
    let crashes = runs.iter().filter(|r| r.crashed()).count();
    let hangs = runs.iter().filter(|r| r.hung).count();
    let mut exit_counts: BTreeMap<i32, usize> = EXIT_CODES.iter().map(|&c| (c, 0)).collect();
    for r in &runs {
        if let (false, Some(c)) = (r.hung, r.code) {
            *exit_counts.entry(c).or_default() += 1;
        }
    }
    let exits = exit_counts
        .iter()
        .map(|(c, n)| format!("{c}:{n}"))
        .collect::<Vec<_>>()
        .join(" ");
    let max_info_extract = outcomes
        .iter()
        .map(|o| o.checked.info.peak_kib.max(o.checked.extract.peak_kib))
        .max()
        .unwrap_or(0);
    let max_pseudo = outcomes
        .iter()
        .map(|o| o.checked.pseudo.peak_kib)
        .max()
        .unwrap_or(0);
    eprintln!(
        "adversarial: kinds {}; {} workers; address-space limit {}",
        kinds
            .iter()
            .map(|(k, n)| format!("{k}:{n}"))
            .collect::<Vec<_>>()
            .join(" "),
        workers,
        if runner.prlimit.is_some() {
            "4 GiB (prlimit)"
        } else {
            "none (no prlimit)"
        }
    );
    eprintln!(
        "adversarial: {} mutants, {} runs, {crashes} crashes, {hangs} hangs, max RSS info/extract {:.1} MiB, pseudolabel {:.1} MiB, exits {exits}",
        outcomes.len(),
        runs.len(),
        max_info_extract as f64 / 1024.0,
        max_pseudo as f64 / 1024.0,
    );

    let problems: Vec<String> = outcomes
        .iter()
        .flat_map(|o| {
            o.checked
                .problems
                .iter()
                .map(move |p| format!("{}: {p}", o.label))
        })
        .collect();
    let disagreements: Vec<String> = outcomes
        .iter()
        .flat_map(|o| {
            o.disagreements
                .iter()
                .map(move |d| format!("{}: {d}", o.label))
        })
        .collect();
    let failed = !problems.is_empty() || !disagreements.is_empty();
    // Keep the mutants of a failed run for a look (the path is in the message).
    let kept = if failed { Some(dir.keep()) } else { None };
    assert!(
        !failed,
        "{} problems and {} verdict disagreements in {} runs (mutants kept in {}).\n\
         Problems (first 20):\n{}\nDisagreements (first 20):\n{}",
        problems.len(),
        disagreements.len(),
        runs.len(),
        kept.map(|p| p.display().to_string()).unwrap_or_default(),
        first_20(&problems),
        first_20(&disagreements)
    );
}
