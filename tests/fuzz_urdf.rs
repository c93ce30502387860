//! Property-based fuzzing of the URDF loader: generated planar chains with perturbed numbers
//! (nan, inf, huge, negative, garbage), dropped attributes and elements, shuffled, truncated and
//! mutated XML. Properties: no panic, no hang (a watchdog aborts a case that runs for more than
//! [`CASE_TIME_LIMIT`]), and every accepted model is finite — poses, inertias, limits, FK at
//! random angles, its description and FK JSON, and a short analytic simulation.
//!
//! The default suite runs [`QUICK_CASES`] inputs. The long run (≥ 1e6 inputs):
//!
//! ```text
//! PROPTEST_CASES=1000000 cargo test --release --test fuzz_urdf -- --ignored --nocapture
//! ```

use std::sync::Mutex;
use std::time::{Duration, Instant};

#[path = "support/watchdog.rs"]
mod watchdog;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use versatile::robot::{
    describe, fk_json, AnalyticArm, ArmPhysics, ArmSimulator, Backend, JointReference, PlanarChain,
    SimConfig,
};

/// Inputs per property in the default suite (about a second in the test profile).
const QUICK_CASES: u32 = 400;
/// A case that takes longer than this is a hang: the watchdog aborts the run, printing it.
const CASE_TIME_LIMIT: Duration = Duration::from_secs(20);

/// A number as a typo, a placeholder or a broken generator might write it.
fn weird_number() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => prop::sample::select(vec![
            "nan", "NaN", "inf", "-inf", "infinity", "1e300", "-1e300", "1e308", "1e7", "-1e7",
            "1e6", "-1e6", "999999.9", "1e-300", "5e-324", "0", "-0", "", " ", "abc", "1,5",
            "0x10", "1e", "--1", "+1", ".5", "1.", "3.14e-2", "-1", "-0.5",
        ])
        .prop_map(String::from),
        1 => any::<f64>().prop_map(|x| format!("{x:e}")),
    ]
}

/// A number in `sane` as an author writes it, now and then a weird one.
fn num(sane: std::ops::Range<f64>) -> impl Strategy<Value = String> {
    prop_oneof![
        80 => sane.prop_map(|x| format!("{x}")),
        1 => weird_number(),
    ]
}

/// Any plausible number, or a weird one.
fn number() -> impl Strategy<Value = String> {
    num(-2.0..2.0)
}

/// Three numbers, sometimes two or four.
fn triple() -> impl Strategy<Value = String> {
    prop_oneof![
        400 => (number(), number(), number()).prop_map(|(a, b, c)| format!("{a} {b} {c}")),
        1 => (number(), number()).prop_map(|(a, b)| format!("{a} {b}")),
        1 => prop::collection::vec(number(), 4).prop_map(|v| v.join(" ")),
    ]
}

