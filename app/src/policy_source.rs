//! Where `versatile eval` and `versatile adapt` take a trained policy and its task from: a
//! results directory of a training run (`policies.json`, one policy per trial, and `run.json`
//! with the task it was trained on), or one policy's JSON file.

use std::path::{Path, PathBuf};

use serde_json::Value;
use versatile::learner::Algorithm;
use versatile::policy::MixedOptions;
use versatile::robot::Backend;
use versatile::task::{ReachTask, ReachTaskConfig};
use versatile::{Error, Result};

/// A trained policy and what its files say about its training.
#[derive(Debug, Clone)]
pub struct PolicySource {
    /// The policy.
    pub policy: MixedOptions,
    /// The file it was read from.
    pub file: PathBuf,
    /// Its trial in the results directory (`None` for a policy file).
    pub trial: Option<usize>,
    /// `run.json`'s `task` (`reach`, `gaussian`), for a results directory.
    pub task: Option<String>,
    /// `run.json`'s `task_config`, for a results directory.
    pub task_config: Option<Value>,
    /// `run.json`'s learner (`config.algorithm`), when it is one of the built-in ones.
    pub algorithm: Option<Algorithm>,
}

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

fn not_a_policy(path: &Path, what: &str, error: &serde_json::Error) -> Error {
    Error::ResultsFile {
        path: path.display().to_string(),
        reason: format!("not {what}: {error}"),
    }
}

/// The policy of trial `trial` (default 0) of the list in `file`.
fn pick(
    file: &Path,
    policies: Vec<MixedOptions>,
    trial: Option<usize>,
) -> Result<(MixedOptions, usize)> {
    let n = policies.len();
    let t = trial.unwrap_or(0);
    policies.into_iter().nth(t).map(|p| (p, t)).ok_or_else(|| {
        Error::invalid(
            "--trial",
            t,
            if n == 0 {
                format!("{} holds no policy", file.display())
            } else {
                format!(
                    "{} holds {n} trials' policies: trials 0 to {}",
                    file.display(),
                    n - 1
                )
            },
        )
    })
}

/// Reads the policy at `path`: a results directory (its `policies.json`, trial `trial`, and
/// `run.json`), a `policies.json`-style list (trial `trial`) or one policy's JSON file.
///
/// # Errors
/// [`Error::InvalidParameter`] `--policy` for a path that does not exist or a directory
/// without `policies.json` or `run.json`, `--trial` beyond the trials there or given with a
/// single policy; [`Error::ResultsFile`] for a file that holds no policy (naming the file and
/// the parser's complaint).
pub fn load_policy(path: &Path, trial: Option<usize>) -> Result<PolicySource> {
    if !path.exists() {
        return Err(Error::invalid(
            "--policy",
            path.display(),
            "does not exist: give the results directory of a training run (with \
             policies.json and run.json) or a policy JSON file",
        ));
    }
    if !path.is_dir() {
        let bytes = read(path)?;
        let is_list = bytes.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'[');
        if is_list {
            let policies: Vec<MixedOptions> = serde_json::from_slice(&bytes)
                .map_err(|e| not_a_policy(path, "a list of mixed-options policies", &e))?;
            let (policy, t) = pick(path, policies, trial)?;
            return Ok(PolicySource {
                policy,
                file: path.to_path_buf(),
                trial: Some(t),
                task: None,
                task_config: None,
                algorithm: None,
            });
        }
        let policy: MixedOptions = serde_json::from_slice(&bytes)
            .map_err(|e| not_a_policy(path, "a mixed-options policy", &e))?;
        if let Some(t) = trial.filter(|t| *t != 0) {
            return Err(Error::invalid(
                "--trial",
                t,
                format!("{} holds a single policy", path.display()),
            ));
        }
        return Ok(PolicySource {
            policy,
            file: path.to_path_buf(),
            trial: None,
            task: None,
            task_config: None,
            algorithm: None,
        });
    }
    let file = path.join("policies.json");
    let run_json = path.join("run.json");
    for needed in [&file, &run_json] {
        if !needed.is_file() {
            return Err(Error::invalid(
                "--policy",
                path.display(),
                format!(
                    "holds no {}: not the results directory of a finished training run",
                    needed.file_name().unwrap_or_default().to_string_lossy()
                ),
            ));
        }
    }
    let policies: Vec<MixedOptions> = serde_json::from_slice(&read(&file)?)
        .map_err(|e| not_a_policy(&file, "a list of mixed-options policies", &e))?;
    let (policy, t) = pick(&file, policies, trial)?;
    let record: Value =
        serde_json::from_slice(&read(&run_json)?).map_err(|e| Error::ResultsFile {
            path: run_json.display().to_string(),
            reason: e.to_string(),
        })?;
    let algorithm = record
        .pointer("/config/algorithm")
        .and_then(|a| serde_json::from_value(a.clone()).ok());
    Ok(PolicySource {
        policy,
        file,
        trial: Some(t),
        task: record
            .get("task")
            .and_then(Value::as_str)
            .map(str::to_string),
        task_config: record.get("task_config").cloned(),
        algorithm,
    })
}

