//! `ghlog experiment`: the paper's studies as one command each, on a user's own logs.
//!
//! A study is a spec ([`spec`]): cells, each a pseudo-label setting (which sources, which
//! fusion, thresholds) and a training setting (any `ghlog train` option). The named studies
//! (`sources`, `fusion`, `update`, `ablation`, `alpha`: the paper's Tables 2, 5, 6, 7 and 8)
//! are spec files shipped in `studies/`. [`run::run`] runs a study through ghlog's own
//! commands: one inference pass of every source over every log, the cells' pseudo-labels fused
//! again from its kept predictions ([`labels`]), then per cell training, segmenting the held-out
//! test logs and scoring them against their hand labels; [`table`] lays the results out like
//! the paper's table; [`results`] is `results.json` and the merge of shards.

pub mod error;
pub mod labels;
pub mod results;
pub mod run;
pub mod spec;
pub mod table;

pub use error::ExperimentError;
