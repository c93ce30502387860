//! Results directories are never mixed: a run refuses a directory that other settings wrote, so
//! that resuming cannot relabel old trials and starting again cannot destroy them.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::Value;

use super::RunConfig;
use crate::{Error, Result};

/// The longest value quoted in an error message.
const QUOTE_LIMIT: usize = 80;

/// Refuses `dir` when it holds the results of other settings, and leaves it untouched.
///
/// `record` is the `run.json` this run would write. The directory's own `run.json` must agree
/// with it in everything but `config.trials` (trial t depends only on the seed and t, so more or
/// fewer trials of the same settings are the same experiment), `config.strict` (which only
/// decides whether a failed update stops the run) and `task_config.sim.lanes` (the simulator's
/// batch size, which changes no result). A directory with trial files or results but
/// no `run.json` is refused too: nothing says which settings made them. An empty or new
/// directory is accepted.
pub(crate) fn check_results_dir<L: Serialize + DeserializeOwned>(
    dir: &Path,
    record: &Value,
) -> Result<()> {
    let path = dir.join("run.json");
    let bytes = match std::fs::read(&path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return match results_without_record(dir) {
                Some(found) => Err(Error::ResultsMismatch {
                    dir: dir.display().to_string(),
                    setting: "run.json".into(),
                    old: format!("missing, but the directory holds {found}"),
                    new: "a run.json of this run".into(),
                }),
                None => Ok(()),
            };
        }
        Err(e) => return Err(Error::io(&path, e)),
    };
    let unreadable = |reason: String| Error::Serialization {
        what: path.display().to_string(),
        reason,
    };
    let mut old: Value = serde_json::from_slice(&bytes).map_err(|e| unreadable(e.to_string()))?;
    // Read the old configuration through `RunConfig`, so that settings added since (with their
    // serde defaults) compare equal to the defaults they stand for. A configuration this
    // learner cannot read (another learner's, a renamed setting) is compared as written: the
    // first difference names what changed.
    let mut unparsed = None;
    if let Some(config) = old.get_mut("config") {
        match serde_json::from_value::<RunConfig<L>>(config.clone()) {
            Ok(parsed) => {
                *config = serde_json::to_value(parsed).map_err(|e| unreadable(e.to_string()))?;
            }
            Err(e) => unparsed = Some(e.to_string()),
        }
    }
    let mut new = record.clone();
    for value in [&mut old, &mut new] {
        if let Some(config) = value.get_mut("config").and_then(Value::as_object_mut) {
            config.remove("trials");
            config.remove("strict");
        }
        // How many episodes a simulator batch holds changes only the speed (tests/batch.rs
        // checks the bits), so a run may resume with another batch size.
        if let Some(sim) = value
            .get_mut("task_config")
            .and_then(|t| t.get_mut("sim"))
            .and_then(Value::as_object_mut)
        {
            sim.remove("lanes");
        }
    }
    // The most telling difference first: another task, another crate version, another task
    // set-up, then the run's own settings.
    let empty = Value::Null;
    let difference = ["task", "crate_version", "task_config", "config"]
        .iter()
        .find_map(|key| {
            let (a, b) = (old.get(key), new.get(key));
            match (a, b) {
                (Some(a), Some(b)) => first_difference(a, b, key),
                (None, None) => None,
                _ => first_difference(a.unwrap_or(&empty), b.unwrap_or(&empty), key),
            }
        })
        .or_else(|| first_difference(&old, &new, ""));
    match difference {
        Some((setting, old, new)) => Err(Error::ResultsMismatch {
            dir: dir.display().to_string(),
            setting,
            old,
            new,
        }),
        // Equal as written, yet unreadable by this run: say so rather than accept it.
        None => unparsed.map_or(Ok(()), |reason| Err(unreadable(reason))),
    }
}

/// What results `dir` holds without a `run.json`, if any.
fn results_without_record(dir: &Path) -> Option<String> {
    for name in ["metrics.csv", "summary.json", "policies.json"] {
        if dir.join(name).exists() {
            return Some(name.to_string());
        }
    }
    let trials = std::fs::read_dir(dir.join("trials")).ok()?;
    let count = trials
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("trial-"))
        .count();
    (count > 0).then(|| format!("{count} trial files"))
}

/// The first place where `old` and `new` differ: its dotted path and both values, quoted.
pub(crate) fn first_difference(
    old: &Value,
    new: &Value,
    path: &str,
) -> Option<(String, String, String)> {
    match (old, new) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|key| {
                let inner = if path.is_empty() {
                    key.clone()
                } else {
                    format!("{path}.{key}")
                };
                match (a.get(key), b.get(key)) {
                    (Some(x), Some(y)) => first_difference(x, y, &inner),
                    (x, y) => Some((inner, quote(x), quote(y))),
                }
            })
        }
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => a
            .iter()
            .zip(b)
            .enumerate()
            .find_map(|(i, (x, y))| first_difference(x, y, &format!("{path}[{i}]"))),
        _ if old == new => None,
        _ => Some((path.to_string(), quote(Some(old)), quote(Some(new)))),
    }
}