/// The reaching task's settings: `--task` (a task file) if given, else the run's
/// (`run.json`), else the defaults; then `--urdf` and `--backend` if given.
///
/// # Errors
/// A run of another task than `reach`, a task file or `run.json` task that cannot be read.
pub fn reach_config(
    source: &PolicySource,
    task_file: Option<&Path>,
    urdf: Option<&Path>,
    backend: Option<Backend>,
) -> Result<ReachTaskConfig> {
    if let Some(task) = source.task.as_deref().filter(|t| *t != "reach") {
        return Err(Error::invalid(
            "--policy",
            source.file.display(),
            format!("a policy of the `{task}` task; this command runs the reaching task"),
        ));
    }
    let mut config = match (task_file, &source.task_config) {
        (Some(file), _) => ReachTaskConfig::from_file(file)?,
        (None, Some(value)) => {
            serde_json::from_value(value.clone()).map_err(|e| Error::ResultsFile {
                path: source.file.with_file_name("run.json").display().to_string(),
                reason: format!("its task_config is not a reaching task's: {e}"),
            })?
        }
        (None, None) => ReachTaskConfig::default(),
    };
    if let Some(urdf) = urdf {
        config.urdf = urdf.to_path_buf();
    }
    if let Some(backend) = backend {
        config.sim.backend = backend;
    }
    Ok(config)
}

/// Refuses a policy whose actions do not fit the arm, naming the arm's joints and basis
/// functions (the library's check names the sizes only).
///
/// # Errors
/// [`Error::ShapeMismatch`].
pub fn check_fits_arm(task: &ReachTask, policy: &MixedOptions) -> Result<()> {
    let (dof, basis) = (task.chain().dof(), task.config().dmp.basis_functions);
    if policy.action_dim() != dof * basis {
        return Err(Error::ShapeMismatch {
            what: "policy actions",
            expected: format!(
                "{} entries: arm `{}` has {dof} joints × {basis} DMP basis functions",
                dof * basis,
                task.chain().name()
            ),
            found: format!(
                "{} entries (a policy for another arm or another number of basis functions)",
                policy.action_dim()
            ),
        });
    }
    versatile::experiment::check_policy_fits(task, policy)
}

/// A 64-bit FNV-1a fingerprint of `bytes`, in hex: enough to tell two files apart in
/// `run.json` (not a cryptographic hash).
#[must_use]
pub fn fingerprint(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_tell_contents_apart() {
        // FNV-1a's published test vectors.
        assert_eq!(fingerprint(b""), "cbf29ce484222325");
        assert_eq!(fingerprint(b"a"), "af63dc4c8601ec8c");
        assert_ne!(fingerprint(b"ab"), fingerprint(b"ba"));
    }
}
