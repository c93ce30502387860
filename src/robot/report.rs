//! Human- and machine-readable views of a chain, for `versatile robot PATH [--fk …] [--simulate …]`.

use std::fmt::Write as _;

use serde_json::json;

use super::model::PlanarChain;
use super::simulator::{make_simulator, Backend, SimConfig};
use crate::{Error, Result};

fn fmt_limit(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else if x > 0.0 {
        "inf".into()
    } else {
        "-inf".into()
    }
}

/// The parsed chain the way ROS's `check_urdf` prints a robot: the root, the joints in order
/// (type, axis, limits), the links with their masses, and what the loader merged or dropped.
#[must_use]
pub fn describe(chain: &PlanarChain) -> String {
    let mut s = String::new();
    let plane = chain.plane();
    let _ = writeln!(s, "robot name is: {}", chain.name());
    let _ = writeln!(
        s,
        "---------- Successfully parsed as a planar chain ({} DoF) ----------",
        chain.dof()
    );
    let _ = writeln!(
        s,
        "plane: normal {:?}, x axis {:?}, y axis {:?} (root frame)",
        plane.normal, plane.u, plane.v
    );
    let root = &chain.bodies()[0];
    let _ = writeln!(s, "root Link: {} (fixed base)", root.link);
    for (i, joint) in chain.joints().iter().enumerate() {
        let indent = "    ".repeat(i + 1);
        let _ = writeln!(
            s,
            "{indent}joint {}: {} `{}` {} -> {}, axis {}n, origin (x {:.6}, y {:.6}, yaw {:.6})",
            i + 1,
            joint.kind.urdf_name(),
            joint.name,
            joint.parent_link,
            joint.child_link,
            if joint.axis_sign > 0.0 { "+" } else { "-" },
            joint.origin.x,
            joint.origin.y,
            joint.origin.theta,
        );
        let l = &joint.limits;
        let _ = writeln!(
            s,
            "{indent}    limits [{}, {}] rad, effort {} N·m, velocity {} rad/s, damping {} N·m·s/rad",
            fmt_limit(l.lower),
            fmt_limit(l.upper),
            fmt_limit(l.effort),
            fmt_limit(l.velocity),
            joint.damping
        );
    }
    let _ = writeln!(s, "bodies:");
    for (i, body) in chain.bodies().iter().enumerate() {
        let m = &body.inertia;
        let merged = if body.merged_links.is_empty() {
            String::new()
        } else {
            format!(" (+ merged {})", body.merged_links.join(", "))
        };
        let _ = writeln!(
            s,
            "  {i}: {}{merged}: mass {} kg, com ({:.6}, {:.6}), I_n {:.6} kg·m²{}",
            body.link,
            m.mass,
            m.com[0],
            m.com[1],
            m.inertia,
            if i == 0 { " [fixed]" } else { "" }
        );
    }
    let _ = writeln!(s, "tip frame: {}", chain.tip_frame().name);
    for note in chain.notes() {
        let _ = writeln!(s, "note: {note}");
    }
    s
}

/// Forward kinematics of every link frame at `q`, in plane coordinates:
/// `{"frames": [{"name": LINK, "x": …, "y": …, "theta": …}, …], "tip": NAME}`.
///
/// # Errors
/// [`Error::ShapeMismatch`] if `q` does not have one entry per DoF,
/// [`Error::InvalidParameter`] if an angle is not finite (JSON would print it as `null`).
pub fn fk_json(chain: &PlanarChain, q: &[f64]) -> Result<serde_json::Value> {
    finite("q", q)?;
    let frames: Vec<serde_json::Value> = chain
        .frame_poses(q)?
        .into_iter()
        .map(|f| json!({"name": f.name, "x": f.pose.x, "y": f.pose.y, "theta": f.pose.theta}))
        .collect();
    Ok(json!({"frames": frames, "tip": chain.tip_frame().name}))
}

