//! A study's spec: a list of cells, each a pseudo-label setting (sources, fusion, thresholds:
//! `ghlog pseudolabel` options) and a training setting (`ghlog train` options); the named
//! studies are spec files shipped in `studies/`. Expanding a spec against a models config's
//! sources gives the cells that run.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::ExperimentError;

/// Command options as a spec writes them: `{"update": "initial", "no-denoising": true}` is
/// `--update initial --no-denoising`.
pub type Options = BTreeMap<String, serde_json::Value>;

/// The names of the studies shipped with ghlog, in the order of the paper's tables.
pub const STUDIES: [&str; 5] = ["sources", "fusion", "update", "ablation", "alpha"];

/// The spec file of a named study.
pub fn builtin(study: &str) -> Option<&'static str> {
    Some(match study {
        "sources" => include_str!("../studies/sources.json"),
        "fusion" => include_str!("../studies/fusion.json"),
        "update" => include_str!("../studies/update.json"),
        "ablation" => include_str!("../studies/ablation.json"),
        "alpha" => include_str!("../studies/alpha.json"),
        _ => return None,
    })
}

/// A study (`schemas/experiment-spec.schema.json`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    /// The JSON Schema (ignored).
    #[serde(rename = "$schema", default, skip_serializing)]
    pub schema: Option<String>,
    /// The study's name (names the table).
    pub study: String,
    /// What it asks.
    #[serde(default)]
    pub title: String,
    /// The table of the paper it reruns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper: Option<String>,
    /// Yes/no columns of the table (the ablation's parts); each cell gives its `marks`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub columns: Vec<String>,
    /// `ghlog pseudolabel` options of every cell (a cell's own win).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub pseudolabel: Options,
    /// `ghlog train` options of every cell (a cell's own win).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub train: Options,
    /// The cells, in the table's order.
    pub cells: Vec<CellSpec>,
}

/// Which source models a cell fuses.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(untagged)]
pub enum Sources {
    /// `"all"`, `"each"` (a cell per source) or `"combinations"` (a cell per subset of two or
    /// more, by size, then in the config's order).
    Keyword(Keyword),
    /// These sources, by their names in the models config.
    Named(Vec<String>),
    /// All of them (the default).
    #[default]
    #[serde(skip)]
    Default,
}

/// [`Sources`] keywords.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Keyword {
    /// Every source together.
    All,
    /// One cell per source.
    Each,
    /// One cell per subset of two or more sources.
    Combinations,
}

/// One row of the study (or, with `each` / `combinations`, several).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CellSpec {
    /// The row's label (default: the sources joined by `+`); with `each` or
    /// `combinations` the sources are appended.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The sources.
    #[serde(default, skip_serializing_if = "is_default")]
    pub sources: Sources,
    /// Score the source's own predictions on the test logs, without training ("no adapt");
    /// one source per cell.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub no_adapt: bool,
    /// `ghlog pseudolabel` options (`fusion`, `min-confidence`, ...).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub pseudolabel: Options,
    /// `ghlog train` options (`update`, `alpha`, `no-denoising`, ...).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub train: Options,
    /// The row's yes/no entries, one per spec column.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub marks: Vec<bool>,
}

fn is_default(s: &Sources) -> bool {
    *s == Sources::Default
}

/// The name of the reference row `--train-gt` adds.
pub const SUPERVISED_ROW: &str = "hand labels (supervised)";

/// What a cell does.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CellKind {
    /// A source model's own predictions, scored.
    NoAdapt,
    /// Pseudo-label, train, segment, score.
    Trained,
    /// The reference row: trained on the training logs' hand labels (`--train-gt`) in place
    /// of pseudo-labels, segment, score.
    Supervised,
}

/// A cell to run, expanded and merged.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Cell {
    /// The row's label.
    pub name: String,
    /// What it does.
    pub kind: CellKind,
    /// Its sources, in the models config's order.
    pub sources: Vec<String>,
    /// Its `ghlog pseudolabel` options (the spec's, then the cell's).
    pub pseudolabel: Options,
    /// Its `ghlog train` options (quick's, the spec's, the command line's, then the cell's).
    pub train: Options,
    /// Its yes/no entries.
    pub marks: Vec<bool>,
}

