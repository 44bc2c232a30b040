//! `ghlog export-labels` and `ghlog import-labels`.

use ghlog_review::error::ReviewError;
use ghlog_review::exchange::{
    export_labels, import_labels, ExportSettings, Format, ImportSettings,
};

use crate::cli::{AnnotationFormat, ExportLabelsArgs, ImportLabelsArgs};
use crate::{Hinted, Outcome};

fn format(f: AnnotationFormat) -> Format {
    match f {
        AnnotationFormat::Cvat => Format::Cvat,
        AnnotationFormat::LabelStudio => Format::LabelStudio,
    }
}

fn hint(e: ReviewError) -> Hinted {
    match e {
        ReviewError::NotEmpty(_) => Hinted::with_hint(
            e,
            "pass `--overwrite` to write into it anyway, or choose another `-o`",
        ),
        other => other.into(),
    }
}

pub fn export(
    args: ExportLabelsArgs,
    limits: ghlog_mcap::limits::Limits,
) -> Result<Outcome, Hinted> {
    let settings = ExportSettings {
        input: args.dir.clone(),
        output: args.out.clone(),
        format: format(args.format),
        classes: args.classes.clone(),
        image_url: args.image_url.clone(),
        overwrite: args.overwrite,
        limits,
    };
    let progress = std::sync::Arc::new(ghlog_mcap::progress::Progress::default());
    let meter = crate::progress::Meter::start("export-labels", progress.clone());
    let result = export_labels(&settings, &progress);
    meter.finish();
    let report = result.map_err(hint)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    }
    errln!(
        "wrote {} frames with their pseudo-labels ({}) to `{}`",
        report.frames,
        report.classes.join(", "),
        report.output.display()
    );
    match settings.format {
        Format::Cvat => errln!(
            "  CVAT: zip the directory's contents and upload it to a task as \"Segmentation mask 1.1\""
        ),
        Format::LabelStudio => errln!(
            "  Label Studio: a project with `config.xml` as its labelling config, then import `tasks.json` (images served from `{}` by local file serving)",
            // A relative `-o` (`-o out`) has the empty path as its parent: the folder it names.
            std::path::absolute(&report.output)
                .unwrap_or_else(|_| report.output.clone())
                .parent()
                .map(|p| p.display().to_string())
                .unwrap_or_default()
        ),
    }
    Ok(Outcome::Ok)
}

pub fn import(args: ImportLabelsArgs) -> Result<Outcome, Hinted> {
    let settings = ImportSettings {
        input: args.input.clone(),
        format: format(args.format),
        output: args.out.clone(),
        classes: args.classes.clone(),
        predictions: args.predictions,
        overwrite: args.overwrite,
    };
    let progress = std::sync::Arc::new(ghlog_mcap::progress::Progress::default());
    let meter = crate::progress::Meter::start("import-labels", progress.clone());
    let result = import_labels(&settings, &progress);
    meter.finish();
    let report = result.map_err(hint)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    }
    errln!(
        "wrote {} labels to `{}`",
        report.frames,
        report.output.display()
    );
    if !report.recordings.is_empty() {
        errln!(
            "  frames of {} recordings, each in a folder of its own ({}): `ghlog train --labels {}` matches each to its recording; `ghlog score --gt` takes one of them",
            report.recordings.len(),
            report.recordings.join(", "),
            report.output.display()
        );
    }
    if !report.skipped.is_empty() {
        errln!(
            "warning: {} frames have no mask to import (not annotated): {}",
            report.skipped.len(),
            report.skipped.join(", ")
        );
        return Ok(Outcome::Warnings);
    }
    Ok(Outcome::Ok)
}
