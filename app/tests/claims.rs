//! The claims table's verdicts on few trials and on ties.

use std::path::Path;

use versatile_app::claim_specs::Metric;
use versatile_app::claims::{
    gaussian_claims, reach_claims, Claim, Verdict, GAUSSIAN_CLAIMS, LOOP_COLUMNS_READ, REACH_CLAIMS,
};
use versatile_app::reproduce::{reproduce, GridTask, ReproduceConfig};
use versatile_app::results::{load_cells, CellData};

fn grid(out: &Path, tasks: Vec<GridTask>, trials: usize) -> Vec<CellData> {
    reproduce(&ReproduceConfig {
        tasks,
        trials,
        iterations: Some(3),
        samples: 50,
        out: out.to_path_buf(),
        urdf: Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .join("robots/planar_3link.urdf"),
        progress: false,
        command: "test".into(),
        ..ReproduceConfig::default()
    })
    .expect("tiny grid");
    load_cells(out).expect("cells")
}

fn claim<'a>(claims: &'a [Claim], figure: &str, criterion_start: &str) -> &'a Claim {
    claims
        .iter()
        .find(|c| c.figure == figure && c.criterion.starts_with(criterion_start))
        .unwrap_or_else(|| panic!("no claim {figure} {criterion_start}"))
}

/// Sets the final diversity of every trial of HiREPS with K options.
fn set_final_diversity(cells: &mut [CellData], k: usize, values: &[f64]) {
    let cell = cells
        .iter_mut()
        .find(|c| c.task == "gaussian" && c.algo == "hireps" && c.options == k)
        .expect("cell");
    let last = cell.config.iterations - 1;
    for row in cell.rows.iter_mut().filter(|r| r.iteration == last) {
        let diversity = row
            .task_metrics
            .iter_mut()
            .find(|(name, _)| name == "diversity")
            .expect("the Gaussian Task's diversity column");
        diversity.1 = values[row.trial];
    }
}

#[test]
fn with_one_trial_spread_and_frequency_claims_are_not_applicable() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let cells = grid(tmp.path(), vec![GridTask::Gaussian, GridTask::Reach], 1);
    every_spec_metric_is_in_the_results(&cells);
    let reach = reach_claims(&cells);
    let std = claim(&reach, "5.14", "leave-one-out diversity std");
    assert_eq!(std.verdict, Verdict::TooFewTrials, "{std:?}");
    let loo = claim(&reach, "5.14", "leave-one-out diversity: HiREPS");
    assert_eq!(loo.verdict, Verdict::TooFewTrials, "{loo:?}");
    let gaussian = gaussian_claims(&cells);
    let often = claim(&gaussian, "5.8", "K=10, final reward ≥ 0.9 counts as found");
    assert_eq!(often.verdict, Verdict::TooFewTrials, "{often:?}");
    // Criteria on means and levels are still judged.
    let best = claim(&gaussian, "5.4", "final best-option");
    assert_ne!(best.verdict, Verdict::TooFewTrials);
    // An iteration the run does not have shows no number.
    let active = claim(&gaussian, "5.2", "HiREPS K=10");
    assert_eq!(active.verdict, Verdict::NotRun);
    assert!(!active.ours.contains("NaN"), "{}", active.ours);
}

/// Every spec's metric is in the results a grid writes: a `metrics.csv` column of every
/// configuration, or a final metric of its `summary.json` (so a renamed task metric fails here).
fn every_spec_metric_is_in_the_results(cells: &[CellData]) {
    for (task, specs) in [("gaussian", GAUSSIAN_CLAIMS), ("reach", REACH_CLAIMS)] {
        for spec in specs {
            for cell in cells.iter().filter(|c| c.task == task) {
                let present = match spec.metric {
                    Metric::Column(name) => {
                        LOOP_COLUMNS_READ.contains(&name)
                            || cell.rows.iter().all(|r| r.task_metric(name).is_some())
                    }
                    Metric::Final(name) => cell.summary.final_metrics.contains_key(name),
                };
                assert!(
                    present,
                    "{}: {:?} not in {}",
                    spec.id,
                    spec.metric,
                    cell.dir.display()
                );
            }
        }
    }
}

#[test]
fn a_tie_or_a_difference_within_noise_is_no_support() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let mut cells = grid(tmp.path(), vec![GridTask::Gaussian], 2);
    let most_diverse = |cells: &[CellData]| {
        claim(
            &gaussian_claims(cells),
            "5.9",
            "final HiREPS diversity: K=20",
        )
        .verdict
    };
    for k in [5, 10, 20] {
        set_final_diversity(&mut cells, k, &[0.170, 0.170]);
    }
    assert_eq!(
        most_diverse(&cells),
        Verdict::WithinNoise,
        "three equal values"
    );
    // 0.05 above, with a standard error of the difference of 0.14.
    for k in [5, 10] {
        set_final_diversity(&mut cells, k, &[0.1, 0.3]);
    }
    set_final_diversity(&mut cells, 20, &[0.15, 0.35]);
    assert_eq!(most_diverse(&cells), Verdict::WithinNoise, "within noise");
    set_final_diversity(&mut cells, 20, &[0.9, 0.92]);
    assert_eq!(most_diverse(&cells), Verdict::Reproduced);
    set_final_diversity(&mut cells, 20, &[-0.9, -0.92]);
    assert_eq!(most_diverse(&cells), Verdict::NotReproduced);
}

#[test]
fn effective_sample_criteria_scale_with_the_samples_of_the_run() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let mut cells = grid(tmp.path(), vec![GridTask::Reach], 1);
    // 50 new + 50 reused samples per update: the thesis's "below 2000" (for 1000) is 200 here.
    for cell in &mut cells {
        let mut row = cell.rows[0].clone();
        row.iteration = 40;
        row.effective_samples = 250;
        cell.rows.push(row);
    }
    let claims = reach_claims(&cells);
    let c = claim(&claims, "5.17", "summed effective samples");
    assert_eq!(c.verdict, Verdict::NotReproduced, "{c:?}");
    assert!(c.ours.contains("2N = 200"), "{}", c.ours);
    for cell in &mut cells {
        if let Some(row) = cell.rows.last_mut() {
            row.effective_samples = 150;
        }
    }
    let claims = reach_claims(&cells);
    let c = claim(&claims, "5.17", "summed effective samples");
    assert_eq!(c.verdict, Verdict::Reproduced, "{c:?}");
}
