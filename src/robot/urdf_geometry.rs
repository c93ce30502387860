//! Where a link's geometry ends: the tip frame of an arm whose URDF has no link beyond its last
//! moving link (see [`super::urdf`]), and the end of a link with no child for
//! [`super::damage`]'s payload.

use nalgebra::Vector3;

use super::model::{PlanarFrame, PlanarPose, Plane};
use super::urdf::{rotation, v3};

/// Below this (m) a point counts as lying on the link's axis: it marks no end.
const ON_AXIS: f64 = 1e-12;

/// The far end of one link's geometry, in the link frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct GeometryEnd {
    /// The point (link frame, 3-D; the loader projects it into the plane).
    pub point: [f64; 3],
    /// `visual` or `collision`: which elements it came from.
    pub source: &'static str,
}

/// The points of one shape that can be its far end, in the link frame: a cylinder's two end-cap
/// centres, a capsule's two extreme points along its axis, a box's eight corners, a sphere's
/// centre moved by its radius away from the link origin (in the plane). A mesh has no known
/// extent and gives none.
fn candidates(
    origin: &urdf_rs::Pose,
    geometry: &urdf_rs::Geometry,
    plane: &Plane,
) -> Vec<Vector3<f64>> {
    use urdf_rs::Geometry as G;
    let centre = v3(origin.xyz.0);
    let r = rotation(origin.rpy.0);
    match geometry {
        G::Cylinder { length, .. } => {
            let half = r * Vector3::new(0.0, 0.0, length / 2.0);
            vec![centre - half, centre + half]
        }
        G::Capsule { length, radius } => {
            let half = r * Vector3::new(0.0, 0.0, length / 2.0 + radius);
            vec![centre - half, centre + half]
        }
        G::Box { size } => {
            let mut corners = Vec::with_capacity(8);
            for sx in [-0.5, 0.5] {
                for sy in [-0.5, 0.5] {
                    for sz in [-0.5, 0.5] {
                        let corner = Vector3::new(sx * size[0], sy * size[1], sz * size[2]);
                        corners.push(centre + r * corner);
                    }
                }
            }
            corners
        }
        G::Sphere { radius } => {
            let in_plane = v3(plane.lift(plane.project(origin.xyz.0)));
            let distance = in_plane.norm();
            if distance < ON_AXIS {
                Vec::new()
            } else {
                vec![centre + in_plane * (radius / distance)]
            }
        }
        G::Mesh { .. } => Vec::new(),
    }
}

/// The far end of `link`'s geometry: of all candidate points of its visuals (or, if they give
/// none, its collisions), the one farthest from the link origin in the plane (the first of
/// equals). `None` if neither gives a point off the link's axis.
pub(super) fn geometry_end(link: &urdf_rs::Link, plane: &Plane) -> Option<GeometryEnd> {
    let farthest = |shapes: &mut dyn Iterator<Item = (&urdf_rs::Pose, &urdf_rs::Geometry)>| {
        let mut best: Option<(f64, Vector3<f64>)> = None;
        for (origin, geometry) in shapes {
            for p in candidates(origin, geometry, plane) {
                let [x, y] = plane.project([p.x, p.y, p.z]);
                let d = x.hypot(y);
                if d > ON_AXIS && best.is_none_or(|(b, _)| d > b) {
                    best = Some((d, p));
                }
            }
        }
        best.map(|(_, p)| [p.x, p.y, p.z])
    };
    let visual = farthest(&mut link.visual.iter().map(|v| (&v.origin, &v.geometry)));
    if let Some(point) = visual {
        return Some(GeometryEnd {
            point,
            source: "visual",
        });
    }
    farthest(&mut link.collision.iter().map(|c| (&c.origin, &c.geometry))).map(|point| {
        GeometryEnd {
            point,
            source: "collision",
        }
    })
}

