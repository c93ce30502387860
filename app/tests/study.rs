//! `versatile study damage` on a tiny study: every record is there, selection never spends more
//! than its budget, a finished study resumes without running, and other settings are refused.

use std::path::Path;

use versatile_app::study::{changes::changes, report, run_study, StudyConfig, LEARNERS};

fn tiny() -> StudyConfig {
    StudyConfig {
        trials: 2,
        oracle_trials: 2,
        iterations: 3,
        samples: 40,
        budget: 3,
        finetune_iterations: 1,
        finetune_samples: 20,
        eval_episodes: 3,
        urdf: Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .join("robots/planar_3link.urdf"),
        ..StudyConfig::default()
    }
}

#[test]
fn a_tiny_study_runs_resumes_and_reports() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("study");
    let config = tiny();
    let results = run_study(&config, &out, false, false).expect("study");
    assert_eq!(results.trials.len(), LEARNERS.len() * config.trials);
    let n_changes = changes().len();
    for t in &results.trials {
        assert_eq!(t.changes.len(), n_changes, "{}", t.learner);
        for c in &t.changes {
            assert!(
                c.episodes_used <= config.budget,
                "{} {}: {}",
                t.learner,
                c.change,
                c.episodes_used
            );
            assert_eq!(c.selection_curve.len(), c.episodes_used);
            assert_eq!(c.finetune_curve.len(), config.finetune_iterations);
            assert!(c.reward_selected.is_finite() && c.reward_selected <= 0.0);
        }
    }
    // 10 damages with one oracle each, 3 task changes with one per step-50 point.
    assert_eq!(results.oracles.len(), 10 + 3 * 3);
    for damage in changes().iter().filter(|c| !c.per_variant()) {
        let urdf = out.join("robots").join(format!("{}.urdf", damage.name));
        versatile::robot::PlanarChain::from_urdf_file(&urdf).expect("the damaged arm loads");
    }
    let summary = report::summarise(&config, &results);
    let written = report::write_report(&out, &summary, &results, "test").expect("report");
    let md = std::fs::read_to_string(out.join("DAMAGE.md")).expect("DAMAGE.md");
    for change in changes() {
        assert!(
            md.contains(&format!("### {}", change.name)),
            "{}",
            change.name
        );
    }
    assert!(written.iter().any(|p| p.ends_with("recovery.svg")));

    // Resuming a finished study runs nothing and gives the same records.
    let again = run_study(&config, &out, true, false).expect("resume");
    assert_eq!(again.trials, results.trials);
    assert_eq!(again.oracles, results.oracles);
    // Without --resume, or with other settings, the directory is refused.
    let err = run_study(&config, &out, false, false).unwrap_err();
    assert!(err.to_string().contains("--resume"), "{err}");
    let other = StudyConfig {
        budget: 4,
        ..config
    };
    let err = run_study(&other, &out, true, false).unwrap_err();
    assert!(err.to_string().contains("budget"), "{err}");
}

#[test]
fn an_unknown_change_is_refused_with_the_names() {
    let config = StudyConfig {
        changes: vec!["stuck-elbow+0.5".into(), "broken-everything".into()],
        ..tiny()
    };
    let err = config.validate().unwrap_err().to_string();
    assert!(
        err.contains("broken-everything") && err.contains("stuck-wrist-0.5"),
        "{err}"
    );
    let config = StudyConfig {
        changes: vec!["obstacle".into(), "payload".into()],
        ..tiny()
    };
    let names: Vec<_> = config
        .selected_changes()
        .unwrap()
        .iter()
        .map(|c| c.name)
        .collect();
    assert_eq!(
        names,
        ["payload", "obstacle"],
        "report order, not the order typed"
    );
}
