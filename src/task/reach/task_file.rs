//! Task files: a [`ReachTaskConfig`] written as TOML (`.toml`) or JSON (`.json`).
//!
//! Every key is optional and takes its default (docs/defaults.md); an unknown key is an error
//! that names it, so a typo cannot silently fall back to a default. A relative `urdf` is taken
//! from the task file's own directory, so that a task file shipped beside its arm
//! (`robots/planar_2link.task.toml` naming `planar_2link.urdf`) works from any working directory.

use std::path::Path;

use super::ReachTaskConfig;
use crate::{Error, Result};

/// Task files larger than this are refused: a task is a few hundred bytes, a larger file is
/// something else (a log, a mesh) passed by mistake.
pub const MAX_TASK_FILE_BYTES: u64 = 1 << 20;

/// The formats a task file may have, by its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskFileFormat {
    /// `.toml`
    Toml,
    /// `.json`
    Json,
}

impl TaskFileFormat {
    /// The format of `path`, from its extension (any case).
    ///
    /// # Errors
    /// [`Error::TaskFile`] for any other extension.
    pub fn of(path: &Path) -> Result<Self> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("toml") => Ok(Self::Toml),
            Some("json") => Ok(Self::Json),
            other => Err(Error::TaskFile {
                path: path.display().to_string(),
                reason: format!(
                    "unknown extension {}: a task file is `.toml` or `.json`",
                    other.map_or_else(|| "(none)".to_owned(), |e| format!("`.{e}`"))
                ),
            }),
        }
    }
}

impl ReachTaskConfig {
    /// Reads a task file (TOML or JSON, by extension) and checks it ([`Self::validate`]).
    ///
    /// # Errors
    /// [`Error::TaskFile`] naming the file and what is wrong (unreadable, an unknown key, a wrong
    /// type, with the parser's position), or the first bad setting ([`Error::InvalidParameter`]).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        use std::io::Read as _;
        let path = path.as_ref();
        let fail = |reason: String| Error::TaskFile {
            path: path.display().to_string(),
            reason,
        };
        let format = TaskFileFormat::of(path)?;
        let mut text = String::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_TASK_FILE_BYTES + 1).read_to_string(&mut text))
            .map_err(|e| fail(e.to_string()))?;
        if text.len() as u64 > MAX_TASK_FILE_BYTES {
            return Err(fail(format!(
                "larger than {} KB: not a task file",
                MAX_TASK_FILE_BYTES >> 10
            )));
        }
        let mut config = Self::from_str_as(&text, format).map_err(fail)?;
        if config.urdf.is_relative() && config.urdf != Self::default().urdf {
            if let Some(dir) = path.parent() {
                config.urdf = dir.join(&config.urdf);
            }
        }
        config.validate()?;
        Ok(config)
    }

    /// Parses task-file text of the given format (not validated).
    ///
    /// # Errors
    /// The parser's message: an unknown key, a wrong type, malformed text.
    pub fn from_str_as(text: &str, format: TaskFileFormat) -> std::result::Result<Self, String> {
        match format {
            TaskFileFormat::Toml => toml::from_str(text).map_err(|e| e.to_string()),
            TaskFileFormat::Json => serde_json::from_str(text).map_err(|e| e.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_and_json_give_the_same_config() {
        let toml_text = "context_range = [-0.25, 0.25]\nvia_point_weight = 5000.0\n\
                         [[via_points]]\nstep = 40\npoints = [[1.0, 1.0]]\n";
        let json_text = r#"{"context_range": [-0.25, 0.25], "via_point_weight": 5000.0,
                            "via_points": [{"step": 40, "points": [[1.0, 1.0]]}]}"#;
        let a = ReachTaskConfig::from_str_as(toml_text, TaskFileFormat::Toml).unwrap();
        let b = ReachTaskConfig::from_str_as(json_text, TaskFileFormat::Json).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.context_range, (-0.25, 0.25));
        assert_eq!(a.via_points[0].step, 40);
        assert_eq!(
            a.dmp,
            ReachTaskConfig::default().dmp,
            "unset keys keep their defaults"
        );
    }

    #[test]
    fn an_unknown_key_is_named() {
        let err = ReachTaskConfig::from_str_as("via_point_wieght = 1.0\n", TaskFileFormat::Toml)
            .unwrap_err();
        assert!(err.contains("via_point_wieght"), "{err}");
        let err = ReachTaskConfig::from_str_as(
            r#"{"via_points": [{"step": 50, "point": [[0, 1]]}]}"#,
            TaskFileFormat::Json,
        )
        .unwrap_err();
        assert!(err.contains("point"), "{err}");
    }

    #[test]
    fn an_unknown_extension_is_refused() {
        let err = TaskFileFormat::of(Path::new("task.yaml")).unwrap_err();
        assert!(err.to_string().contains("`.yaml`"), "{err}");
        assert!(TaskFileFormat::of(Path::new("TASK.TOML")).is_ok());
    }

    #[test]
    fn a_relative_urdf_is_taken_from_the_task_files_directory() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.toml");
        std::fs::write(&path, "urdf = \"arm.urdf\"\n").unwrap();
        let config = ReachTaskConfig::from_file(&path).unwrap();
        assert_eq!(config.urdf, dir.path().join("arm.urdf"));
        let missing = ReachTaskConfig::from_file(dir.path().join("none.toml")).unwrap_err();
        assert!(matches!(missing, Error::TaskFile { .. }), "{missing}");
    }
}
