//! `ghlog model import`: a PyTorch checkpoint (safetensors) to ONNX, through the training
//! crate's networks.

use anyhow::anyhow;

use crate::cli::{ArchArg, ImportArgs};
use crate::{Hinted, Outcome};

/// Runs `ghlog model import`.
pub fn import(args: ImportArgs) -> Result<Outcome, Hinted> {
    let (width, height) = (args.input.width as usize, args.input.height as usize);
    if args.arch == ArchArg::Espnet && args.aux {
        return Err(Hinted::usage(anyhow!(
            "`--aux` is an ESPNetv2 (MS2PL) option; ESPNet has no auxiliary decoder"
        )));
    }
    let arch = match args.arch {
        ArchArg::Espnetv2 => ghlog_nets::Arch::EspNetV2 {
            scale: args.scale,
            aux: args.aux,
        },
        ArchArg::Espnet => ghlog_nets::Arch::EspNet {
            p: args.p,
            q: args.q,
        },
    };
    if args.output.exists() && !args.overwrite {
        return Err(Hinted::with_hint(
            anyhow!("output `{}` exists", args.output.display()),
            "pass `--overwrite` to replace it, or choose another `-o`",
        ));
    }
    let started = std::time::Instant::now();
    let imported = ghlog_nets::import(
        &args.weights,
        arch,
        args.classes,
        width,
        height,
        &args.output,
    )
    .map_err(|e| match e.hint() {
        Some(h) => Hinted::with_hint(anyhow!("{e}"), h),
        None => Hinted::from(anyhow!("{e}")),
    })?;
    if args.json {
        let report = serde_json::json!({
            "output": args.output,
            "bytes": imported.bytes,
            "width": width,
            "height": height,
            "classes": args.classes,
            "outputs": if args.aux { vec!["logits", "aux"] } else { vec!["logits"] },
            "multiply_adds": imported.multiply_adds,
            "seconds": started.elapsed().as_secs_f64(),
        });
        outln!("{}", serde_json::to_string_pretty(&report)?);
    }
    errln!(
        "wrote {} ({:.1} MB, {width}x{height}, {} classes{}, {:.3} G multiply-adds per frame) \
         in {:.2} s",
        args.output.display(),
        imported.bytes as f64 / 1e6,
        args.classes,
        if args.aux {
            ", outputs logits + aux"
        } else {
            ""
        },
        imported.multiply_adds as f64 / 1e9,
        started.elapsed().as_secs_f64()
    );
    Ok(Outcome::Ok)
}
