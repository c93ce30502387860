//! The damages of [`super::damage`] that change a link: scale-link and payload (the mass
//! properties and geometry arithmetic, in the link frame, 3-D).

use nalgebra::{Matrix3, Vector3};

use super::model::Plane;
use super::urdf::{rotation, v3};
use super::urdf_geometry::geometry_end;

/// Geometry whose axis is within this angle (cosine of 5°) of the link direction counts as
/// lying along the link. Our choice, because ROS files write π/2 as 1.57 (0.05° off) and a
/// deliberately slanted part is off by far more.
const ALONG_COS: f64 = 0.996_194_698_091_745_5;

/// Below this (m) a point counts as lying at the link origin: it gives no direction.
const AT_ORIGIN: f64 = 1e-12;

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn unit(p: [f64; 3]) -> Option<Vector3<f64>> {
    let v = v3(p);
    let n = v.norm();
    (n > AT_ORIGIN).then(|| v / n)
}

/// The direction of link `i` in its frame: towards its farthest child joint origin, else its
/// centre of mass, else the far end of its geometry; `None` if all of them sit at the origin.
fn link_direction(robot: &urdf_rs::Robot, i: usize, plane: &Plane) -> Option<Vector3<f64>> {
    let link = &robot.links[i];
    let mut farthest: Option<[f64; 3]> = None;
    for joint in robot.joints.iter().filter(|j| j.parent.link == link.name) {
        let p = joint.origin.xyz.0;
        if farthest.is_none_or(|f| v3(p).norm() > v3(f).norm()) {
            farthest = Some(p);
        }
    }
    farthest
        .and_then(unit)
        .or_else(|| unit(link.inertial.origin.xyz.0))
        .or_else(|| geometry_end(link, plane).and_then(|e| unit(e.point)))
}

/// Scales one shape's extent along `direction` by `f`; says what it scaled, or `None`.
fn scale_shape(
    origin: &urdf_rs::Pose,
    geometry: &mut urdf_rs::Geometry,
    direction: Option<Vector3<f64>>,
    f: f64,
) -> Option<String> {
    use urdf_rs::Geometry as G;
    let d = direction?;
    let r = rotation(origin.rpy.0);
    let along = |k: usize| (r * Vector3::ith(k, 1.0)).dot(&d).abs() >= ALONG_COS;
    const AXES: [&str; 3] = ["x", "y", "z"];
    match geometry {
        G::Cylinder { length, .. } | G::Capsule { length, .. } if along(2) => {
            *length *= f;
            Some("length".into())
        }
        G::Box { size } => {
            let k = (0..3).find(|&k| along(k))?;
            size[k] *= f;
            Some(format!("size along its {}", AXES[k]))
        }
        G::Mesh { scale, .. } => {
            let k = (0..3).find(|&k| along(k))?;
            let s = scale.get_or_insert(urdf_rs::Vec3([1.0; 3]));
            s[k] *= f;
            Some(format!("scale along its {}", AXES[k]))
        }
        _ => None,
    }
}

fn shape_name(geometry: &urdf_rs::Geometry) -> &'static str {
    use urdf_rs::Geometry as G;
    match geometry {
        G::Box { .. } => "box",
        G::Cylinder { .. } => "cylinder",
        G::Capsule { .. } => "capsule",
        G::Sphere { .. } => "sphere",
        G::Mesh { .. } => "mesh",
    }
}

/// Link `i` `f` times as long (see [`super::damage`]): returns what changed, in one line.
pub(super) fn scale_link(robot: &mut urdf_rs::Robot, i: usize, f: f64, plane: &Plane) -> String {
    let direction = link_direction(robot, i, plane);
    let name = robot.links[i].name.clone();
    let mut children = Vec::new();
    for joint in robot.joints.iter_mut().filter(|j| j.parent.link == name) {
        joint.origin.xyz.0.iter_mut().for_each(|x| *x *= f);
        children.push(format!("`{}`", joint.name));
    }
    let link = &mut robot.links[i];
    link.inertial.origin.xyz.0.iter_mut().for_each(|x| *x *= f);
    let t = &mut link.inertial.inertia;
    for x in [
        &mut t.ixx, &mut t.ixy, &mut t.ixz, &mut t.iyy, &mut t.iyz, &mut t.izz,
    ] {
        *x *= f * f;
    }
    let mut geometry = Vec::new();
    let shapes = link
        .visual
        .iter_mut()
        .map(|v| ("visual", &mut v.origin, &mut v.geometry))
        .chain(
            link.collision
                .iter_mut()
                .map(|c| ("collision", &mut c.origin, &mut c.geometry)),
        );
    for (kind, origin, shape) in shapes {
        origin.xyz.0.iter_mut().for_each(|x| *x *= f);
        let what = shape_name(shape);
        geometry.push(match scale_shape(origin, shape, direction, f) {
            Some(scaled) => format!("{kind} {what} {scaled} ×{f}"),
            None => format!("{kind} {what} not along the link, unscaled"),
        });
    }
    let children = if children.is_empty() {
        "no child joints".to_owned()
    } else {
        format!("origins of {} ×{f}", children.join(", "))
    };
    let geometry = if geometry.is_empty() {
        String::new()
    } else {
        format!(", {}", geometry.join(", "))
    };
    format!(
        "{children}, centre of mass ×{f}, inertia ×{} (mass unchanged){geometry}",
        f * f
    )
}

/// The inertia tensor of a URDF inertial in the link frame's axes (about the centre of mass).
fn tensor(i: &urdf_rs::Inertia) -> Matrix3<f64> {
    Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    )
}

