//! The pipeline's stages off the writing thread: decoding camera messages into model inputs,
//! and running every source model on batches (logits reduced on the inference thread).

use std::borrow::Cow;
use std::sync::mpsc::{Receiver, SyncSender};
use std::time::Duration;

use ghlog_frames::{decode_payload, Limits};
use ghlog_infer::config::Source;
use ghlog_infer::process::preprocess;
use ghlog_infer::runtime::{InferError, SourceModel};
use ghlog_mcap::image_msg::{decode_image, ImageMessage, ImagePayload, RawImage};
use ghlog_mcap::DecodeError;

use crate::error::PseudolabelError;
use crate::messages::{Failed, Frame, Inferred, Prepared, SourceOutput, ToDecode};
use crate::post::{reduce, BadOutput, Needs};

pub(crate) fn rgb8(img: image::DynamicImage) -> Vec<u8> {
    match img {
        image::DynamicImage::ImageRgb8(b) => b.into_raw(),
        other => other.to_rgb8().into_raw(),
    }
}

pub(crate) fn decode_frame(msg: ToDecode, limits: Limits) -> Result<Frame, DecodeError> {
    let (seq, topic, family, schema, log_time, publish_time, data) = match msg {
        ToDecode::Decoded(frame) => return Ok(frame),
        ToDecode::Message {
            seq,
            topic,
            family,
            schema,
            log_time,
            publish_time,
            data,
        } => (seq, topic, family, schema, log_time, publish_time, data),
    };
    let m = decode_image(schema, &data)?;
    let img = decode_payload(&m.payload, limits)?;
    let (width, height) = (img.width(), img.height());
    if width == 0 || height == 0 {
        return Err(DecodeError::Empty { width, height });
    }
    Ok(Frame {
        seq,
        topic,
        family,
        log_time,
        publish_time,
        stamp: m.stamp,
        frame_id: m.frame_id.into_owned(),
        width,
        height,
        rgb: rgb8(img),
    })
}

/// How one label image or colour view is written into the log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ImageOut {
    /// Raw pixels (`mono8` or `rgb8`).
    Raw,
    /// A PNG file in a `CompressedImage`.
    Png,
    /// A JPEG file in a `CompressedImage`, at this quality.
    Jpeg(u8),
}

impl ImageOut {
    /// The message kind of a topic written this way.
    pub(crate) fn kind(self) -> ghlog_mcap::image_msg::ImageKind {
        match self {
            ImageOut::Raw => ghlog_mcap::image_msg::ImageKind::Raw,
            ImageOut::Png | ImageOut::Jpeg(_) => ghlog_mcap::image_msg::ImageKind::Compressed,
        }
    }
}

/// A frame's label image (`channels` 1: class ids, a doubt map) or colour view (`channels`
/// 3) as a message of the frame's stamp and frame id, written `how`.
pub(crate) fn image_message(
    frame: &Frame,
    channels: u8,
    data: &[u8],
    how: ImageOut,
) -> ImageMessage<'static> {
    let (w, h) = (frame.width, frame.height);
    let compressed = |format: &'static str, bytes: Option<Vec<u8>>| ImagePayload::Compressed {
        format: Cow::Borrowed(format),
        // The pipeline made `data` of this frame's size: an encoder cannot refuse it.
        data: Cow::Owned(bytes.unwrap_or_default()),
    };
    let payload = match how {
        ImageOut::Raw => ImagePayload::Raw(RawImage {
            width: w,
            height: h,
            encoding: Cow::Borrowed(if channels == 1 { "mono8" } else { "rgb8" }),
            is_bigendian: false,
            step: w * u32::from(channels),
            data: Cow::Owned(data.to_vec()),
        }),
        ImageOut::Png => compressed("png", ghlog_output::pixels_png_bytes(w, h, channels, data)),
        ImageOut::Jpeg(quality) => {
            compressed("jpeg", ghlog_output::rgb_jpeg_bytes(w, h, data, quality))
        }
    };
    ImageMessage {
        stamp: frame.stamp,
        frame_id: Cow::Owned(frame.frame_id.clone()),
        payload,
    }
}

/// The soft-target message of a frame: its distribution `[pixels, classes]`, raw
/// `8UC<classes>` (the ROS encoding of `classes` 8-bit channels), whatever the label format.
pub(crate) fn distribution_message<'a>(
    frame: &'a Frame,
    distribution: &'a [u8],
) -> ImageMessage<'a> {
    let (w, h) = (frame.width, frame.height);
    let pixels = (w as usize * h as usize).max(1);
    let classes = distribution.len() / pixels;
    ImageMessage {
        stamp: frame.stamp,
        frame_id: Cow::Borrowed(&frame.frame_id),
        payload: ImagePayload::Raw(RawImage {
            width: w,
            height: h,
            encoding: Cow::Owned(format!("8UC{classes}")),
            is_bigendian: false,
            step: w * classes as u32,
            data: Cow::Borrowed(distribution),
        }),
    }
}

