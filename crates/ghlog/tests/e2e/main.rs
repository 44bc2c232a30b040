//! `ghlog`'s end-to-end tests, one module per behaviour, built and linked as one test binary
//! (each module runs the `ghlog` executable on generated logs; `common` holds the helpers they
//! share).

// Test helpers outside #[test] fns: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

mod adversarial;
mod annotation_tools;
mod cameras;
mod cli;
mod common;
mod doubt_maps;
mod experiment;
mod faults;
mod first_hour;
mod fleet;
mod interop;
mod licences;
mod mcap_conformance;
mod other_storages;
mod pseudolabel;
mod pytorch_weights;
mod reading_layouts;
mod real_models;
mod recorded_bags;
mod regression;
mod score;
mod select;
mod shared_data;
mod train;
mod viewer;
mod weighted_fusion;