/// Options the experiment sets itself, per command.
const OWN_PSEUDOLABEL: &[&str] = &[
    "models",
    "out",
    "o",
    "export",
    "keep-sources",
    "overwrite",
    "resume",
    "manifest",
    "shard-index",
    "shard-count",
    "topic",
    "start",
    "end",
    "every",
    "hz",
    "json",
];
const OWN_TRAIN: &[&str] = &[
    "out",
    "o",
    "val",
    "val-frames",
    "labels",
    "resume",
    "json",
    "start",
    "end",
    "every",
    "hz",
];

/// The options of `ghlog COMMAND` that a study sets itself (a cell may not).
pub fn own_options(command: &str) -> &'static [&'static str] {
    match command {
        "pseudolabel" => OWN_PSEUDOLABEL,
        "train" => OWN_TRAIN,
        _ => &[],
    }
}

/// Parses a spec file's text.
pub fn parse(text: &str, origin: &str) -> Result<Spec, ExperimentError> {
    serde_json::from_str(text).map_err(|source| ExperimentError::SpecJson {
        origin: origin.to_string(),
        source,
    })
}

/// `a`, then `b` over it.
pub fn merged(a: &Options, b: &Options) -> Options {
    let mut out = a.clone();
    out.extend(b.iter().map(|(k, v)| (k.clone(), v.clone())));
    out
}

/// The spec's cells against the models config's source names (in its order); `train_base` is
/// what every cell's training starts from (quick's settings, then the command line's
/// `--train-opt`s, which the spec's and the cell's options override).
pub fn expand(
    spec: &Spec,
    origin: &str,
    sources: &[String],
    train_base: &Options,
) -> Result<Vec<Cell>, ExperimentError> {
    let bad = |reason: String| ExperimentError::Spec {
        origin: origin.to_string(),
        reason,
    };
    for (what, opts, own) in [
        ("pseudolabel", &spec.pseudolabel, OWN_PSEUDOLABEL),
        ("train", &spec.train, OWN_TRAIN),
    ] {
        check_options(what, opts, own).map_err(&bad)?;
    }
    let mut cells = Vec::new();
    for (i, c) in spec.cells.iter().enumerate() {
        let at = |reason: String| bad(format!("cell {}: {reason}", i + 1));
        check_options("pseudolabel", &c.pseudolabel, OWN_PSEUDOLABEL).map_err(at)?;
        check_options("train", &c.train, OWN_TRAIN).map_err(at)?;
        if c.marks.len() != spec.columns.len() {
            return Err(at(format!(
                "{} marks for {} columns",
                c.marks.len(),
                spec.columns.len()
            )));
        }
        let sets: Vec<Vec<String>> = match &c.sources {
            Sources::Default | Sources::Keyword(Keyword::All) => vec![sources.to_vec()],
            Sources::Keyword(Keyword::Each) => sources.iter().map(|s| vec![s.clone()]).collect(),
            Sources::Keyword(Keyword::Combinations) => combinations(sources),
            Sources::Named(names) => {
                if names.is_empty() {
                    return Err(at("an empty source list".into()));
                }
                for n in names {
                    if !sources.contains(n) {
                        return Err(at(format!(
                            "source `{n}` is not in the models config (it has {})",
                            sources
                                .iter()
                                .map(|s| format!("`{s}`"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        )));
                    }
                }
                // In the config's order, so `[b, a]` and `[a, b]` are one setting.
                vec![sources
                    .iter()
                    .filter(|s| names.contains(s))
                    .cloned()
                    .collect()]
            }
        };
        let expanded = !matches!(
            c.sources,
            Sources::Default | Sources::Keyword(Keyword::All) | Sources::Named(_)
        );
        for set in sets {
            if c.no_adapt && set.len() != 1 {
                return Err(at(format!(
                    "`no_adapt` scores one source's predictions, this cell has {}",
                    set.len()
                )));
            }
            let joined = set.join("+");
            let mut name = match (&c.name, expanded) {
                (Some(n), false) => n.clone(),
                (Some(n), true) => format!("{n} {joined}"),
                (None, _) => joined.clone(),
            };
            if c.no_adapt && c.name.is_none() {
                name.push_str(" (no adapt)");
            }
            cells.push(Cell {
                name,
                kind: if c.no_adapt {
                    CellKind::NoAdapt
                } else {
                    CellKind::Trained
                },
                sources: set,
                pseudolabel: if c.no_adapt {
                    Options::new()
                } else {
                    merged(&spec.pseudolabel, &c.pseudolabel)
                },
                train: if c.no_adapt {
                    Options::new()
                } else {
                    merged(&merged(train_base, &spec.train), &c.train)
                },
                marks: c.marks.clone(),
            });
        }
    }
    if cells.is_empty() {
        return Err(bad("no cells".into()));
    }
    let mut seen = std::collections::HashSet::new();
    for c in &cells {
        if !seen.insert(c.name.as_str()) {
            return Err(bad(format!(
                "two cells named `{}`: give each a `name`",
                c.name
            )));
        }
    }
    Ok(cells)
}

/// Why a study refuses a training option it does not set itself.
const KEEP_REFUSED: &str = "a study validates on its test logs, so a round chosen by that \
     score would not be held out: every cell keeps the last round";

fn check_options(what: &str, opts: &Options, own: &[&str]) -> Result<(), String> {
    for (k, v) in opts {
        let key = k.trim_start_matches('-');
        if own.contains(&key) {
            return Err(format!(
                "`{what}` option `{k}` is set by `ghlog experiment` itself"
            ));
        }
        if what == "train" && key == "keep" {
            return Err(format!("`train` option `{k}`: {KEEP_REFUSED}"));
        }
        let ok = match v {
            serde_json::Value::Bool(_)
            | serde_json::Value::Number(_)
            | serde_json::Value::String(_)
            | serde_json::Value::Null => true,
            serde_json::Value::Array(a) => a.iter().all(|x| {
                matches!(
                    x,
                    serde_json::Value::Number(_) | serde_json::Value::String(_)
                )
            }),
            serde_json::Value::Object(_) => false,
        };
        if !ok {
            return Err(format!(
                "`{what}` option `{k}`: a value is a flag (true/false), a number, a string or a list of them"
            ));
        }
    }
    Ok(())
}

/// Every subset of two or more, by size, then lexicographically by position.
#[allow(
    clippy::indexing_slicing,
    reason = "`pick` holds `size <= n` increasing positions below `n`; `i < size` and `j - 1 >= i`"
)]
fn combinations(sources: &[String]) -> Vec<Vec<String>> {
    let n = sources.len();
    let mut out = Vec::new();
    for size in 2..=n {
        let mut pick: Vec<usize> = (0..size).collect();
        loop {
            out.push(pick.iter().map(|&i| sources[i].clone()).collect());
            // Next combination in lexicographic order.
            let Some(i) = (0..size).rev().find(|&i| pick[i] < n - size + i) else {
                break;
            };
            pick[i] += 1;
            for j in i + 1..size {
                pick[j] = pick[j - 1] + 1;
            }
        }
    }
    out
}

