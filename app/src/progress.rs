//! A progress bar on stderr for a run (indicatif), as an [`Observer`]: the run loop itself
//! draws nothing. It uses only the public observer API, so a program can keep it, replace it,
//! or compose it with its own observers ([`versatile::experiment::Observers`]).

use std::collections::HashMap;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

use versatile::experiment::{MetricsRow, Observer, TrialResult};

/// A bar over every iteration of a run, trials loaded on resume included. Sized when the run
/// starts ([`Observer::run_started`]), cleared when it ends; the loop's messages (warnings) are
/// printed above it.
#[derive(Debug)]
pub struct ProgressBarObserver {
    bar: ProgressBar,
    /// Iterations seen per trial, so that a trial loaded on resume counts all of its own.
    seen: Mutex<HashMap<usize, usize>>,
}

impl Default for ProgressBarObserver {
    fn default() -> Self {
        Self::new()
    }
}

impl ProgressBarObserver {
    /// A bar on stderr, shown from the start of the run.
    #[must_use]
    pub fn new() -> Self {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template(
                "{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} iterations, ETA {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        Self {
            bar,
            seen: Mutex::new(HashMap::new()),
        }
    }

    /// Prints `line` to stdout above the bar (for an observer of its own that reports each
    /// iteration, composed with this one).
    pub fn println(&self, line: &str) {
        self.bar.suspend(|| println!("{line}"));
    }

    /// Iterations counted so far.
    #[must_use]
    pub fn position(&self) -> u64 {
        self.bar.position()
    }

    /// The run's size as the bar knows it.
    #[must_use]
    pub fn length(&self) -> Option<u64> {
        self.bar.length()
    }
}

impl Observer for ProgressBarObserver {
    fn run_started(&self, total_iterations: usize, label: &str) {
        self.bar.set_length(total_iterations as u64);
        self.bar.set_message(label.to_string());
        self.bar.reset();
    }

    fn iteration(&self, row: &MetricsRow) {
        if let Ok(mut seen) = self.seen.lock() {
            *seen.entry(row.trial).or_default() += 1;
        }
        self.bar.inc(1);
    }

    fn trial_done(&self, trial: &TrialResult) {
        // A trial loaded on resume ran no iterations here: count all of them now.
        let seen = self
            .seen
            .lock()
            .ok()
            .and_then(|mut s| s.remove(&trial.trial))
            .unwrap_or(0);
        self.bar.inc(trial.rows.len().saturating_sub(seen) as u64);
    }

    fn run_finished(&self) {
        self.bar.finish_and_clear();
    }

    fn message(&self, line: &str) {
        self.bar.suspend(|| eprintln!("{line}"));
    }
}