fn quote(value: Option<&Value>) -> String {
    let Some(value) = value else {
        return "(absent)".into();
    };
    let text = value.to_string();
    if text.chars().count() > QUOTE_LIMIT {
        let cut: String = text.chars().take(QUOTE_LIMIT).collect();
        format!("{cut}…")
    } else {
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn names_the_first_differing_setting_by_its_path() {
        let old =
            json!({"config": {"seed": 1, "algorithm": {"algo": "lhireps"}}, "task": "gaussian"});
        let new =
            json!({"config": {"seed": 1, "algorithm": {"algo": "hireps"}}, "task": "gaussian"});
        assert_eq!(
            first_difference(&old, &new, ""),
            Some((
                "config.algorithm.algo".into(),
                "\"lhireps\"".into(),
                "\"hireps\"".into()
            ))
        );
    }

    #[test]
    fn a_missing_key_and_a_longer_array_are_differences() {
        let (old, new) = (json!({"a": 1}), json!({"a": 1, "b": 2}));
        assert_eq!(
            first_difference(&old, &new, ""),
            Some(("b".into(), "(absent)".into(), "2".into()))
        );
        let (old, new) = (json!({"v": [1, 2]}), json!({"v": [1, 2, 3]}));
        assert_eq!(first_difference(&old, &new, "").unwrap().0, "v");
        let (old, new) = (json!({"v": [1, 2]}), json!({"v": [1, 5]}));
        assert_eq!(first_difference(&old, &new, "").unwrap().0, "v[1]");
        assert_eq!(first_difference(&old, &old, ""), None);
    }

    #[test]
    fn long_values_are_cut() {
        let long = Value::String("x".repeat(500));
        let (_, quoted, _) = first_difference(&long, &json!(1), "").unwrap();
        assert!(quoted.chars().count() <= QUOTE_LIMIT + 1, "{quoted}");
    }

    #[test]
    fn another_task_is_named_before_its_settings() {
        let dir = tempfile::tempdir().unwrap();
        let config = serde_json::to_value(RunConfig::default()).unwrap();
        let old = json!({"task": "gaussian", "task_config": {"a": 1}, "config": config});
        std::fs::write(dir.path().join("run.json"), old.to_string()).unwrap();
        let other = RunConfig {
            samples: 100,
            ..RunConfig::default()
        };
        let new = json!({"task": "reach", "task_config": {"b": 2}, "config": other});
        let err = check_results_dir::<crate::learner::Algorithm>(dir.path(), &new).unwrap_err();
        assert!(
            matches!(&err, Error::ResultsMismatch { setting, .. } if setting == "task"),
            "{err}"
        );
    }

    #[test]
    fn more_trials_and_strictness_are_the_same_experiment() {
        let dir = tempfile::tempdir().unwrap();
        let old = json!({"task": "t", "config": RunConfig::default()});
        std::fs::write(dir.path().join("run.json"), old.to_string()).unwrap();
        let mut more = RunConfig {
            trials: 40,
            strict: true,
            ..RunConfig::default()
        };
        check_results_dir::<crate::learner::Algorithm>(
            dir.path(),
            &json!({"task": "t", "config": more}),
        )
        .unwrap();
        more.seed = 9;
        let err = check_results_dir::<crate::learner::Algorithm>(
            dir.path(),
            &json!({"task": "t", "config": more}),
        )
        .unwrap_err();
        assert!(
            err.to_string().contains("`config.seed` was 1, now 9"),
            "{err}"
        );
    }

    #[test]
    fn another_simulator_batch_size_is_the_same_experiment() {
        let dir = tempfile::tempdir().unwrap();
        let record = |sim: Value| json!({"task": "reach", "task_config": {"sim": sim}, "config": RunConfig::default()});
        let old = record(json!({"backend": "analytic", "dt": 0.01}));
        std::fs::write(dir.path().join("run.json"), old.to_string()).unwrap();
        let lanes = record(json!({"backend": "analytic", "dt": 0.01, "lanes": 8}));
        check_results_dir::<crate::learner::Algorithm>(dir.path(), &lanes).unwrap();
        let other = record(json!({"backend": "analytic", "dt": 0.02, "lanes": 8}));
        let err = check_results_dir::<crate::learner::Algorithm>(dir.path(), &other).unwrap_err();
        assert!(
            matches!(&err, Error::ResultsMismatch { setting, .. } if setting == "task_config.sim.dt"),
            "{err}"
        );
    }

    #[test]
    fn an_old_run_json_without_a_newer_setting_compares_by_its_default() {
        let dir = tempfile::tempdir().unwrap();
        // `strict` is not compared at all, so the test removes a learner setting instead: an
        // older run.json without it must read as its default.
        let mut old = json!({"task": "t", "config": RunConfig::default()});
        old["config"]["algorithm"]
            .as_object_mut()
            .unwrap()
            .remove("kappa_retries")
            .expect("the default learner has kappa_retries");
        std::fs::write(dir.path().join("run.json"), old.to_string()).unwrap();
        check_results_dir::<crate::learner::Algorithm>(
            dir.path(),
            &json!({"task": "t", "config": RunConfig::default()}),
        )
        .unwrap();
    }

    #[test]
    fn trial_files_without_run_json_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        check_results_dir::<crate::learner::Algorithm>(dir.path(), &json!({})).unwrap();
        std::fs::create_dir_all(dir.path().join("trials")).unwrap();
        check_results_dir::<crate::learner::Algorithm>(dir.path(), &json!({})).unwrap();
        std::fs::write(dir.path().join("trials/trial-000.json"), "{}").unwrap();
        let err =
            check_results_dir::<crate::learner::Algorithm>(dir.path(), &json!({})).unwrap_err();
        assert!(
            matches!(&err, Error::ResultsMismatch { setting, .. } if setting == "run.json"),
            "{err}"
        );
    }
}