/// Command-line arguments of options: `true` is the flag, `false` and `null` nothing, a list
/// one `--key value` per item.
pub fn argv(opts: &Options) -> Vec<String> {
    let mut out = Vec::new();
    for (k, v) in opts {
        let flag = format!("--{}", k.trim_start_matches('-'));
        let mut value = |x: &serde_json::Value| {
            out.push(flag.clone());
            out.push(match x {
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            });
        };
        match v {
            serde_json::Value::Bool(true) => out.push(flag.clone()),
            serde_json::Value::Bool(false) | serde_json::Value::Null => {}
            serde_json::Value::Array(items) => items.iter().for_each(&mut value),
            other => value(other),
        }
    }
    out
}

/// `KEY=VALUE` (or `KEY` for a flag) of `--train-opt`, as an option.
pub fn parse_opt(s: &str) -> Result<(String, serde_json::Value), String> {
    let (k, v) = match s.split_once('=') {
        Some((k, v)) => (k, serde_json::Value::String(v.to_string())),
        None => (s, serde_json::Value::Bool(true)),
    };
    let k = k.trim_start_matches('-');
    if k.is_empty() {
        return Err(format!("`{s}` names no option"));
    }
    if OWN_TRAIN.contains(&k) {
        return Err(format!("`{k}` is set by `ghlog experiment` itself"));
    }
    if k == "keep" {
        return Err(KEEP_REFUSED.to_string());
    }
    Ok((k.to_string(), v))
}

