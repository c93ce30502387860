//! Fault injection on the `versatile` binary: runs are killed (SIGKILL) at random points and
//! resumed with `--resume` until they finish, or run into a full disk and are resumed once space
//! is freed; the final files must be byte-identical to an uninterrupted run's, and after every
//! fault each file present must be whole (identical to the uninterrupted run's).
//!
//! The default suite runs one small case (three kills of a `gaussian` run). The full version —
//! 8 kills each of `gaussian`, `reach --backend analytic` and `reproduce gaussian`, and the
//! full-disk cases, which mount small tmpfs file systems (root only; skipped with a message
//! otherwise) — is ignored by default:
//!
//! ```text
//! cargo test --release --test fault_injection -- --ignored --nocapture
//! ```
//!
//! Files that legitimately differ between an interrupted and an uninterrupted run are
//! normalised by [`comparable`], nothing else.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A run of the binary, without `--out`, `--resume` and `--quiet`.
struct Scenario {
    name: &'static str,
    args: &'static [&'static str],
}

const GAUSSIAN: Scenario = Scenario {
    name: "gaussian",
    args: &[
        "gaussian",
        "--trials",
        "8",
        "--iterations",
        "30",
        "--samples",
        "200",
    ],
};

const REACH: Scenario = Scenario {
    name: "reach-analytic",
    args: &[
        "reach",
        "--backend",
        "analytic",
        "--options",
        "3",
        "--trials",
        "8",
        "--iterations",
        "25",
        "--samples",
        "100",
    ],
};

const REPRODUCE: Scenario = Scenario {
    name: "reproduce-gaussian",
    args: &[
        "reproduce",
        "gaussian",
        "--trials",
        "4",
        "--iterations",
        "12",
        "--samples",
        "120",
    ],
};

/// The default suite's case: small enough for the debug binary.
const GAUSSIAN_SMALL: Scenario = Scenario {
    name: "gaussian-small",
    args: &[
        "gaussian",
        "--trials",
        "6",
        "--iterations",
        "10",
        "--samples",
        "100",
    ],
};

fn command(s: &Scenario, out: &Path, resume: bool) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_versatile"));
    c.args(s.args)
        .arg("--quiet")
        .arg("--out")
        .arg(out)
        // The reaching task's default URDF path is relative to the repository.
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .stdin(Stdio::null());
    if resume {
        c.arg("--resume");
    }
    c
}

fn run(s: &Scenario, out: &Path, resume: bool) -> Output {
    command(s, out, resume).output().expect("run versatile")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Every file under `dir`, by path relative to `dir`.
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, into: &mut BTreeMap<PathBuf, Vec<u8>>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries {
            let path = entry.expect("directory entry").path();
            if path.is_dir() {
                walk(root, &path, into);
            } else if let Ok(bytes) = std::fs::read(&path) {
                // A file may vanish between listing and reading only while a run is live;
                // the checks here run after the process has exited.
                into.insert(path.strip_prefix(root).unwrap().to_path_buf(), bytes);
            }
        }
    }
    let mut all = BTreeMap::new();
    walk(dir, dir, &mut all);
    all
}

fn is_temp(rel: &Path) -> bool {
    rel.to_string_lossy().ends_with(".tmp")
}