/// Lets ONNX Runtime's threads have the cores first: the calling helper thread (reading and
/// writing, decoding, post-processing) runs when they wait. A preempted ONNX Runtime thread stalls every other one
/// at the next barrier of a parallel operator, so helpers at equal priority cost more than their
/// own CPU time. Helpers cannot starve: when they fall behind, the models run out of input and
/// wait. Best effort: where the policy cannot be set, nothing changes.
pub(crate) fn yield_to_models() {
    #[cfg(target_os = "linux")]
    {
        use thread_priority::{
            set_thread_priority_and_policy, thread_native_id, NormalThreadSchedulePolicy,
            ThreadPriority, ThreadSchedulePolicy,
        };
        let _ = set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Min,
            ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle),
        );
    }
}

pub(crate) fn decode_stage(
    rx: Receiver<ToDecode>,
    tx: SyncSender<Result<Prepared, Failed>>,
    sources: &[Source],
    limits: Limits,
) {
    yield_to_models();
    for msg in rx {
        let seq = match &msg {
            ToDecode::Message { seq, .. } => *seq,
            ToDecode::Decoded(frame) => frame.seq,
        };
        let item = decode_frame(msg, limits).map(|frame| {
            let inputs = sources
                .iter()
                .map(|s| {
                    let mut buf = vec![0f32; 3 * s.input.width as usize * s.input.height as usize];
                    preprocess(&frame.rgb, frame.width, frame.height, &s.input, &mut buf);
                    buf
                })
                .collect();
            Prepared { frame, inputs }
        });
        if tx
            .send(item.map_err(|error| Failed { seq, error }))
            .is_err()
        {
            return;
        }
    }
}

pub(crate) fn infer_stage(
    rx: Receiver<Result<Prepared, Failed>>,
    tx: SyncSender<Result<Inferred, Failed>>,
    mut models: Vec<SourceModel>,
    batch: usize,
    needs: Needs,
) -> Result<(Duration, u64), PseudolabelError> {
    let mut pending: Vec<Prepared> = Vec::with_capacity(batch);
    let mut inference = Duration::ZERO;
    let mut inferred = 0u64;
    let flush = |models: &mut Vec<SourceModel>,
                 pending: &mut Vec<Prepared>,
                 inference: &mut Duration,
                 inferred: &mut u64| {
        run_batch(models, pending, &tx, needs, (inference, inferred))
    };
    let mut ended = false;
    while !ended {
        // Block for one frame, then take what is ready up to the batch size.
        match rx.recv() {
            Ok(Ok(p)) => pending.push(p),
            Ok(Err(e)) => {
                if tx.send(Err(e)).is_err() {
                    return Ok((inference, inferred));
                }
            }
            Err(_) => ended = true,
        }
        while pending.len() < batch && !ended {
            match rx.try_recv() {
                Ok(Ok(p)) => pending.push(p),
                // A failed frame keeps its place in order: flush the batch first.
                Ok(Err(e)) => {
                    flush(&mut models, &mut pending, &mut inference, &mut inferred)?;
                    if tx.send(Err(e)).is_err() {
                        return Ok((inference, inferred));
                    }
                }
                Err(std::sync::mpsc::TryRecvError::Empty) => break,
                Err(std::sync::mpsc::TryRecvError::Disconnected) => ended = true,
            }
        }
        flush(&mut models, &mut pending, &mut inference, &mut inferred)?;
    }
    Ok((inference, inferred))
}

fn run_batch(
    models: &mut [SourceModel],
    pending: &mut Vec<Prepared>,
    tx: &SyncSender<Result<Inferred, Failed>>,
    needs: Needs,
    (inference, inferred): (&mut Duration, &mut u64),
) -> Result<(), PseudolabelError> {
    if pending.is_empty() {
        return Ok(());
    }
    let n = pending.len();
    let mut per_frame: Vec<Vec<SourceOutput>> =
        (0..n).map(|_| Vec::with_capacity(models.len())).collect();
    for (m, model) in models.iter_mut().enumerate() {
        // One frame: its tensor is the batch (borrowed); more: concatenated.
        // Every pending frame holds one input per model (`inputs[m]`, made by the decoder).
        let mut inputs = pending.iter().filter_map(|p| p.inputs.get(m));
        let input: std::borrow::Cow<'_, [f32]> = if n == 1 {
            std::borrow::Cow::Borrowed(inputs.next().map_or(&[][..], Vec::as_slice))
        } else {
            std::borrow::Cow::Owned(inputs.flat_map(|x| x.iter().copied()).collect())
        };
        let (outputs, took) =
            model.run_map(&input, n, |logits, shape| reduce(logits, shape, needs))?;
        *inference += took;
        for ((frame, out), p) in per_frame.iter_mut().zip(outputs).zip(pending.iter()) {
            let out = out.map_err(|bad| match bad {
                BadOutput::NonFinite => PseudolabelError::NonFinite {
                    source_name: model.source.name.clone(),
                    topic: p.frame.topic.clone(),
                    log_time_ns: p.frame.log_time,
                },
                BadOutput::Empty => PseudolabelError::Infer(InferError::Run {
                    source_name: model.source.name.clone(),
                    reason: ghlog_infer::runtime::Cause::EmptyOutput,
                }),
            })?;
            frame.push(out);
        }
    }
    *inferred += n as u64;
    for (p, outputs) in pending.drain(..).zip(per_frame) {
        if tx
            .send(Ok(Inferred {
                frame: p.frame,
                outputs,
            }))
            .is_err()
        {
            return Ok(());
        }
    }
    Ok(())
}