/// The training options `--quick` starts every cell from: the network at half width, a small
/// input and a short schedule (one label update after the first round). Starting from
/// pretrained weights (`pretrained`), the network keeps `ghlog train`'s scale (2.0, the
/// published ESPNetv2 weights'), since the weights fix it.
pub fn quick_train(pretrained: bool) -> Options {
    let mut o = Options::new();
    if !pretrained {
        o.insert("scale".into(), serde_json::json!(0.5));
    }
    o.insert("input".into(), serde_json::json!("256x128"));
    o.insert("rounds".into(), serde_json::json!(3));
    o.insert("epochs".into(), serde_json::json!(2));
    o.insert("update-after".into(), serde_json::json!(1));
    o.insert("batch".into(), serde_json::json!(4));
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn every_builtin_study_parses_and_expands_against_three_sources() {
        let src = names(&["cv", "cs", "fr"]);
        let mut counts = Vec::new();
        for s in STUDIES {
            let spec = parse(builtin(s).expect("shipped"), s).expect("parses");
            assert_eq!(spec.study, s);
            counts.push(
                expand(&spec, s, &src, &Options::new())
                    .expect("expands")
                    .len(),
            );
        }
        // sources: 3 no-adapt + 3 alone + 4 combinations; fusion 2; update 3; ablation 5; alpha 4.
        assert_eq!(counts, vec![10, 2, 3, 5, 4]);
    }

    #[test]
    fn the_sources_study_has_the_papers_rows() {
        let spec = parse(builtin("sources").unwrap_or_default(), "sources").expect("parses");
        let cells = expand(&spec, "s", &names(&["cv", "cs", "fr"]), &Options::new()).expect("ok");
        let rows: Vec<&str> = cells.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(
            rows,
            [
                "cv (no adapt)",
                "cs (no adapt)",
                "fr (no adapt)",
                "cv",
                "cs",
                "fr",
                "cv+cs",
                "cv+fr",
                "cs+fr",
                "cv+cs+fr"
            ]
        );
        assert_eq!(cells[0].kind, CellKind::NoAdapt);
        assert_eq!(cells[9].kind, CellKind::Trained);
    }

    #[test]
    fn options_merge_cell_over_spec_over_base_and_render_as_arguments() {
        let spec = parse(
            r#"{"study": "x", "train": {"rounds": 4, "alpha": 0.8},
                "cells": [{"train": {"alpha": 0.7, "no-denoising": true, "no-flip": false}}]}"#,
            "x",
        )
        .expect("parses");
        let base = quick_train(false);
        let cells = expand(&spec, "x", &names(&["a"]), &base).expect("expands");
        let args = argv(&cells[0].train);
        let pair = |k: &str| {
            let i = args.iter().position(|a| a == k).expect(k);
            args[i + 1].clone()
        };
        assert_eq!(pair("--alpha"), "0.7");
        assert_eq!(pair("--rounds"), "4");
        assert_eq!(pair("--scale"), "0.5");
        assert!(args.contains(&"--no-denoising".to_string()));
        assert!(!args.contains(&"--no-flip".to_string()));
    }

    #[test]
    fn bad_specs_are_refused_with_the_cell() {
        let src = names(&["a", "b"]);
        for (text, needle) in [
            (r#"{"study":"x","cells":[{"sources":["z"]}]}"#, "`z`"),
            (r#"{"study":"x","cells":[{"no_adapt":true}]}"#, "one source"),
            (r#"{"study":"x","cells":[{"train":{"out":"d"}}]}"#, "itself"),
            (r#"{"study":"x","columns":["c"],"cells":[{}]}"#, "marks"),
            (r#"{"study":"x","cells":[{},{}]}"#, "two cells"),
            (r#"{"study":"x","cells":[{"colour":1}]}"#, "colour"),
            (
                r#"{"study":"x","cells":[{"train":{"keep":"best"}}]}"#,
                "held out",
            ),
        ] {
            let e = parse(text, "x")
                .and_then(|s| expand(&s, "x", &src, &Options::new()))
                .expect_err(text);
            // The message with its causes, as the binary prints them.
            let mut err = e.to_string();
            let mut cause = std::error::Error::source(&e);
            while let Some(c) = cause {
                err = format!("{err}: {c}");
                cause = c.source();
            }
            assert!(err.contains(needle), "{text}: {err}");
        }
    }

    #[test]
    fn combinations_go_by_size_then_position() {
        let c = combinations(&names(&["a", "b", "c", "d"]));
        let joined: Vec<String> = c.iter().map(|s| s.join("")).collect();
        assert_eq!(
            joined,
            ["ab", "ac", "ad", "bc", "bd", "cd", "abc", "abd", "acd", "bcd", "abcd"]
        );
    }
}