/// The bytes of a file as compared with the uninterrupted run. Two files hold what differs
/// between an interrupted and an uninterrupted `reproduce` by design, and only these parts are
/// dropped: in `reproduce-<task>.json` the fields `command` (a resumed run's has `--resume`),
/// `wall_seconds`, `resumed_trials` and `peak_rss_kb`; in `REPRODUCTION.md` the grid record
/// lines (`- **<task>**: ... wall time ...`), which print those same fields. A file that does
/// not parse is returned as it is (and so differs).
fn comparable(rel: &Path, bytes: &[u8]) -> Vec<u8> {
    let name = rel.to_string_lossy();
    if rel.parent() == Some(Path::new(""))
        && name.starts_with("reproduce-")
        && name.ends_with(".json")
    {
        if let Ok(serde_json::Value::Object(mut record)) = serde_json::from_slice(bytes) {
            for field in ["command", "wall_seconds", "resumed_trials", "peak_rss_kb"] {
                record.remove(field);
            }
            return serde_json::to_vec_pretty(&record).unwrap();
        }
    } else if name == "REPRODUCTION.md" {
        let text = String::from_utf8_lossy(bytes);
        return text
            .lines()
            .filter(|l| !(l.starts_with("- **") && l.contains(" wall time ")))
            .collect::<Vec<_>>()
            .join("\n")
            .into_bytes();
    }
    bytes.to_vec()
}

/// What differs between `dir` and the uninterrupted run. With `complete`, every file of the
/// reference must be there and no temporary file may be left; otherwise (a run that was
/// interrupted) files may be missing and temporary files are counted, not reported.
fn differences(
    dir: &Path,
    reference: &BTreeMap<PathBuf, Vec<u8>>,
    complete: bool,
    temps: &mut usize,
) -> Vec<String> {
    let found = files(dir);
    let mut problems = Vec::new();
    for (rel, bytes) in &found {
        if is_temp(rel) {
            if complete {
                problems.push(format!("{}: temporary file left behind", rel.display()));
            } else {
                *temps += 1;
            }
            continue;
        }
        match reference.get(rel) {
            None => problems.push(format!("{}: not in the uninterrupted run", rel.display())),
            Some(want) if comparable(rel, want) != comparable(rel, bytes) => {
                problems.push(format!(
                    "{}: differs from the uninterrupted run ({} bytes, expected {})",
                    rel.display(),
                    bytes.len(),
                    want.len()
                ))
            }
            Some(_) => {}
        }
    }
    if complete {
        for rel in reference.keys().filter(|r| !found.contains_key(*r)) {
            problems.push(format!("{}: missing", rel.display()));
        }
    }
    problems
}

/// The uninterrupted run of `s` in `dir`: its files and its wall time.
fn reference(s: &Scenario, dir: &Path) -> (BTreeMap<PathBuf, Vec<u8>>, f64) {
    let start = Instant::now();
    let out = run(s, dir, false);
    let seconds = start.elapsed().as_secs_f64();
    assert!(out.status.success(), "{}: {}", s.name, stderr(&out));
    let reference = files(dir);
    assert!(
        !reference.keys().any(|r| is_temp(r)),
        "{}: an uninterrupted run left temporary files",
        s.name
    );
    (reference, seconds)
}

fn finished_trials(dir: &Path) -> usize {
    finished_trials_in(&files(dir))
}

/// What [`kill_and_resume`] did.
#[derive(Debug, Default)]
struct Tally {
    kills: usize,
    resumes: usize,
    /// Temporary files found right after a kill (they must be gone once the run completes).
    temps_after_kills: usize,
    problems: Vec<String>,
}

