//! Property-based fuzzing of the reaching task's configuration: the default `ReachTaskConfig`
//! as JSON with random values replaced, keys removed or added, deserialised with serde and
//! handed to `ReachTask::new`. Properties: no panic, no hang (a watchdog aborts a case that runs
//! for more than [`CASE_TIME_LIMIT`]); a config is a typed error or a task whose initial policy,
//! sampled actions and one episode are finite (or a typed error).
//!
//! The default suite runs [`QUICK_CASES`] inputs; the long run:
//!
//! ```text
//! PROPTEST_CASES=100000 cargo test --release --test fuzz_reach_config -- --ignored --nocapture
//! ```

use std::sync::Mutex;
use std::time::{Duration, Instant};

#[path = "support/watchdog.rs"]
mod watchdog;

use nalgebra::DVector;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use versatile::task::{ReachTask, ReachTaskConfig, Task};

/// Inputs in the default suite (a few seconds in the test profile: each accepted config loads a
/// URDF and runs one episode).
const QUICK_CASES: u32 = 150;
/// A case that takes longer than this is a hang: the watchdog aborts the run, printing it.
const CASE_TIME_LIMIT: Duration = Duration::from_secs(60);

fn json_number() -> impl Strategy<Value = Value> {
    prop_oneof![
        4 => prop::sample::select(vec![
            json!(0), json!(-1), json!(1), json!(2), json!(3), json!(0.5), json!(-0.5),
            json!(100), json!(1e6), json!(1e9), json!(1e18), json!(u64::MAX), json!(i64::MIN),
            json!(1e308), json!(-1e308), json!(1e-308), json!(5e-324), json!(0.01), json!(0.001),
            json!(std::f64::consts::PI), json!(6.3), json!(-3.5), json!(1e-9), json!(50), json!(99),
        ]),
        2 => any::<f64>().prop_filter("finite", |x| x.is_finite()).prop_map(|x| json!(x)),
        2 => (-10.0..10.0f64).prop_map(|x| json!(x)),
        1 => (0u64..1000).prop_map(|x| json!(x)),
        1 => any::<u64>().prop_map(|x| json!(x)),
    ]
}

fn json_string() -> impl Strategy<Value = Value> {
    prop::sample::select(vec![
        "",
        "analytic",
        "rapier",
        "none",
        "linear",
        "quadratic",
        "constant",
        "x",
        "robots/planar_2link.urdf",
        "robots/planar_5link.urdf",
        "robots/planar_3link.urdf",
        "tests/data/ros_3link_continuous.urdf",
        "tests/data/rrbot_like.urdf",
        "tests/data/locked_wrist_3link.urdf",
        "tests/data/narrow_shoulder_3link.urdf",
        "/nonexistent/arm.urdf",
        "robots",
        "Cargo.toml",
    ])
    .prop_map(|s| json!(s))
}

/// A JSON value a user (or a broken script) might put anywhere.
fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        4 => json_number(),
        2 => json_string(),
        1 => any::<bool>().prop_map(|b| json!(b)),
        1 => Just(Value::Null),
    ];
    leaf.prop_recursive(2, 8, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            prop::collection::vec(("[a-z_]{1,8}", inner), 0..3)
                .prop_map(|kv| Value::Object(kv.into_iter().collect())),
        ]
    })
}

/// One edit of the config's JSON tree. `Replace` carries a value of each kind and uses the
/// one of the replaced node's kind unless `any_kind`, so that most edits get past serde.
#[derive(Debug, Clone)]
enum Edit {
    Replace {
        path: usize,
        number: Value,
        string: Value,
        other: Value,
        any_kind: bool,
    },
    Remove(usize),
    AddKey(usize, String, Value),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        12 => (any::<usize>(), json_number(), json_string(), json_value(), prop::bool::weighted(0.1))
            .prop_map(|(path, number, string, other, any_kind)| Edit::Replace {
                path,
                number,
                string,
                other,
                any_kind,
            }),
        1 => any::<usize>().prop_map(Edit::Remove),
        1 => (any::<usize>(), "[a-z_]{1,10}", json_value()).prop_map(|(p, k, v)| Edit::AddKey(p, k, v)),
    ]
}

