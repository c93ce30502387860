use versatile::experiment::{run_trial, NoObserver, RunConfig};
use versatile::learner::Algorithm;
use versatile::task::{GaussianTask, GaussianTaskConfig};
fn main() {
    let task = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
    let algo = std::env::args().nth(1).unwrap_or("lhireps-em".into());
    let config = RunConfig {
        algorithm: Algorithm::from_label(&algo).unwrap(),
        trials: 1,
        iterations: 70,
        ..RunConfig::default()
    };
    match run_trial(&task, &config, 0, &NoObserver) {
        Ok(r) => {
            for row in &r.rows {
                println!("{} best {:.3} act {} div {:.3} klw {:.3} klp {:.3} kappa {:.3} eta {:.3} xi {:.3} geta {:.3} gbeta {:.3} gkl {:.3} gH {:.3} warn {} {}", row.iteration, row.best_option_reward, row.active_options, row.diversity, row.kl_weights, row.kl_policy, row.kappa, row.eta, row.xi, row.gating_eta, row.gating_beta, row.gating_kl, row.gating_entropy, row.warnings, row.at_bound)
            }
        }
        Err(e) => println!("error {e}"),
    }
}
