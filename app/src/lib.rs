//! The `versatile` command-line application: the thesis's §5 reproduction (`reproduce`), its
//! figures, claims and report, the comparison of two result sets, and the figures of a single
//! run. Everything here builds on the public API of the core crate [`versatile`]; the core
//! depends on none of it (no command-line parser, progress bar, allocator or plotting there).

#![deny(unsafe_code)]

pub mod adapt_cmd;
pub mod arm_figure;
pub mod claim_specs;
pub mod claims;
pub mod compare;
pub mod damage_cmd;
pub mod eval_cmd;
pub mod figures;
pub mod gaussian_init;
pub mod grid;
pub mod merge;
pub mod plot;
pub mod plus_grid;
pub mod policy_source;
pub mod progress;
pub mod report;
pub mod report_plus;
pub mod report_width;
pub mod reproduce;
pub mod results;
pub mod stats;
pub mod study;
pub mod study_cmd;
mod verdict;
pub mod width_grid;

pub use arm_figure::write_arm_figure;