/// Runs `s` into `dir`, killing it `kills` times at random points (resuming after each), then
/// lets it finish; checks the files after every kill and at the end.
fn kill_and_resume(
    s: &Scenario,
    dir: &Path,
    reference: &BTreeMap<PathBuf, Vec<u8>>,
    reference_seconds: f64,
    kills: usize,
    rng: &mut ChaCha8Rng,
) -> Tally {
    let total_trials = finished_trials_in(reference);
    let mut tally = Tally::default();
    let mut attempt = 0;
    while tally.kills < kills {
        // Aim inside what is left of the run: a resumed run skips the finished trials.
        let left = 1.0 - finished_trials(dir) as f64 / total_trials.max(1) as f64;
        let delay = reference_seconds * left.max(0.2) * rng.random_range(0.02..0.8);
        let mut child = command(s, dir, attempt > 0)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn versatile");
        tally.resumes += usize::from(attempt > 0);
        attempt += 1;
        std::thread::sleep(Duration::from_secs_f64(delay));
        if let Some(status) = child.try_wait().expect("poll versatile") {
            if !status.success() {
                tally
                    .problems
                    .push(format!("attempt {attempt} failed on its own: {status}"));
            }
            break; // it finished before the kill
        }
        child.kill().expect("SIGKILL"); // std sends SIGKILL on Unix
        child.wait().expect("reap versatile");
        tally.kills += 1;
        for p in differences(dir, reference, false, &mut tally.temps_after_kills) {
            tally
                .problems
                .push(format!("after kill {} ({delay:.2} s): {p}", tally.kills));
        }
    }
    let out = run(s, dir, true);
    tally.resumes += 1;
    if !out.status.success() {
        tally
            .problems
            .push(format!("final resume failed: {}", stderr(&out)));
    }
    let mut none = 0;
    for p in differences(dir, reference, true, &mut none) {
        tally.problems.push(format!("final: {p}"));
    }
    tally
}

/// Trial JSON files (each marks a finished trial).
fn finished_trials_in(files: &BTreeMap<PathBuf, Vec<u8>>) -> usize {
    files
        .keys()
        .filter(|r| {
            r.parent().is_some_and(|p| p.ends_with("trials"))
                && r.extension().is_some_and(|e| e == "json")
        })
        .count()
}

/// Kills `s` `kills` times in all: each cycle runs it into a fresh directory, killing and
/// resuming until it completes (a resumed run may finish before the next kill lands).
fn kill_case(s: &Scenario, kills: usize, seed: u64) -> Tally {
    let root = tempfile::tempdir().unwrap();
    let (reference, seconds) = reference(s, &root.path().join("reference"));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut tally = Tally::default();
    let mut cycles = 0;
    while tally.kills < kills {
        cycles += 1;
        let dir = root.path().join(format!("killed-{cycles}"));
        let cycle = kill_and_resume(s, &dir, &reference, seconds, kills - tally.kills, &mut rng);
        tally.kills += cycle.kills;
        tally.resumes += cycle.resumes;
        tally.temps_after_kills += cycle.temps_after_kills;
        tally.problems.extend(
            cycle
                .problems
                .into_iter()
                .map(|p| format!("cycle {cycles}: {p}")),
        );
    }
    eprintln!(
        "{}: {} files, uninterrupted {seconds:.2} s; {} kills in {cycles} killed runs, {} \
         resumes, {} temporary files seen right after kills; {} problems",
        s.name,
        reference.len(),
        tally.kills,
        tally.resumes,
        tally.temps_after_kills,
        tally.problems.len()
    );
    for p in &tally.problems {
        eprintln!("  {}: {p}", s.name);
    }
    tally
}

#[test]
fn gaussian_killed_three_times_resumes_to_the_same_files() {
    let tally = kill_case(&GAUSSIAN_SMALL, 3, 9);
    assert!(tally.problems.is_empty(), "{:#?}", tally.problems);
}

#[test]
#[ignore = "under a minute in release: cargo test --release --test fault_injection -- --ignored --nocapture"]
fn killed_runs_resume_to_the_same_files() {
    let mut kills = 0;
    let mut problems = Vec::new();
    for (i, s) in [GAUSSIAN, REACH, REPRODUCE].iter().enumerate() {
        let tally = kill_case(s, 8, 100 + i as u64);
        kills += tally.kills;
        problems.extend(tally.problems.iter().map(|p| format!("{}: {p}", s.name)));
    }
    eprintln!("{kills} kills in total");
    assert!(kills >= 20, "only {kills} kills landed");
    assert!(problems.is_empty(), "{problems:#?}");
}

/// A tmpfs mounted on a directory for as long as this lives.
struct Tmpfs {
    dir: PathBuf,
}