/// The inertia of a point mass `m` at offset `d` from the axis point: m (|d|² E − d dᵀ).
fn point_inertia(m: f64, d: &Vector3<f64>) -> Matrix3<f64> {
    (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * m
}

/// Combines a point mass `mass` at `at` (link frame) into `inertial` by the parallel-axis
/// theorem; the inertial frame's orientation is kept.
pub(super) fn combine_point_mass(inertial: &mut urdf_rs::Inertial, mass: f64, at: [f64; 3]) {
    let m = inertial.mass.value;
    let total = m + mass;
    let c = v3(inertial.origin.xyz.0);
    let e = v3(at);
    let com = (c * m + e * mass) / total;
    let r = rotation(inertial.origin.rpy.0);
    let about_com = r * tensor(&inertial.inertia) * r.transpose()
        + point_inertia(m, &(c - com))
        + point_inertia(mass, &(e - com));
    let t = r.transpose() * about_com * r;
    inertial.mass.value = total;
    inertial.origin.xyz.0 = arr(&com);
    let i = &mut inertial.inertia;
    // Symmetric by construction; the upper triangle is written.
    (i.ixx, i.ixy, i.ixz) = (t[(0, 0)], t[(0, 1)], t[(0, 2)]);
    (i.iyy, i.iyz, i.izz) = (t[(1, 1)], t[(1, 2)], t[(2, 2)]);
}

/// A point mass `mass` at the end of link `i` (see [`super::damage`]): what changed, or `None`
/// if the link has no child joint and no geometry.
pub(super) fn add_payload(
    robot: &mut urdf_rs::Robot,
    i: usize,
    mass: f64,
    plane: &Plane,
) -> Option<String> {
    let name = robot.links[i].name.clone();
    let planar = |p: [f64; 3]| {
        let [x, y] = plane.project(p);
        x.hypot(y)
    };
    let mut end: Option<([f64; 3], String)> = None;
    for joint in robot.joints.iter().filter(|j| j.parent.link == name) {
        let p = joint.origin.xyz.0;
        if end.as_ref().is_none_or(|(e, _)| planar(p) > planar(*e)) {
            end = Some((p, format!("the origin of joint `{}`", joint.name)));
        }
    }
    let (at, place) = match end {
        Some(found) => found,
        None => {
            let g = geometry_end(&robot.links[i], plane)?;
            (g.point, format!("the far end of its {} geometry", g.source))
        }
    };
    let inertial = &mut robot.links[i].inertial;
    let (m, c) = (inertial.mass.value, inertial.origin.xyz.0);
    combine_point_mass(inertial, mass, at);
    Some(format!(
        "at {place} {at:?}: mass {m} -> {} kg, centre of mass {c:?} -> {:?}",
        inertial.mass.value, inertial.origin.xyz.0
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inertial(mass: f64, xyz: [f64; 3], rpy: [f64; 3], diag: [f64; 3]) -> urdf_rs::Inertial {
        urdf_rs::Inertial {
            origin: urdf_rs::Pose {
                xyz: urdf_rs::Vec3(xyz),
                rpy: urdf_rs::Vec3(rpy),
            },
            mass: urdf_rs::Mass { value: mass },
            inertia: urdf_rs::Inertia {
                ixx: diag[0],
                ixy: 0.0,
                ixz: 0.0,
                iyy: diag[1],
                iyz: 0.0,
                izz: diag[2],
            },
        }
    }

    /// Two point masses m₁, m₂ a vector D apart have, about their common centre of mass, the
    /// inertia μ (|D|² E − D Dᵀ) with the reduced mass μ = m₁ m₂ / (m₁ + m₂).
    #[test]
    fn two_point_masses_give_the_reduced_mass_tensor_in_the_inertial_frame() {
        let rpy = [0.3, -0.7, 1.1];
        let mut a = inertial(2.0, [0.1, 0.2, -0.3], rpy, [0.0; 3]);
        let at = [1.0, -0.5, 0.25];
        combine_point_mass(&mut a, 3.0, at);
        assert_eq!(a.mass.value, 5.0);
        let com = (v3([0.1, 0.2, -0.3]) * 2.0 + v3(at) * 3.0) / 5.0;
        assert!((v3(a.origin.xyz.0) - com).norm() < 1e-15);
        let d = v3(at) - v3([0.1, 0.2, -0.3]);
        let link_axes = point_inertia(2.0 * 3.0 / 5.0, &d);
        let r = rotation(rpy);
        let expected = r.transpose() * link_axes * r;
        let got = tensor(&a.inertia);
        assert!((got - expected).norm() < 1e-14, "{got} vs {expected}");
        assert_eq!(
            a.origin.rpy.0, rpy,
            "the inertial frame's orientation is kept"
        );
    }

    /// A uniform rod (m, length 1, along x, I_zz = m/12 about its centre) with a point mass p at
    /// its end: I_zz about the new centre c = (m/2 + p)/(m + p) is
    /// m/12 + m (1/2 − c)² + p (1 − c)².
    #[test]
    fn a_rod_with_a_payload_at_its_end_matches_the_parallel_axis_theorem() {
        let (m, p) = (1.5, 0.4);
        let mut rod = inertial(m, [0.5, 0.0, 0.0], [0.0; 3], [0.0, m / 12.0, m / 12.0]);
        combine_point_mass(&mut rod, p, [1.0, 0.0, 0.0]);
        let c = (m * 0.5 + p) / (m + p);
        let izz = m / 12.0 + m * (0.5 - c).powi(2) + p * (1.0 - c).powi(2);
        assert!((rod.origin.xyz.0[0] - c).abs() < 1e-15);
        assert!((rod.inertia.izz - izz).abs() < 1e-15);
        assert!((rod.inertia.iyy - izz).abs() < 1e-15);
        assert!(rod.inertia.ixx.abs() < 1e-15);
    }
}
