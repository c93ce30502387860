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
/// [`Error::DimensionMismatch`] if `q` does not have one entry per DoF.
pub fn fk_json(chain: &PlanarChain, q: &[f64]) -> Result<serde_json::Value> {
    let frames: Vec<serde_json::Value> = chain
        .frame_poses(q)?
        .into_iter()
        .map(|f| json!({"name": f.name, "x": f.pose.x, "y": f.pose.y, "theta": f.pose.theta}))
        .collect();
    Ok(json!({"frames": frames, "tip": chain.tip_frame().name}))
}

/// A passive simulation (zero torque, URDF damping) from rest at `q0`, as CSV `t,q1,…,qn`
/// (joint coordinates as the URDF defines them), one row per step including t = 0.
///
/// # Errors
/// [`Error::DimensionMismatch`] for a wrong `q0`, [`Error::InvalidParameter`] for a
/// non-positive `dt` or a negative `seconds`.
pub fn simulate_csv(
    chain: &PlanarChain,
    q0: &[f64],
    gravity_world: [f64; 3],
    dt: f64,
    seconds: f64,
    backend: Backend,
) -> Result<String> {
    if !(seconds.is_finite() && seconds >= 0.0) {
        return Err(Error::InvalidParameter {
            name: "seconds",
            value: seconds.to_string(),
            reason: "must be finite and non-negative".into(),
        });
    }
    let config = SimConfig::default()
        .with_backend(backend)
        .with_dt(dt)
        .with_gravity(gravity_world);
    let mut sim = make_simulator(chain, &config)?;
    sim.reset(q0, &vec![0.0; chain.dof()])?;
    let steps = (seconds / dt).round() as usize;
    let mut out = String::from("t");
    for i in 1..=chain.dof() {
        let _ = write!(out, ",q{i}");
    }
    out.push('\n');
    let row = |k: usize, q: &[f64], out: &mut String| {
        let _ = write!(out, "{}", k as f64 * dt);
        for x in q {
            let _ = write!(out, ",{x}");
        }
        out.push('\n');
    };
    row(0, sim.q(), &mut out);
    for k in 1..=steps {
        sim.step_passive()?;
        row(k, sim.q(), &mut out);
    }
    Ok(out)
}
