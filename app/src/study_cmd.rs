//! `versatile study damage`: the damage study's command line ([`crate::study`]).

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use versatile::robot::Backend;
use versatile::Result;

use crate::study::{report, run_study, StudyConfig};

/// Which study to run.
#[derive(Clone, Copy, PartialEq, Eq, Debug, ValueEnum)]
pub enum StudyKind {
    /// Train every learner on the healthy arm, adapt each policy to 13 damages and task changes,
    /// compare with retraining from scratch; writes DAMAGE.md.
    Damage,
}

/// `versatile study damage`.
#[derive(Args, Debug)]
pub struct StudyArgs {
    /// The study.
    pub kind: StudyKind,
    /// Trained policies per learner.
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Simulator: analytic (fast, the study's default) or rapier (the reference).
    #[arg(long, default_value = "analytic")]
    pub backend: Backend,
    /// Results directory.
    #[arg(long, default_value = "results/damage")]
    pub out: PathBuf,
    /// Continue an interrupted study in --out (its settings must be the same).
    #[arg(long)]
    pub resume: bool,
    /// The healthy arm.
    #[arg(long, default_value = "robots/planar_3link.urdf")]
    pub urdf: PathBuf,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Selection budget B (episodes per policy and change).
    #[arg(long, default_value_t = 10)]
    pub budget: usize,
    /// Oracle runs (REPS from scratch) per changed task.
    #[arg(long, default_value_t = 5)]
    pub oracle_trials: usize,
    /// Fine-tuning iterations after the selection (0: none).
    #[arg(long, default_value_t = 10)]
    pub finetune: usize,
    /// New samples per fine-tuning iteration.
    #[arg(long, default_value_t = 100)]
    pub finetune_samples: usize,
    /// Run only these changes (comma-separated names; default: all 13).
    #[arg(long, value_delimiter = ',')]
    pub changes: Vec<String>,
    /// Also write ROOT/docs/DAMAGE.md, with the figures copied to ROOT/docs/figures/damage/.
    #[arg(long, value_name = "ROOT")]
    pub publish: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// Training iterations instead of the thesis's 100 (tests, quick looks).
    #[arg(long, hide = true)]
    pub iterations: Option<usize>,
    /// New samples per training iteration instead of 500 (tests, quick looks).
    #[arg(long, hide = true)]
    pub samples: Option<usize>,
    /// Episodes per evaluation instead of 20 (tests, quick looks).
    #[arg(long, hide = true)]
    pub eval_episodes: Option<usize>,
}

impl StudyArgs {
    /// The study's settings.
    #[must_use]
    pub fn config(&self) -> StudyConfig {
        let d = StudyConfig::default();
        StudyConfig {
            trials: self.trials,
            oracle_trials: self.oracle_trials,
            iterations: self.iterations.unwrap_or(d.iterations),
            samples: self.samples.unwrap_or(d.samples),
            budget: self.budget,
            finetune_iterations: self.finetune,
            finetune_samples: self.finetune_samples,
            eval_episodes: self.eval_episodes.unwrap_or(d.eval_episodes),
            backend: self.backend,
            urdf: self.urdf.clone(),
            seed: self.seed,
            changes: self.changes.clone(),
            ..d
        }
    }
}

/// Runs the study and writes its report.
///
/// # Errors
/// Any setting, directory or run error.
pub fn run(args: &StudyArgs) -> Result<()> {
    let config = args.config();
    let started = std::time::Instant::now();
    let results = run_study(&config, &args.out, args.resume, !args.quiet)?;
    let summary = report::summarise(&config, &results);
    let command = std::iter::once("versatile".to_owned())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
    let mut written = crate::study::write_rollout_figures(&config, &args.out, &results)?;
    written.extend(report::write_report(
        &args.out, &summary, &results, &command,
    )?);
    println!(
        "study finished in {:.0} s ({} policies, {} changes); peak memory {} MB",
        started.elapsed().as_secs_f64(),
        results.trials.len(),
        config.selected_changes()?.len(),
        crate::reproduce::peak_rss_kb().map_or_else(|| "?".into(), |k| (k / 1024).to_string())
    );
    for path in &written {
        println!("wrote {}", path.display());
    }
    if let Some(root) = &args.publish {
        let published = publish(&args.out, root, &written)?;
        println!("published {}", published.display());
    }
    Ok(())
}

/// Copies `DAMAGE.md` to `root/docs/` and its figures to `root/docs/figures/damage/`, with the
/// figure links rewritten to match.
fn publish(out: &std::path::Path, root: &std::path::Path, written: &[PathBuf]) -> Result<PathBuf> {
    let figures = root.join("docs").join("figures").join("damage");
    std::fs::create_dir_all(&figures).map_err(|e| versatile::Error::io(&figures, e))?;
    for path in written
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "svg"))
    {
        if let Some(name) = path.file_name() {
            std::fs::copy(path, figures.join(name)).map_err(|e| versatile::Error::io(path, e))?;
        }
    }
    let source = out.join("DAMAGE.md");
    let md = std::fs::read_to_string(&source).map_err(|e| versatile::Error::io(&source, e))?;
    let target = root.join("docs").join("DAMAGE.md");
    versatile::experiment::records::write_atomic(
        &target,
        md.replace("](figures/", "](figures/damage/").as_bytes(),
    )?;
    Ok(target)
}
