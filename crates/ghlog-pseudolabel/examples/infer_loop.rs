//! The pure inference throughput of a models config, for the pseudolabel benchmark: every
//! source's session runs in a loop on tensors prepared once (no decoding, no I/O, no
//! post-processing), with the same runtime set-up as `ghlog pseudolabel` (one global thread
//! pool). Prints one JSON line.
//!
//! `cargo run --release -p ghlog-pseudolabel --example infer_loop -- MODELS.json [FRAMES] [BATCH] [THREADS] [cpu|cuda]`
//! (`cuda`: the sessions on ONNX Runtime's CUDA provider; build with `--features ghlog-infer/cuda`).

use std::path::PathBuf;
use std::time::Instant;

use ghlog_infer::config::ModelsConfig;
use ghlog_infer::process::preprocess;
use ghlog_infer::runtime::{init_runtime, Device, SourceModel};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(models) = args.first().map(PathBuf::from) else {
        return Err("usage: infer_loop MODELS.json [FRAMES] [BATCH] [THREADS] [cpu|cuda]".into());
    };
    let frames: usize = args.get(1).map_or(Ok(100), |s| s.parse())?;
    let batch: usize = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let threads: usize = args.get(3).map_or(Ok(0), |s| s.parse())?;
    let device = match args.get(4).map(String::as_str) {
        None | Some("cpu") => Device::Cpu,
        Some("cuda") => Device::Cuda,
        Some(other) => return Err(format!("device `{other}`: cpu or cuda").into()),
    };
    let config = ModelsConfig::read(&models)?;
    let sources = config.validate(models.parent().unwrap_or(std::path::Path::new(".")))?;
    init_runtime(None, threads)?;
    let mut loaded = Vec::new();
    for s in sources {
        loaded.push(SourceModel::load_on(s, device)?);
    }
    // A 640x480 frame of deterministic noise, preprocessed once per source.
    let (fw, fh) = (640u32, 480u32);
    let mut state = 12345u32;
    let frame: Vec<u8> = (0..fw * fh * 3)
        .map(|_| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        })
        .collect();
    let prepared: Vec<Vec<f32>> = loaded
        .iter()
        .map(|m| {
            let spec = &m.source.input;
            let mut one = vec![0.0; 3 * spec.width as usize * spec.height as usize];
            preprocess(&frame, fw, fh, spec, &mut one);
            one.repeat(batch)
        })
        .collect();
    // One warm-up batch (allocations, kernel selection), not timed.
    for (m, input) in loaded.iter_mut().zip(&prepared) {
        m.run_map(input, batch, |logits, _| logits.len())?;
    }
    let mut per_model = vec![0.0f64; loaded.len()];
    let started = Instant::now();
    let mut done = 0;
    while done < frames {
        for (i, (m, input)) in loaded.iter_mut().zip(&prepared).enumerate() {
            // The session alone: the input is borrowed and the output looked at where ONNX
            // Runtime left it, neither copied.
            let t = Instant::now();
            m.run_map(input, batch, |logits, _| logits.len())?;
            per_model[i] += t.elapsed().as_secs_f64();
        }
        done += batch;
    }
    let secs = started.elapsed().as_secs_f64();
    let names: Vec<&str> = loaded.iter().map(|m| m.source.name.as_str()).collect();
    let ms: Vec<f64> = per_model.iter().map(|t| t * 1e3 / done as f64).collect();
    println!(
        "{}",
        serde_json::json!({ "frames": done, "batch": batch, "seconds": secs, "fps": done as f64 / secs,
                            "models": names, "ms_per_frame": ms })
    );
    Ok(())
}
