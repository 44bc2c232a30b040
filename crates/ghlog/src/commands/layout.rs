//! `ghlog layout`.

use crate::cli::LayoutArgs;
use crate::{Hinted, Outcome};

pub fn run(args: LayoutArgs) -> Result<Outcome, Hinted> {
    ghlog_output::check_dest(&args.out, std::slice::from_ref(&args.log), args.overwrite)?;
    let layout = ghlog_extract::layout::layout(&args.log, args.classes)?;
    let panels = layout
        .get("configById")
        .and_then(serde_json::Value::as_object)
        .map_or(0, |m| m.len());
    let text = serde_json::to_string_pretty(&layout)? + "\n";
    ghlog_output::write_file(&args.out, text.as_bytes(), args.overwrite)?;
    errln!(
        "wrote `{}`: {panels} image panels for the topics of `{}` (import it in Foxglove: Layouts, Import from file)",
        args.out.display(),
        args.log.display()
    );
    Ok(Outcome::Ok)
}
