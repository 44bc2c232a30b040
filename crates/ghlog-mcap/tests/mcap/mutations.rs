//! Bounded, deterministic fuzzing that runs with the test suite: valid image messages and a
//! valid MCAP file are mutated many thousand times (bit flips, truncations, length fields set
//! to huge values, insertions), and every result must be handled without a panic. The unbounded
//! fuzzers are in `fuzz/` (docs/fuzzing.md).

use ghlog_fixtures::{frame, scene::splitmix, write_log, FrameEncoding, LogSpec};
use ghlog_frames::compressed::decode_compressed;
use ghlog_frames::raw::decode_raw;
use ghlog_mcap::image_msg::{decode_image, Family, ImagePayload, ImageSchema};
use ghlog_mcap::read::{LogSet, ReadFilter};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = splitmix(self.0);
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn mutate(rng: &mut Rng, input: &[u8]) -> Vec<u8> {
    let mut b = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        match rng.below(5) {
            0 if !b.is_empty() => {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
            1 => b.truncate(rng.below(b.len() + 1)),
            2 if b.len() >= 4 => {
                // A length or size field set to something huge.
                let i = rng.below(b.len() - 3);
                let v = [0xffff_ffffu32, 0x7fff_ffff, 0x1000_0000, 65_536][rng.below(4)];
                b[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
            3 => {
                let i = rng.below(b.len() + 1);
                b.insert(i, rng.next() as u8);
            }
            _ if !b.is_empty() => {
                let i = rng.below(b.len());
                b[i] = rng.next() as u8;
            }
            _ => {}
        }
    }
    b
}

#[test]
fn mutated_image_messages_never_panic() {
    let mut rng = Rng(42);
    let mut decoded = 0;
    for family in [
        Family::Ros2,
        Family::Ros1,
        Family::FoxgloveProtobuf,
        Family::FoxgloveJson,
    ] {
        for encoding in [
            FrameEncoding::Raw("bgr8"),
            FrameEncoding::Raw("mono16"),
            FrameEncoding::Jpeg,
            FrameEncoding::Png,
        ] {
            let spec = LogSpec::new(family, encoding).size(12, 8);
            let (bytes, _) = frame(&spec, 0).unwrap();
            let schema = ImageSchema {
                family,
                kind: encoding.kind(),
            };
            for _ in 0..3000 {
                let m = mutate(&mut rng, &bytes);
                if let Ok(msg) = decode_image(schema, &m) {
                    decoded += 1;
                    match &msg.payload {
                        ImagePayload::Raw(raw) => {
                            let _ = decode_raw(raw, ghlog_frames::Limits::default());
                        }
                        ImagePayload::Compressed { data, format }
                        | ImagePayload::Video { data, format } => {
                            let _ =
                                decode_compressed(data, format, ghlog_frames::Limits::default());
                        }
                    }
                }
            }
        }
    }
    // Some mutations (payload bytes) leave a decodable message: the decoders were exercised
    // past the header.
    assert!(decoded > 1000, "{decoded}");
}

#[test]
fn mutated_mcap_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("src.mcap");
    let mut spec = LogSpec::new(Family::Ros2, FrameEncoding::Raw("rgb8"))
        .frames(4)
        .size(8, 6);
    spec.chunk_size = 512;
    write_log(&path, &spec).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let mut rng = Rng(7);
    let target = dir.path().join("m.mcap");
    let (mut ok, mut failed) = (0, 0);
    for _ in 0..1500 {
        std::fs::write(&target, mutate(&mut rng, &bytes)).unwrap();
        let Ok(set) = LogSet::open(std::slice::from_ref(&target)) else {
            failed += 1;
            continue;
        };
        match set.read(&ReadFilter::default()) {
            Ok(stream) => {
                for ev in stream {
                    if ev.is_err() {
                        failed += 1;
                        break;
                    }
                }
                ok += 1;
            }
            Err(_) => failed += 1,
        }
    }
    assert!(ok > 0 && failed > 0, "ok {ok} failed {failed}");
}
