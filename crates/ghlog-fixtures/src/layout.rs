//! Camera logs in every layout of MCAP's optional features, written record by record: chunks,
//! message indexes, chunk indexes, statistics, schemas and channels repeated in the summary,
//! metadata and attachment indexes, summary offsets, and records padded with bytes a later
//! version of the format may add (which readers must skip). The same features as the official
//! conformance suite's variants, with image messages in them, so every command can be run over
//! every layout.
//!
//! Every CRC is computed (chunks, attachments, the data section and the summary), so a reader
//! that checks them is held to them.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context as _;
use ghlog_mcap::schemas::image_schema;
use image::GrayImage;
use mcap::records::op;

use crate::LogSpec;

/// One optional feature of the format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Feature {
    /// Messages in (uncompressed) chunks.
    Chunks,
    /// A message index after each chunk (with chunks only).
    MessageIndexes,
    /// Chunk indexes in the summary (with chunks only).
    ChunkIndexes,
    /// A statistics record in the summary.
    Statistics,
    /// Schemas repeated in the summary.
    RepeatSchemas,
    /// Channels repeated in the summary.
    RepeatChannels,
    /// Metadata and attachment indexes in the summary.
    MetadataAttachmentIndexes,
    /// Summary offset records.
    SummaryOffsets,
    /// Three bytes after the known fields of every record that has an end of its own.
    Padding,
}

impl Feature {
    /// The suite's short name (`ch`, `mx`, ...; `ax-mdx` for both indexes).
    pub fn short(self) -> &'static str {
        match self {
            Feature::Chunks => "ch",
            Feature::MessageIndexes => "mx",
            Feature::ChunkIndexes => "chx",
            Feature::Statistics => "st",
            Feature::RepeatSchemas => "rsh",
            Feature::RepeatChannels => "rch",
            Feature::MetadataAttachmentIndexes => "ax-mdx",
            Feature::SummaryOffsets => "sum",
            Feature::Padding => "pad",
        }
    }
}

/// A set of features.
pub type Layout = Vec<Feature>;

/// Every layout: without chunks, or with them and any of their indexes; any of the summary's
/// parts; padded or not (320 in all).
pub fn all_layouts() -> Vec<Layout> {
    use Feature::*;
    let summary_parts = [
        Statistics,
        RepeatSchemas,
        RepeatChannels,
        MetadataAttachmentIndexes,
        SummaryOffsets,
        Padding,
    ];
    let mut out = Vec::new();
    for chunk_bits in 0..5u32 {
        let chunk: Layout = match chunk_bits {
            0 => vec![],
            1 => vec![Chunks],
            2 => vec![Chunks, MessageIndexes],
            3 => vec![Chunks, ChunkIndexes],
            _ => vec![Chunks, MessageIndexes, ChunkIndexes],
        };
        for bits in 0..(1u32 << summary_parts.len()) {
            let mut layout = chunk.clone();
            for (i, f) in summary_parts.iter().enumerate() {
                if bits & (1 << i) != 0 {
                    layout.push(*f);
                }
            }
            out.push(layout);
        }
    }
    out
}

/// A layout's name, its features' short names joined by `-` (`plain` for none).
pub fn layout_name(layout: &[Feature]) -> String {
    if layout.is_empty() {
        return "plain".into();
    }
    layout
        .iter()
        .map(|f| f.short())
        .collect::<Vec<_>>()
        .join("-")
}

/// The metadata record every layout log holds.
pub const LAYOUT_METADATA: &str = "ghlog-fixtures.layout";
/// The attachment every layout log holds.
pub const LAYOUT_ATTACHMENT: &str = "calibration.yaml";

struct Out {
    bytes: Vec<u8>,
    pad: bool,
}

impl Out {
    /// Appends a record; `padded` records get the layout's padding after their fields.
    fn record(&mut self, opcode: u8, body: &[u8], padded: bool) -> u64 {
        let at = self.bytes.len() as u64;
        self.bytes.extend(record(opcode, body, padded && self.pad));
        at
    }
}

fn record(opcode: u8, body: &[u8], pad: bool) -> Vec<u8> {
    let extra: &[u8] = if pad { &[1, 0xff, 0xff] } else { &[] };
    let mut out = Vec::with_capacity(9 + body.len() + extra.len());
    out.push(opcode);
    out.extend(((body.len() + extra.len()) as u64).to_le_bytes());
    out.extend(body);
    out.extend(extra);
    out
}

fn string(out: &mut Vec<u8>, s: &str) {
    out.extend((s.len() as u32).to_le_bytes());
    out.extend(s.as_bytes());
}

fn prefixed32(out: &mut Vec<u8>, body: &[u8]) {
    out.extend((body.len() as u32).to_le_bytes());
    out.extend(body);
}

fn string_map(out: &mut Vec<u8>, map: &BTreeMap<String, String>) {
    let mut body = Vec::new();
    for (k, v) in map {
        string(&mut body, k);
        string(&mut body, v);
    }
    prefixed32(out, &body);
}