/// The tip from geometry: when the last body is a single link (nothing fixed to it) that has
/// geometry, a frame `<link>_end` at the far end of that geometry becomes the tip, with a note.
/// `frames`, `tip` and `notes` are the loader's; `link` is the last body's (only) link.
/// Returns whether it added the frame.
pub(super) fn tip_from_geometry(
    link: &urdf_rs::Link,
    plane: &Plane,
    last_body: usize,
    frames: &mut Vec<PlanarFrame>,
    tip: &mut usize,
    notes: &mut Vec<String>,
) -> bool {
    let Some(end) = geometry_end(link, plane) else {
        return false;
    };
    let name = format!("{}_end", link.name);
    if frames.iter().any(|f| f.name == name) {
        notes.push(format!(
            "tip frame left at link `{}`: the name `{name}` for the end of its geometry is taken",
            link.name
        ));
        return false;
    }
    let [x, y] = plane.project(end.point);
    notes.push(format!(
        "tip frame `{name}` added at the far end of link `{}`'s {} geometry, ({x:.6}, {y:.6}) in \
         its frame: the URDF has no link beyond the last moving link",
        link.name, end.source
    ));
    frames.push(PlanarFrame {
        name,
        body: last_body,
        pose: PlanarPose::new(x, y, 0.0),
    });
    *tip = frames.len() - 1;
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLANE_Z: Plane = Plane {
        normal: [0.0, 0.0, 1.0],
        u: [1.0, 0.0, 0.0],
        v: [0.0, 1.0, 0.0],
    };

    fn link(visuals: &str, collisions: &str) -> urdf_rs::Link {
        let text =
            format!(r#"<robot name="r"><link name="l">{visuals}{collisions}</link></robot>"#);
        urdf_rs::read_from_string(&text).unwrap().links.remove(0)
    }

    fn end(visuals: &str, collisions: &str) -> Option<GeometryEnd> {
        geometry_end(&link(visuals, collisions), &PLANE_Z)
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn a_box_ends_at_its_farthest_corner() {
        let e = end(
            r#"<visual><origin xyz="0.4 0 0"/><geometry><box size="0.8 0.1 0.2"/></geometry></visual>"#,
            "",
        )
        .unwrap();
        // Corners (0.4 ± 0.4, ±0.05, ±0.1): the first farthest in the plane is (0.8, −0.05, −0.1).
        assert!(close(e.point, [0.8, -0.05, -0.1]), "{e:?}");
        assert_eq!(e.source, "visual");
    }

    #[test]
    fn a_sphere_ends_one_radius_beyond_its_centre() {
        let e = end(
            r#"<visual><origin xyz="0.3 0.4 0.2"/><geometry><sphere radius="0.5"/></geometry></visual>"#,
            "",
        )
        .unwrap();
        // In-plane direction (0.6, 0.8): centre + 0.5 · that.
        assert!(close(e.point, [0.6, 0.8, 0.2]), "{e:?}");
        // Centred on the axis, a sphere marks no end.
        let on_axis = r#"<visual><geometry><sphere radius="0.5"/></geometry></visual>"#;
        assert_eq!(end(on_axis, ""), None);
    }

    #[test]
    fn a_capsule_ends_beyond_its_cap_and_a_cylinder_at_its_cap() {
        let capsule = r#"<visual><origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/><geometry><capsule radius="0.1" length="0.8"/></geometry></visual>"#;
        let e = end(capsule, "").unwrap();
        assert!(close(e.point, [1.0, 0.0, 0.0]), "{e:?}");
        let cylinder = r#"<visual><origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.1" length="0.8"/></geometry></visual>"#;
        let e = end(cylinder, "").unwrap();
        assert!(close(e.point, [0.9, 0.0, 0.0]), "{e:?}");
    }

    #[test]
    fn visuals_come_first_then_collisions_and_meshes_are_skipped() {
        let mesh = r#"<visual><origin xyz="5 0 0"/><geometry><mesh filename="arm.stl"/></geometry></visual>"#;
        let collision = r#"<collision><origin xyz="0.25 0 0"/><geometry><box size="0.5 0 0"/></geometry></collision>"#;
        let e = end(mesh, collision).unwrap();
        assert_eq!(e.source, "collision");
        assert!(close(e.point, [0.5, 0.0, 0.0]), "{e:?}");
        assert_eq!(end(mesh, ""), None);
        assert_eq!(end("", ""), None);
    }
}
