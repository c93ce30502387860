//! Output directories of the commands that use a trained policy (`adapt`): like a run's results
//! directory ([`super::check_output_dir`]), one is never overwritten by other settings.

use std::path::Path;

use serde::Serialize;
use serde_json::Value;

use super::guard::first_difference;
use super::records::{to_json, write_atomic};
use crate::{Error, Result};

/// The `run.json` of such a directory.
#[derive(Serialize)]
struct SettingsRecord<'a> {
    command: &'a str,
    crate_version: &'static str,
    seed: u64,
    settings: &'a Value,
}

/// Makes `dir` ready for the outputs of `command` run with `settings` and `seed`: refuses a
/// file, a directory whose `run.json` records other settings (or another command, crate
/// version or seed), and a directory without `run.json` that holds one of `outputs` or a
/// training run's results; otherwise creates it and writes its `run.json`. A directory of the
/// same settings is accepted: the command runs again and writes the same outputs.
///
/// # Errors
/// [`Error::ResultsMismatch`] naming the first setting that differs (a dotted path into
/// `run.json`), [`Error::InvalidParameter`] for a file, an unreadable `run.json`, or an I/O
/// error. Nothing is written when the directory is refused.
pub fn prepare_settings_dir(
    dir: &Path,
    command: &str,
    settings: &Value,
    seed: u64,
    outputs: &[&str],
) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::invalid(
            "output directory",
            dir.display(),
            "is a file, not a directory",
        ));
    }
    let record = SettingsRecord {
        command,
        crate_version: env!("CARGO_PKG_VERSION"),
        seed,
        settings,
    };
    let new = serde_json::to_value(&record).map_err(|e| Error::Serialization {
        what: "run.json".into(),
        reason: e.to_string(),
    })?;
    let path = dir.join("run.json");
    let mismatch = |setting: String, old: String, new: String| Error::ResultsMismatch {
        dir: dir.display().to_string(),
        setting,
        old,
        new,
    };
    match std::fs::read(&path) {
        Ok(bytes) => {
            let old: Value = serde_json::from_slice(&bytes).map_err(|e| Error::ResultsFile {
                path: path.display().to_string(),
                reason: format!("{e}; nothing was changed"),
            })?;
            // The most telling difference first.
            let difference = ["command", "crate_version", "settings", "seed"]
                .iter()
                .find_map(|key| {
                    let (a, b) = (old.get(key), new.get(key));
                    match (a, b) {
                        (Some(a), Some(b)) => first_difference(a, b, key),
                        (None, None) => None,
                        _ => first_difference(
                            a.unwrap_or(&Value::Null),
                            b.unwrap_or(&Value::Null),
                            key,
                        ),
                    }
                })
                .or_else(|| first_difference(&old, &new, ""));
            if let Some((setting, old, new)) = difference {
                return Err(mismatch(setting, old, new));
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let training = ["metrics.csv", "summary.json", "policies.json", "trials"];
            if let Some(found) = outputs
                .iter()
                .chain(&training)
                .find(|name| dir.join(name).exists())
            {
                return Err(mismatch(
                    "run.json".into(),
                    format!("missing, but the directory holds {found}"),
                    format!("a run.json of this {command}"),
                ));
            }
        }
        Err(e) => return Err(Error::io(&path, e)),
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    write_atomic(&path, &to_json(&new, "run.json")?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_same_settings_are_accepted_and_other_settings_refused() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("adapted");
        let settings = json!({"budget": 5, "urdf": "a.urdf"});
        prepare_settings_dir(&out, "adapt", &settings, 1, &["adapt.json"]).unwrap();
        std::fs::write(out.join("adapt.json"), "{}").unwrap();
        prepare_settings_dir(&out, "adapt", &settings, 1, &["adapt.json"]).unwrap();
        let other = json!({"budget": 6, "urdf": "a.urdf"});
        let err = prepare_settings_dir(&out, "adapt", &other, 1, &["adapt.json"]).unwrap_err();
        assert!(
            err.to_string().contains("`settings.budget` was 5, now 6"),
            "{err}"
        );
        let err = prepare_settings_dir(&out, "adapt", &settings, 2, &["adapt.json"]).unwrap_err();
        assert!(err.to_string().contains("`seed` was 1, now 2"), "{err}");
        // The refused runs left the directory as it was.
        let record: Value =
            serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
        assert_eq!(record["settings"]["budget"], 5);
        assert_eq!(record["crate_version"], env!("CARGO_PKG_VERSION"));
    }

    #[test]
    fn outputs_or_a_training_run_without_run_json_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("adapt.json"), "{}").unwrap();
        let err =
            prepare_settings_dir(dir.path(), "adapt", &json!({}), 1, &["adapt.json"]).unwrap_err();
        assert!(err.to_string().contains("holds adapt.json"), "{err}");
        let training = tempfile::tempdir().unwrap();
        std::fs::write(training.path().join("policies.json"), "[]").unwrap();
        let err = prepare_settings_dir(training.path(), "adapt", &json!({}), 1, &[]).unwrap_err();
        assert!(err.to_string().contains("holds policies.json"), "{err}");
        // A training run's own run.json records another command.
        std::fs::write(
            training.path().join("run.json"),
            json!({"task": "reach", "config": {}}).to_string(),
        )
        .unwrap();
        let err = prepare_settings_dir(training.path(), "adapt", &json!({}), 1, &[]).unwrap_err();
        assert!(
            matches!(&err, Error::ResultsMismatch { setting, .. } if setting == "command"),
            "{err}"
        );
        let file = dir.path().join("adapt.json");
        let err = prepare_settings_dir(&file, "adapt", &json!({}), 1, &[]).unwrap_err();
        assert!(err.to_string().contains("is a file"), "{err}");
    }
}
