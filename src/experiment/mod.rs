//! Experiments: running learners on tasks and reporting the thesis's figures.

pub mod plot;