impl Tmpfs {
    fn mount(dir: &Path, bytes: u64) -> Result<Self, String> {
        std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(dir)
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !out.status.success() {
            return Err(format!("mount: {}", stderr(&out).trim()));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
        })
    }

    fn resize(&self, bytes: u64) {
        let out = Command::new("mount")
            .args(["-o", &format!("remount,size={bytes}")])
            .arg(&self.dir)
            .output()
            .expect("mount");
        assert!(out.status.success(), "remount: {}", stderr(&out));
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.dir).status();
    }
}

/// Space the files take on a tmpfs: whole pages, per file and directory.
fn tmpfs_bytes(files: &BTreeMap<PathBuf, Vec<u8>>) -> u64 {
    files
        .values()
        .map(|b| (b.len() as u64).div_ceil(4096).max(1) * 4096)
        .sum()
}

/// Runs `s` into a tmpfs holding `fraction` of what the run writes, so that a write fails
/// mid-run; then frees space and resumes. Returns the problems found.
fn full_disk_case(
    s: &Scenario,
    reference: &BTreeMap<PathBuf, Vec<u8>>,
    root: &Path,
    fraction: f64,
) -> Result<Vec<String>, String> {
    let full = tmpfs_bytes(reference);
    let size = ((full as f64 * fraction) as u64).div_ceil(4096) * 4096;
    let mount = Tmpfs::mount(&root.join(format!("{}-{fraction}", s.name)), size)?;
    let dir = mount.dir.join("out");
    let mut problems = Vec::new();
    let failed = run(s, &dir, false);
    let message = stderr(&failed);
    let label = format!("{} in {size} bytes ({fraction} of {full})", s.name);
    if failed.status.success() {
        problems.push(format!("{label}: the run succeeded on a full disk"));
    } else {
        let dir_text = dir.display().to_string();
        let named = message
            .lines()
            .any(|l| l.contains("No space left on device") && l.contains(&dir_text));
        if !named {
            problems.push(format!(
                "{label}: the error does not name a file and the full disk: {message}"
            ));
        }
    }
    // Everything left is whole, and a failed write removed its temporary file.
    let mut temps = 0;
    for p in differences(&dir, reference, false, &mut temps) {
        problems.push(format!("{label}, after the failure: {p}"));
    }
    if temps > 0 {
        problems.push(format!(
            "{label}: {temps} temporary files left after the failure"
        ));
    }
    eprintln!(
        "{label}: exit {}, {} files left; {}",
        failed.status,
        files(&dir).len(),
        message.lines().last().unwrap_or("")
    );
    mount.resize(full * 4);
    let resumed = run(s, &dir, true);
    if !resumed.status.success() {
        problems.push(format!(
            "{label}: resume after freeing space failed: {}",
            stderr(&resumed)
        ));
    }
    let mut none = 0;
    for p in differences(&dir, reference, true, &mut none) {
        problems.push(format!("{label}, after the resume: {p}"));
    }
    Ok(problems)
}

#[test]
#[ignore = "mounts tmpfs file systems (root): cargo test --release --test fault_injection -- --ignored --nocapture"]
fn a_full_disk_fails_clearly_keeps_whole_files_and_resumes_to_the_same_files() {
    let root = tempfile::tempdir().unwrap();
    let mut problems = Vec::new();
    for (s, fractions) in [
        (&GAUSSIAN, &[0.2, 0.5, 0.8, 0.97][..]),
        (&REPRODUCE, &[0.3, 0.7, 0.95][..]),
    ] {
        let (reference, _) = reference(s, &root.path().join(format!("{}-reference", s.name)));
        for &fraction in fractions {
            match full_disk_case(s, &reference, root.path(), fraction) {
                Ok(p) => problems.extend(p),
                Err(why) => {
                    eprintln!("SKIPPED the full-disk cases: cannot mount a tmpfs ({why})");
                    return;
                }
            }
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}