/// Writes `spec`'s camera log in `layout`, with one metadata record and one attachment; returns
/// the hand labels of its frames by log time.
pub fn write_layout_log(
    path: &Path,
    spec: &LogSpec,
    layout: &[Feature],
) -> anyhow::Result<BTreeMap<u64, GrayImage>> {
    let has = |f: Feature| layout.contains(&f);
    let mut out = Out {
        bytes: mcap::MAGIC.to_vec(),
        pad: has(Feature::Padding),
    };
    let mut header = Vec::new();
    string(&mut header, "");
    string(&mut header, "ghlog-fixtures layout");
    out.record(op::HEADER, &header, true);

    let s = image_schema(spec.family, spec.encoding.kind());
    let mut schema = Vec::new();
    schema.extend(1u16.to_le_bytes());
    string(&mut schema, s.name);
    string(&mut schema, s.encoding);
    prefixed32(&mut schema, &s.data);
    let mut channel = Vec::new();
    channel.extend(1u16.to_le_bytes());
    channel.extend(1u16.to_le_bytes());
    string(&mut channel, &spec.topic);
    string(&mut channel, s.message_encoding);
    string_map(&mut channel, &BTreeMap::new());

    let mut labels = BTreeMap::new();
    let mut messages = Vec::new();
    for i in 0..spec.frames {
        let (data, label) = crate::frame(spec, i)?;
        let t = spec.log_time(i);
        labels.insert(t, label);
        let mut m = Vec::new();
        m.extend(1u16.to_le_bytes());
        m.extend(i.to_le_bytes());
        m.extend(t.to_le_bytes());
        m.extend(t.to_le_bytes());
        m.extend(data);
        messages.push((t, m));
    }
    let (start, end) = (
        messages.first().map_or(0, |m| m.0),
        messages.last().map_or(0, |m| m.0),
    );

    let mut chunk_indexes = Vec::new();
    if has(Feature::Chunks) {
        // Two chunks: the schema and channel in the first, the messages split between them.
        let (first, second) = messages.split_at(messages.len().div_ceil(2));
        for (n, part) in [first, second].into_iter().enumerate() {
            let mut records = Vec::new();
            if n == 0 {
                records.extend(record(op::SCHEMA, &schema, out.pad));
                records.extend(record(op::CHANNEL, &channel, out.pad));
            }
            let mut index = Vec::new();
            for (t, m) in part {
                index.extend(t.to_le_bytes());
                index.extend((records.len() as u64).to_le_bytes());
                records.extend(record(op::MESSAGE, m, false));
            }
            let (c_start, c_end) = (
                part.first().map_or(0, |m| m.0),
                part.last().map_or(0, |m| m.0),
            );
            let mut body = Vec::new();
            body.extend(c_start.to_le_bytes());
            body.extend(c_end.to_le_bytes());
            body.extend((records.len() as u64).to_le_bytes());
            body.extend(crc32fast::hash(&records).to_le_bytes());
            string(&mut body, "");
            body.extend((records.len() as u64).to_le_bytes());
            body.extend(&records);
            let chunk_at = out.record(op::CHUNK, &body, true);
            let chunk_len = out.bytes.len() as u64 - chunk_at;
            let mut index_offsets = BTreeMap::new();
            if has(Feature::MessageIndexes) && !part.is_empty() {
                let mut mx = Vec::new();
                mx.extend(1u16.to_le_bytes());
                prefixed32(&mut mx, &index);
                index_offsets.insert(1u16, out.record(op::MESSAGE_INDEX, &mx, true));
            }
            let index_len = out.bytes.len() as u64 - chunk_at - chunk_len;
            let mut ci = Vec::new();
            ci.extend(c_start.to_le_bytes());
            ci.extend(c_end.to_le_bytes());
            ci.extend(chunk_at.to_le_bytes());
            ci.extend(chunk_len.to_le_bytes());
            let mut offsets = Vec::new();
            for (id, at) in &index_offsets {
                offsets.extend(id.to_le_bytes());
                offsets.extend(at.to_le_bytes());
            }
            prefixed32(&mut ci, &offsets);
            ci.extend(index_len.to_le_bytes());
            string(&mut ci, "");
            ci.extend((records.len() as u64).to_le_bytes());
            ci.extend((records.len() as u64).to_le_bytes());
            chunk_indexes.push(ci);
        }
    } else {
        out.record(op::SCHEMA, &schema, true);
        out.record(op::CHANNEL, &channel, true);
        for (_, m) in &messages {
            out.record(op::MESSAGE, m, false);
        }
    }

    let meta_values: BTreeMap<String, String> = [("layout".to_string(), layout_name(layout))]
        .into_iter()
        .collect();
    let mut metadata = Vec::new();
    string(&mut metadata, LAYOUT_METADATA);
    string_map(&mut metadata, &meta_values);
    let metadata_at = out.record(op::METADATA, &metadata, true);
    let metadata_len = out.bytes.len() as u64 - metadata_at;

    let attachment_data = b"camera_matrix: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n";
    let mut attachment = Vec::new();
    attachment.extend(start.to_le_bytes());
    attachment.extend(start.to_le_bytes());
    string(&mut attachment, LAYOUT_ATTACHMENT);
    string(&mut attachment, "application/yaml");
    attachment.extend((attachment_data.len() as u64).to_le_bytes());
    attachment.extend(attachment_data);
    let crc = crc32fast::hash(&attachment);
    attachment.extend(crc.to_le_bytes());
    let attachment_at = out.record(op::ATTACHMENT, &attachment, true);
    let attachment_len = out.bytes.len() as u64 - attachment_at;

    let data_crc = crc32fast::hash(&out.bytes);
    out.record(op::DATA_END, &data_crc.to_le_bytes(), false);

    // The summary: groups of records of one opcode each.
    let summary_start = out.bytes.len() as u64;
    let mut groups: Vec<(u8, u64, u64)> = Vec::new();
    let mut group = |out: &mut Out, opcode: u8, bodies: &[Vec<u8>]| {
        if bodies.is_empty() {
            return;
        }
        let at = out.bytes.len() as u64;
        for b in bodies {
            out.record(opcode, b, true);
        }
        groups.push((opcode, at, out.bytes.len() as u64 - at));
    };
    if has(Feature::RepeatSchemas) {
        group(&mut out, op::SCHEMA, std::slice::from_ref(&schema));
    }
    if has(Feature::RepeatChannels) {
        group(&mut out, op::CHANNEL, std::slice::from_ref(&channel));
    }
    if has(Feature::Statistics) {
        let mut st = Vec::new();
        st.extend((messages.len() as u64).to_le_bytes());
        st.extend(1u16.to_le_bytes());
        st.extend(1u32.to_le_bytes());
        st.extend(1u32.to_le_bytes());
        st.extend(1u32.to_le_bytes());
        let chunks = if has(Feature::Chunks) { 2u32 } else { 0 };
        st.extend(chunks.to_le_bytes());
        st.extend(start.to_le_bytes());
        st.extend(end.to_le_bytes());
        let mut counts = Vec::new();
        counts.extend(1u16.to_le_bytes());
        counts.extend((messages.len() as u64).to_le_bytes());
        prefixed32(&mut st, &counts);
        group(&mut out, op::STATISTICS, &[st]);
    }
    if has(Feature::ChunkIndexes) {
        group(&mut out, op::CHUNK_INDEX, &chunk_indexes);
    }
    if has(Feature::MetadataAttachmentIndexes) {
        let mut mdx = Vec::new();
        mdx.extend(metadata_at.to_le_bytes());
        mdx.extend(metadata_len.to_le_bytes());
        string(&mut mdx, LAYOUT_METADATA);
        group(&mut out, op::METADATA_INDEX, &[mdx]);
        let mut ax = Vec::new();
        ax.extend(attachment_at.to_le_bytes());
        ax.extend(attachment_len.to_le_bytes());
        ax.extend(start.to_le_bytes());
        ax.extend(start.to_le_bytes());
        ax.extend((attachment_data.len() as u64).to_le_bytes());
        string(&mut ax, LAYOUT_ATTACHMENT);
        string(&mut ax, "application/yaml");
        group(&mut out, op::ATTACHMENT_INDEX, &[ax]);
    }
    let summary_offset_start = out.bytes.len() as u64;
    let with_offsets = has(Feature::SummaryOffsets) && !groups.is_empty();
    if with_offsets {
        for (opcode, at, len) in groups.clone() {
            let mut so = vec![opcode];
            so.extend(at.to_le_bytes());
            so.extend(len.to_le_bytes());
            out.record(op::SUMMARY_OFFSET, &so, true);
        }
    }
    let has_summary = out.bytes.len() as u64 > summary_start;
    let mut footer = Vec::new();
    footer.extend((if has_summary { summary_start } else { 0 }).to_le_bytes());
    footer.extend(
        (if with_offsets {
            summary_offset_start
        } else {
            0
        })
        .to_le_bytes(),
    );
    // The summary CRC covers the summary and the footer up to the CRC itself.
    let mut covered = out
        .bytes
        .get(summary_start as usize..)
        .unwrap_or_default()
        .to_vec();
    covered.push(op::FOOTER);
    covered.extend(20u64.to_le_bytes());
    covered.extend(&footer);
    let summary_crc = if has_summary {
        crc32fast::hash(&covered)
    } else {
        0
    };
    footer.extend(summary_crc.to_le_bytes());
    out.record(op::FOOTER, &footer, false);
    out.bytes.extend(mcap::MAGIC);
    fs_err::write(path, &out.bytes)
        .with_context(|| format!("cannot write `{}`", path.display()))?;
    Ok(labels)
}