/// Every node's path (object keys and array indices), root first.
fn paths(v: &Value, prefix: &mut Vec<Value>, out: &mut Vec<Vec<Value>>) {
    out.push(prefix.clone());
    match v {
        Value::Object(map) => {
            for (k, child) in map {
                prefix.push(json!(k));
                paths(child, prefix, out);
                prefix.pop();
            }
        }
        Value::Array(items) => {
            for (i, child) in items.iter().enumerate() {
                prefix.push(json!(i));
                paths(child, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

fn node<'a>(v: &'a mut Value, path: &[Value]) -> &'a mut Value {
    path.iter().fold(v, |v, seg| match seg {
        Value::String(k) => &mut v[k.as_str()],
        Value::Number(i) => &mut v[i.as_u64().unwrap_or(0) as usize],
        _ => v,
    })
}

fn apply(mut root: Value, edits: &[Edit]) -> Value {
    for e in edits {
        let mut all = Vec::new();
        paths(&root, &mut Vec::new(), &mut all);
        let pick = |p: usize| all[p % all.len()].clone();
        match e {
            Edit::Replace {
                path,
                number,
                string,
                other,
                any_kind,
            } => {
                let path = pick(*path);
                if path.is_empty() {
                    continue; // keep an object at the top
                }
                let target = node(&mut root, &path);
                *target = match target {
                    _ if *any_kind => other.clone(),
                    Value::Number(_) => number.clone(),
                    Value::String(_) => string.clone(),
                    _ => other.clone(),
                };
            }
            Edit::Remove(p) => {
                let path = pick(*p);
                let Some((last, parent)) = path.split_last() else {
                    continue;
                };
                match (node(&mut root, parent), last) {
                    (Value::Object(map), Value::String(k)) => {
                        map.remove(k);
                    }
                    (Value::Array(items), Value::Number(i)) => {
                        let i = i.as_u64().unwrap_or(0) as usize;
                        if i < items.len() {
                            items.remove(i);
                        }
                    }
                    _ => {}
                }
            }
            Edit::AddKey(p, k, v) => {
                if let Value::Object(map) = node(&mut root, &pick(*p)) {
                    map.insert(k.clone(), v.clone());
                }
            }
        }
    }
    root
}

/// What an accepted config promises: a finite initial policy and finite (or typed-error) episodes.
fn check_task(task: &ReachTask) -> Result<(), String> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let policy = task
        .initial_policy(2, &mut rng)
        .map_err(|e| e.to_string())?;
    let mut worker = task.worker().map_err(|e| e.to_string())?;
    for _ in 0..2 {
        let context = task.sample_context(&mut rng);
        if !context.iter().all(|x| x.is_finite()) {
            return Err(format!("context {context:?}"));
        }
        let (_, action) = policy.sample(context.as_slice(), &mut rng);
        if !action.iter().all(|x| x.is_finite()) {
            return Err("a sampled action is not finite".into());
        }
        for action in [action, DVector::zeros(task.action_dim())] {
            if let Ok(e) = task.evaluate(&mut worker, &context, &action) {
                if !(e.reward.is_finite() && e.terms.iter().all(|t| t.value.is_finite())) {
                    return Err(format!("non-finite evaluation {e:?}"));
                }
            }
        }
    }
    Ok(())
}

/// Runs `cases` inputs; the default suite's are the same every run (`deterministic`), the
/// long run draws new ones.
fn fuzz(cases: u32, deterministic: bool) {
    watchdog::start(CASE_TIME_LIMIT);
    let base = serde_json::to_value(ReachTaskConfig::default()).unwrap();
    let config = Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 500,
        ..Config::default()
    };
    let mut runner = if deterministic {
        TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
    } else {
        TestRunner::new(config)
    };
    let start = Instant::now();
    let outcomes = Mutex::new(std::collections::BTreeMap::<String, u64>::new());
    let result = runner.run(&prop::collection::vec(edit(), 1..4), |edits| {
        let value = apply(base.clone(), &edits);
        let text = value.to_string();
        watchdog::begin(text.clone());
        let outcome = match serde_json::from_value::<ReachTaskConfig>(value) {
            Err(_) => "serde error".to_owned(),
            Ok(config) => match ReachTask::new(config) {
                Err(e) => {
                    prop_assert!(!e.to_string().is_empty());
                    format!("{e:?}")
                        .chars()
                        .take_while(|c| c.is_alphanumeric())
                        .collect()
                }
                Ok(task) => {
                    check_task(&task).map_err(|reason| {
                        TestCaseError::fail(format!("accepted config misbehaves: {reason}\n{text}"))
                    })?;
                    "accepted".to_owned()
                }
            },
        };
        watchdog::end();
        *outcomes.lock().unwrap().entry(outcome).or_default() += 1;
        Ok(())
    });
    eprintln!(
        "fuzz_reach_config: {cases} cases in {:.1} s; outcomes {:?}",
        start.elapsed().as_secs_f64(),
        outcomes.into_inner().unwrap()
    );
    if let Err(e) = result {
        panic!("{e}");
    }
}

#[test]
fn reach_config_survives_generated_json() {
    fuzz(QUICK_CASES, true);
}

/// The long run; `PROPTEST_CASES` sets the count (default 100,000).
#[test]
#[ignore = "long fuzz run: PROPTEST_CASES=100000 cargo test --release --test fuzz_reach_config -- --ignored"]
fn reach_config_survives_many_generated_json_values() {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    fuzz(cases, false);
}