/// An attribute, dropped now and then.
fn attr(name: &'static str, value: impl Strategy<Value = String>) -> impl Strategy<Value = String> {
    prop_oneof![
        200 => value.prop_map(move |v| format!(r#" {name}="{v}""#)),
        1 => Just(String::new()),
    ]
}

fn optional(element: impl Strategy<Value = String>, weight: u32) -> impl Strategy<Value = String> {
    prop_oneof![weight => element, 1 => Just(String::new())]
}

fn link(name: String) -> impl Strategy<Value = String> {
    let inertia = (
        num(0.01..0.5),
        num(-0.001..0.001),
        num(-0.001..0.001),
        num(0.01..0.5),
        num(-0.001..0.001),
        num(0.01..0.5),
    )
        .prop_map(|(a, b, c, d, e, f)| {
            format!(r#"<inertia ixx="{a}" ixy="{b}" ixz="{c}" iyy="{d}" iyz="{e}" izz="{f}"/>"#)
        });
    let inertial = (
        attr("xyz", triple()),
        attr("rpy", triple()),
        attr("value", num(0.05..3.0)),
        inertia,
    )
        .prop_map(|(xyz, rpy, mass, inertia)| {
            format!(r#"<inertial><origin{xyz}{rpy}/><mass{mass}/>{inertia}</inertial>"#)
        });
    optional(inertial, 15)
        .prop_map(move |inertial| format!(r#"<link name="{name}">{inertial}</link>"#))
}

fn joint(
    name: String,
    parent: String,
    child: String,
    axis: &'static str,
) -> impl Strategy<Value = String> {
    let kind = prop_oneof![
        10 => Just("revolute"),
        10 => Just("continuous"),
        1 => prop::sample::select(vec!["fixed", "prismatic", "floating", "planar", "hinge", ""]),
    ];
    // A turn about the common axis keeps the plane; any other rotation tilts it.
    let about_axis = match axis {
        "0 1 0" => "0 {} 0",
        "1 0 0" => "{} 0 0",
        _ => "0 0 {}",
    };
    let axis = prop_oneof![
        80 => Just(axis.to_owned()),
        1 => triple(),
    ]
    .prop_map(|xyz| format!(r#"<axis xyz="{xyz}"/>"#));
    let yaw = prop_oneof![
        80 => number().prop_map(move |a| about_axis.replace("{}", &a)),
        1 => triple(),
    ];
    let origin = (attr("xyz", triple()), attr("rpy", yaw))
        .prop_map(|(xyz, rpy)| format!("<origin{xyz}{rpy}/>"));
    let limit = (
        attr("lower", num(-4.0..0.0)),
        attr("upper", num(0.0..4.0)),
        attr("effort", num(0.0..1000.0)),
        attr("velocity", num(0.0..100.0)),
    )
        .prop_map(|(l, u, e, v)| format!("<limit{l}{u}{e}{v}/>"));
    let dynamics = (
        attr("damping", num(0.0..2.0)),
        attr("friction", num(0.0..1.0)),
    )
        .prop_map(|(d, f)| format!("<dynamics{d}{f}/>"));
    let mimic =
        prop_oneof![80 => Just(String::new()), 1 => Just(r#"<mimic joint="j0"/>"#.to_owned())];
    (
        kind,
        optional(origin, 20),
        optional(axis, 40),
        optional(limit, 20),
        optional(dynamics, 1),
        mimic,
    )
        .prop_map(move |(kind, origin, axis, limit, dynamics, mimic)| {
            format!(
                r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>{origin}{axis}{limit}{dynamics}{mimic}</joint>"#
            )
        })
}

/// A planar chain of 1–4 joints (plus, sometimes, a fixed tip), its elements shuffled now and then.
fn chain_text() -> impl Strategy<Value = String> {
    (1usize..=4, prop::sample::select(vec!["0 0 1", "0 0 -1", "0 1 0", "1 0 0"]), any::<bool>())
        .prop_flat_map(|(n, axis, shuffle)| {
            let mut elements: Vec<BoxedStrategy<String>> = vec![link("base".into()).boxed()];
            for i in 0..n {
                let parent = if i == 0 { "base".to_owned() } else { format!("l{i}") };
                elements.push(joint(format!("j{i}"), parent, format!("l{}", i + 1), axis).boxed());
                elements.push(link(format!("l{}", i + 1)).boxed());
            }
            (elements, Just(shuffle), Just(n))
        })
        .prop_flat_map(|(elements, shuffle, n)| {
            let order: Vec<usize> = (0..elements.len()).collect();
            let order = if shuffle {
                Just(order).prop_shuffle().boxed()
            } else {
                Just(order).boxed()
            };
            (Just(elements), order, Just(n))
        })
        .prop_map(|(elements, order, n)| {
            let mut out = String::from("<?xml version=\"1.0\"?>\n<robot name=\"fuzz\">\n");
            for i in order {
                out.push_str(&elements[i]);
                out.push('\n');
            }
            if n % 2 == 0 {
                out.push_str(&format!(
                    "<joint name=\"tip_joint\" type=\"fixed\"><parent link=\"l{n}\"/><child link=\"tip\"/><origin xyz=\"1 0 0\"/></joint>\n<link name=\"tip\"/>\n"
                ));
            }
            out.push_str("</robot>\n");
            out
        })
}

/// A text mutation: none, truncation, a deleted range, a duplicated line, swapped lines, an
/// inserted fragment.
#[derive(Debug, Clone)]
enum Mutation {
    None,
    Truncate(f64),
    Delete(f64, usize),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    Insert(f64, &'static str),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        20 => Just(Mutation::None),
        1 => (0.0..1.0f64).prop_map(Mutation::Truncate),
        1 => (0.0..1.0f64, 1usize..40).prop_map(|(a, n)| Mutation::Delete(a, n)),
        1 => any::<usize>().prop_map(Mutation::DuplicateLine),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        1 => (0.0..1.0f64, prop::sample::select(vec![
            "<", ">", "\"", "&", "&amp;", "<!--", "-->", "<![CDATA[", "]]>", "</robot>", "<robot>",
            "<link name=\"l1\"/>", "<joint>", "<xacro:if value=\"1\">", "${x}", "\u{0}", "é",
            "\u{feff}", "<?xml?>", "<!DOCTYPE robot>", " name=\"x\"", "<limit/>",
        ])).prop_map(|(a, s)| Mutation::Insert(a, s)),
    ]
}

fn at(text: &str, fraction: f64) -> usize {
    let mut i = ((text.len() as f64) * fraction) as usize;
    while i > 0 && !text.is_char_boundary(i) {
        i -= 1;
    }
    i.min(text.len())
}

fn mutate(text: String, m: &Mutation) -> String {
    let lines: Vec<&str> = text.lines().collect();
    match *m {
        Mutation::None => text,
        Mutation::Truncate(f) => text[..at(&text, f)].to_owned(),
        Mutation::Delete(f, n) => {
            let a = at(&text, f);
            let mut b = (a + n).min(text.len());
            while !text.is_char_boundary(b) {
                b -= 1;
            }
            format!("{}{}", &text[..a], &text[b..])
        }
        Mutation::DuplicateLine(i) => {
            let i = i % lines.len();
            let mut v = lines.clone();
            v.insert(i, lines[i]);
            v.join("\n")
        }
        Mutation::SwapLines(i, j) => {
            let mut v = lines.clone();
            let (i, j) = (i % v.len(), j % v.len());
            v.swap(i, j);
            v.join("\n")
        }
        Mutation::Insert(f, s) => {
            let a = at(&text, f);
            format!("{}{s}{}", &text[..a], &text[a..])
        }
    }
}

fn finite(x: f64) -> bool {
    x.is_finite()
}

/// Everything an accepted chain promises: finite numbers everywhere and a simulation that runs.
fn check_accepted(chain: &PlanarChain, angles: &[f64]) -> Result<(), String> {
    for body in chain.bodies() {
        let m = &body.inertia;
        if !(finite(m.mass)
            && m.mass >= 0.0
            && m.com.iter().all(|c| finite(*c))
            && finite(m.inertia)
            && m.inertia >= 0.0)
        {
            return Err(format!("body {}: {m:?}", body.link));
        }
    }
    for joint in chain.joints() {
        let (o, l) = (&joint.origin, &joint.limits);
        if !(finite(o.x) && finite(o.y) && finite(o.theta)) {
            return Err(format!("joint {} origin {o:?}", joint.name));
        }
        if l.lower.is_nan() || l.upper.is_nan() || l.lower > l.upper {
            return Err(format!("joint {} limits {l:?}", joint.name));
        }
        if !(l.effort > 0.0 && l.velocity > 0.0) {
            return Err(format!("joint {} effort/velocity {l:?}", joint.name));
        }
        if !(finite(joint.damping) && joint.damping >= 0.0 && joint.axis_sign.abs() == 1.0) {
            return Err(format!(
                "joint {}: damping {} sign {}",
                joint.name, joint.damping, joint.axis_sign
            ));
        }
    }
    for frame in chain.frames() {
        let p = &frame.pose;
        if !(finite(p.x) && finite(p.y) && finite(p.theta)) {
            return Err(format!("frame {} pose {p:?}", frame.name));
        }
    }
    let q: Vec<f64> = angles.iter().cycle().take(chain.dof()).copied().collect();
    let poses = chain.frame_poses(&q).map_err(|e| e.to_string())?;
    if poses
        .iter()
        .any(|f| !(finite(f.pose.x) && finite(f.pose.y) && finite(f.pose.theta)))
    {
        return Err(format!("FK at {q:?}: {poses:?}"));
    }
    let json = fk_json(chain, &q).map_err(|e| e.to_string())?.to_string();
    if json.contains("null") {
        return Err(format!("FK JSON has null: {json}"));
    }
    let _ = describe(chain);
    // A short analytic simulation under gravity: passive swing, then tracking the angles.
    let gravity = [0.0, -9.81, -9.81];
    let config = SimConfig::default()
        .with_backend(Backend::Analytic)
        .with_gravity(gravity);
    let mut sim = AnalyticArm::new(chain, &config).map_err(|e| e.to_string())?;
    let start: Vec<f64> = q
        .iter()
        .zip(chain.joints())
        .map(|(x, j)| x.clamp(j.limits.lower, j.limits.upper))
        .collect();
    let zeros = vec![0.0; chain.dof()];
    sim.reset(&start, &zeros).map_err(|e| e.to_string())?;
    for k in 0..40 {
        if k < 20 {
            sim.step_passive()
        } else {
            sim.step_tracking(&JointReference::new(&q, &zeros, &zeros))
        }
        .map_err(|e| format!("step {k}: {e}"))?;
        if sim.q().iter().chain(sim.qd()).any(|x| !x.is_finite()) {
            return Err(format!("step {k}: state {:?} {:?}", sim.q(), sim.qd()));
        }
    }
    Ok(())
}

/// One fuzz case: load, and check whatever loads. Returns the outcome: the error variant, or
/// `accepted`.
fn run_case(text: &str, angles: &[f64]) -> Result<String, TestCaseError> {
    watchdog::begin(text.to_owned());
    let result = match PlanarChain::from_urdf_str(text) {
        Err(e) => {
            // A typed error with a message, never an empty one.
            prop_assert!(!e.to_string().is_empty());
            Ok(format!("{e:?}")
                .chars()
                .take_while(|c| c.is_alphanumeric())
                .collect())
        }
        Ok(chain) => check_accepted(&chain, angles)
            .map(|()| "accepted".to_owned())
            .map_err(|reason| {
                TestCaseError::fail(format!("accepted model is not sound: {reason}\n{text}"))
            }),
    };
    watchdog::end();
    result
}

/// Runs `cases` inputs; the default suite's are the same every run (`deterministic`), the
/// long run draws new ones.
fn fuzz(cases: u32, deterministic: bool) {
    watchdog::start(CASE_TIME_LIMIT);
    let config = Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 2000,
        ..Config::default()
    };
    let mut runner = if deterministic {
        TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
    } else {
        TestRunner::new(config)
    };
    let strategy = (
        chain_text(),
        mutation(),
        prop::collection::vec(-10.0..10.0f64, 1..5),
    );
    let start = Instant::now();
    // Outcomes by error variant ("accepted" for a loaded chain), to see what the inputs exercise.
    let outcomes = Mutex::new(std::collections::BTreeMap::<String, u64>::new());
    let result = runner.run(&strategy, |(text, m, angles)| {
        let outcome = run_case(&mutate(text, &m), &angles)?;
        *outcomes.lock().unwrap().entry(outcome).or_default() += 1;
        Ok(())
    });
    eprintln!(
        "fuzz_urdf: {cases} cases in {:.1} s; outcomes {:?}",
        start.elapsed().as_secs_f64(),
        outcomes.into_inner().unwrap()
    );
    if let Err(e) = result {
        panic!("{e}");
    }
}

#[test]
fn urdf_loader_survives_generated_inputs() {
    fuzz(QUICK_CASES, true);
}

/// The long run; `PROPTEST_CASES` sets the count (default 1,000,000).
#[test]
#[ignore = "long fuzz run: PROPTEST_CASES=1000000 cargo test --release --test fuzz_urdf -- --ignored"]
fn urdf_loader_survives_a_million_generated_inputs() {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    fuzz(cases, false);
}
