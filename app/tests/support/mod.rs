//! What the command-line tests share: running the `versatile` binary from the repository root
//! (where the shipped arms and task files are) and reading what it printed.

// Each test file is its own crate and uses only part of this.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// Runs `versatile ARGS` from the repository root and waits for it.
pub fn versatile(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_versatile"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("run versatile")
}

/// What the run printed to stdout.
pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// What the run printed to stderr.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs `args` (a grid that has run) again with `--resume`, which must succeed (every trial
/// loads), then also with `changed`, which must be refused before anything runs (a
/// configuration's directory never mixes settings); `what` names the changed setting.
pub fn assert_resumes_but_refuses(args: &[&str], changed: &[&str], what: &str) {
    let mut resumed = args.to_vec();
    resumed.push("--resume");
    let again = versatile(&resumed);
    assert!(again.status.success(), "{}", stderr(&again));
    let mut other = resumed.clone();
    other.extend(changed);
    let refused = versatile(&other);
    assert!(!refused.status.success(), "resumed with {what}");
}

/// `OUT/REPRODUCTION.md`, which must have the section `heading`.
pub fn report_with_section(out: &Path, heading: &str) -> String {
    let report = std::fs::read_to_string(out.join("REPRODUCTION.md")).unwrap();
    assert!(report.contains(heading), "{report}");
    report
}
