//! What the pipeline's threads hand each other: a camera message to decode, a decoded frame
//! with the sources' inputs, and the sources' reduced outputs.

use ghlog_mcap::image_msg::{Family, ImageSchema, Stamp};

#[derive(Clone)]
pub(crate) struct Frame {
    pub(crate) seq: u64,
    pub(crate) topic: String,
    pub(crate) family: Family,
    pub(crate) log_time: u64,
    pub(crate) publish_time: u64,
    pub(crate) stamp: Stamp,
    pub(crate) frame_id: String,
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) rgb: Vec<u8>,
}

/// A camera message of the pipeline that gave no frame, in its place (`seq`): skipped with its
/// reason, which the report gives in words.
#[derive(Debug)]
pub(crate) struct Failed {
    pub(crate) seq: u64,
    pub(crate) error: ghlog_mcap::DecodeError,
}

pub(crate) struct Prepared {
    pub(crate) frame: Frame,
    pub(crate) inputs: Vec<Vec<f32>>,
}

pub(crate) struct Inferred {
    pub(crate) frame: Frame,
    /// Per source, at the model's output size.
    pub(crate) outputs: Vec<SourceOutput>,
}

pub(crate) enum ToDecode {
    /// An image message, decoded on the decoding thread.
    Message {
        seq: u64,
        topic: String,
        family: Family,
        schema: ImageSchema,
        log_time: u64,
        publish_time: u64,
        data: Vec<u8>,
    },
    /// A video frame, decoded in log order by its topic's decoder on the writing thread.
    Decoded(Frame),
}

/// What post-processing needs of one source's logits, reduced on the inference thread straight
/// from ONNX Runtime's output buffer (the logits themselves are never copied).
pub(crate) struct SourceOutput {
    /// Output height and width.
    pub(crate) h: usize,
    pub(crate) w: usize,
    /// Argmax class per pixel.
    pub(crate) labels: Vec<u8>,
    /// Max softmax probability per pixel (with `--min-confidence`, or `--maps` for unanimity
    /// and majority).
    pub(crate) confidence: Option<Vec<f32>>,
    /// Softmax `[C, h, w]` (soft fusion only).
    pub(crate) probs: Option<Vec<f32>>,
}