/// The most steps [`write_simulation_csv`] runs: 10 million. Our choice, because that is already
/// 0.2–0.7 GB of CSV for a 3-DoF arm, ~6 s on the analytic backend and ~90 s on rapier
/// (measured, release build), while a typo such as `--dt 1e-9` (1e18 steps) would otherwise run
/// for ever before the user learns why.
pub const MAX_SIMULATION_STEPS: u64 = 10_000_000;

/// `Err` unless every entry of `values` is finite.
fn finite(name: &'static str, values: &[f64]) -> Result<()> {
    if values.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::invalid(
            name,
            format!("{values:?}"),
            "every entry must be finite",
        ))
    }
}

/// A passive simulation (zero torque, URDF damping) from rest at `q0`, as CSV `t,q1,…,qn`
/// (joint coordinates as the URDF defines them), one row per step including t = 0, written to
/// `out` as the steps are computed. Returns the number of steps.
///
/// # Errors
/// [`Error::ShapeMismatch`] for a wrong `q0`; [`Error::InvalidParameter`] for a non-finite
/// `q0` or gravity, a non-positive or non-finite `dt`, a negative or non-finite `seconds`, or
/// more than [`MAX_SIMULATION_STEPS`] steps (checked before anything runs);
/// [`Error::Io`] if writing fails; [`Error::Simulation`] if a step fails.
pub fn write_simulation_csv(
    chain: &PlanarChain,
    q0: &[f64],
    gravity_world: [f64; 3],
    dt: f64,
    seconds: f64,
    backend: Backend,
    out: &mut dyn std::io::Write,
) -> Result<u64> {
    if !(seconds.is_finite() && seconds >= 0.0) {
        return Err(Error::InvalidParameter {
            name: "seconds",
            value: seconds.to_string(),
            reason: "must be finite and non-negative".into(),
        });
    }
    finite("q0", q0)?;
    let config = SimConfig::default()
        .with_backend(backend)
        .with_dt(dt)
        .with_gravity(gravity_world);
    config.validate()?;
    let steps = (seconds / dt).round();
    if steps > MAX_SIMULATION_STEPS as f64 {
        return Err(Error::invalid(
            "seconds",
            seconds,
            format!(
                "{seconds} s at dt = {dt} s is {steps:e} steps, more than the limit of \
                 {MAX_SIMULATION_STEPS} (hundreds of MB of CSV): simulate less or use a larger dt"
            ),
        ));
    }
    let steps = steps as u64;
    let mut sim = make_simulator(chain, &config)?;
    sim.reset(q0, &vec![0.0; chain.dof()])?;
    let io = |e: std::io::Error| Error::io("simulation CSV output", e);
    let mut header = String::from("t");
    for i in 1..=chain.dof() {
        let _ = write!(header, ",q{i}");
    }
    writeln!(out, "{header}").map_err(io)?;
    let mut row = String::new();
    for k in 0..=steps {
        if k > 0 {
            sim.step_passive()?;
        }
        row.clear();
        let _ = write!(row, "{}", k as f64 * dt);
        for x in sim.q() {
            let _ = write!(row, ",{x}");
        }
        writeln!(out, "{row}").map_err(io)?;
    }
    out.flush().map_err(io)?;
    Ok(steps)
}

/// [`write_simulation_csv`] into a string.
///
/// # Errors
/// As [`write_simulation_csv`].
pub fn simulate_csv(
    chain: &PlanarChain,
    q0: &[f64],
    gravity_world: [f64; 3],
    dt: f64,
    seconds: f64,
    backend: Backend,
) -> Result<String> {
    let mut out = Vec::new();
    write_simulation_csv(chain, q0, gravity_world, dt, seconds, backend, &mut out)?;
    String::from_utf8(out).map_err(|e| Error::Serialization {
        what: "simulation CSV".into(),
        reason: e.to_string(),
    })
}
