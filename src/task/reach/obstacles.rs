//! Static obstacles of the reaching task and the reward term that keeps the arm off them.
//!
//! Every link is a capsule: body i from its joint's origin to the next joint's origin, the
//! last body to the tip frame (or, when the tip is on another body, to the last body's frame
//! farthest from its joint), all of radius `link_radius`. After every control step the links
//! are placed by the chain's forward kinematics at the simulated joint positions — the same
//! code whichever simulator runs — and
//!
//! `obstacle_penalty` = −w_obs · Σ_t Σ_links Σ_obstacles max(0, clearance − d)² · dt,
//!
//! where d is the signed distance between a link's capsule and an obstacle (negative when they
//! overlap: minus the penetration depth), from parry2d's `contact` query. A capsule is a segment
//! grown by its radius, so d is the signed distance of the segments (the link's, an obstacle
//! capsule's) less the radii: exact for a convex shape grown by a disc, and it keeps parry2d on
//! polygons and points, where its GJK and EPA end exactly (on rounded shapes they stop at a
//! relative tolerance of about 1e-3, 7e-5 m on half a metre).
//!
//! A pair whose bounding circle is farther than the clearance is skipped without a query (its
//! term is 0 either way). [`super::Rollout`] also reports the episode's smallest signed distance.
//!
//! parry2d works in f32; its types stay inside this module, the rest of the crate is f64.
//! f32 is enough here: the arms' coordinates are metres, where f32 resolves about 2e-7 m (6e-5 m
//! at the largest coordinate we accept, 1000 m), far below the clearances (centimetres) and the
//! backends' own tracking error (about 2e-3 rad, millimetres at the tip); the penalty's sums
//! are taken in f64.

use parry2d::math::{Pose, Vector};
use parry2d::query::{self, Contact};
use parry2d::shape::{Ball, Cuboid, Segment, Shape};
use serde::{Deserialize, Serialize};

use crate::robot::{PlanarChain, PlanarPose};
use crate::{Error, Result};

/// The largest coordinate or size of an obstacle, and the largest link radius and clearance:
/// 1000 m. Our choice, because parry2d computes in f32, whose resolution at 1000 m is 6e-5 m,
/// still far below a clearance; beyond that f32 rounding would start to show in the penalty.
pub const MAX_OBSTACLE_SIZE: f64 = 1000.0;

/// Most obstacles in one task: 1000. Our choice, because each costs up to one query per link
/// and control step (3 × 100 per episode on the default arm), and more are a typo or a map,
/// which this term is not made for.
pub const MAX_OBSTACLES: usize = 1000;

/// A static obstacle in the plane of motion (plane coordinates, m; angles in rad).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "lowercase", deny_unknown_fields)]
pub enum Obstacle {
    /// A disc.
    Circle {
        /// Its centre.
        center: [f64; 2],
        /// Its radius (> 0).
        radius: f64,
    },
    /// A rectangle, turned by `angle` about its centre.
    Box {
        /// Its centre.
        center: [f64; 2],
        /// Half its width and height before turning (each > 0).
        half_extents: [f64; 2],
        /// Its rotation from the plane's x axis (rad). Default 0.
        #[serde(default)]
        angle: f64,
    },
    /// The points within `radius` of the segment from `a` to `b`.
    Capsule {
        /// One end of its segment.
        a: [f64; 2],
        /// The other end.
        b: [f64; 2],
        /// Its radius (> 0).
        radius: f64,
    },
}

impl Obstacle {
    /// Checks that every number is finite, within ±[`MAX_OBSTACLE_SIZE`], and that radii and
    /// half extents are positive.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for `obstacles`, naming the obstacle (its index) and the value.
    pub fn validate(&self, index: usize) -> Result<()> {
        let bad = |what: &str, value: String, reason: &str| {
            Err(Error::invalid(
                "obstacles",
                format!("#{index} ({}) {what} = {value}", self.shape_name()),
                reason,
            ))
        };
        let in_range = |v: f64| v.is_finite() && v.abs() <= MAX_OBSTACLE_SIZE;
        let points: Vec<(&str, [f64; 2])> = match self {
            Self::Circle { center, .. } | Self::Box { center, .. } => vec![("center", *center)],
            Self::Capsule { a, b, .. } => vec![("a", *a), ("b", *b)],
        };
        for (what, p) in points {
            if !p.iter().all(|&v| in_range(v)) {
                return bad(
                    what,
                    format!("{p:?}"),
                    "must be finite, at most 1000 m in magnitude",
                );
            }
        }
        let sizes: Vec<(&str, f64)> = match self {
            Self::Circle { radius, .. } | Self::Capsule { radius, .. } => vec![("radius", *radius)],
            Self::Box { half_extents, .. } => {
                half_extents.iter().map(|&h| ("half_extents", h)).collect()
            }
        };
        for (what, v) in sizes {
            if !(in_range(v) && v > 0.0) {
                return bad(what, v.to_string(), "must be > 0 and at most 1000 m");
            }
        }
        if let Self::Box { angle, .. } = self {
            if !angle.is_finite() {
                return bad("angle", angle.to_string(), "must be finite");
            }
        }
        Ok(())
    }

    /// `circle`, `box` or `capsule`, as the task file spells it.
    #[must_use]
    pub fn shape_name(&self) -> &'static str {
        match self {
            Self::Circle { .. } => "circle",
            Self::Box { .. } => "box",
            Self::Capsule { .. } => "capsule",
        }
    }

    /// The signed distance (m) between this obstacle and the capsule of radius `radius`
    /// (≥ 0; 0 = a segment) around the segment from `a` to `b`: the gap between them, or minus
    /// the penetration depth where they overlap.
    ///
    /// # Errors
    /// [`Error::Simulation`] if parry2d cannot query the pair (it can for every shape here).
    pub fn signed_distance(&self, a: [f64; 2], b: [f64; 2], radius: f64) -> Result<f64> {
        let shape = ObstacleShape::of(self);
        let link = LinkCapsule::new(a, b, radius);
        let gap = query::distance(&link.pose, &link.segment, &shape.pose, shape.shape())
            .map_err(|_| unsupported(self))?
            .distance;
        // Near contact, f32 GJK may call crossing segments "touching" (a gap of 1e-8 where
        // they overlap by millimetres): there the contact query's EPA decides.
        let core = if gap > NEAR_CONTACT as f32 {
            f64::from(gap)
        } else {
            link.contact(&shape, 2.0 * NEAR_CONTACT)
                .map_err(|_| unsupported(self))?
                .map_or(f64::from(gap), |c| f64::from(c.dist))
        };
        Ok(core - link.radius - shape.radius)
    }
}

/// Below this gap between the cores (m), [`Obstacle::signed_distance`] asks parry2d's contact
/// query instead of its distance query.
const NEAR_CONTACT: f64 = 1e-4;

fn unsupported(obstacle: &Obstacle) -> Error {
    Error::Simulation {
        reason: format!(
            "parry2d cannot query a capsule against a {}",
            obstacle.shape_name()
        ),
    }
}

/// An obstacle in parry2d's form: a core shape, grown by `radius` (a capsule's), and a circle
/// around all of it (f64) that rules out far links without asking parry2d.
#[derive(Debug, Clone)]
struct ObstacleShape {
    pose: Pose,
    core: Core,
    radius: f64,
    bound_center: [f64; 2],
    bound_radius: f64,
}

#[derive(Debug, Clone)]
enum Core {
    Ball(Ball),
    Cuboid(Cuboid),
    Segment(Segment),
}

// f64 → f32 at parry2d's boundary, on purpose.
fn vector(p: [f64; 2]) -> Vector {
    Vector::new(p[0] as f32, p[1] as f32)
}

impl ObstacleShape {
    fn of(obstacle: &Obstacle) -> Self {
        let (bound_center, bound_radius) = match obstacle {
            Obstacle::Circle { center, radius } => (*center, *radius),
            Obstacle::Box {
                center,
                half_extents,
                ..
            } => (*center, half_extents[0].hypot(half_extents[1])),
            Obstacle::Capsule { a, b, radius } => (
                [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
                (b[0] - a[0]).hypot(b[1] - a[1]) / 2.0 + radius,
            ),
        };
        let (pose, core, radius) = match obstacle {
            Obstacle::Circle { center, radius } => (
                Pose::from_translation(vector(*center)),
                Core::Ball(Ball::new(*radius as f32)),
                0.0,
            ),
            Obstacle::Box {
                center,
                half_extents,
                angle,
            } => (
                Pose::new(vector(*center), *angle as f32),
                Core::Cuboid(Cuboid::new(vector(*half_extents))),
                0.0,
            ),
            // Placed at its first end, so that its segment is short numbers in f32.
            Obstacle::Capsule { a, b, radius } => (
                Pose::from_translation(vector(*a)),
                Core::Segment(Segment::new(
                    Vector::ZERO,
                    vector([b[0] - a[0], b[1] - a[1]]),
                )),
                *radius,
            ),
        };
        Self {
            pose,
            core,
            radius,
            bound_center,
            bound_radius,
        }
    }

    /// Whether the segment a–b is certainly farther than `margin` from the obstacle: its
    /// bounding circle is (with 1e-6 m to spare for parry2d's f32).
    fn certainly_beyond(&self, a: [f64; 2], b: [f64; 2], margin: f64) -> bool {
        segment_point_distance(a, b, self.bound_center) - self.bound_radius > margin + 1e-6
    }

    fn shape(&self) -> &dyn Shape {
        match &self.core {
            Core::Ball(s) => s,
            Core::Cuboid(s) => s,
            Core::Segment(s) => s,
        }
    }
}

/// One link's capsule (its segment and radius), placed at its first end.
struct LinkCapsule {
    pose: Pose,
    segment: Segment,
    radius: f64,
}

impl LinkCapsule {
    fn new(a: [f64; 2], b: [f64; 2], radius: f64) -> Self {
        Self {
            pose: Pose::from_translation(vector(a)),
            segment: Segment::new(Vector::ZERO, vector([b[0] - a[0], b[1] - a[1]])),
            radius,
        }
    }

    /// parry2d's contact between the link's segment and the obstacle's core when they are
    /// closer than `prediction` (its `dist` is the cores' signed distance).
    fn contact(
        &self,
        obstacle: &ObstacleShape,
        prediction: f64,
    ) -> std::result::Result<Option<Contact>, query::Unsupported> {
        query::contact(
            &self.pose,
            &self.segment,
            &obstacle.pose,
            obstacle.shape(),
            prediction as f32,
        )
    }
}

/// A task's obstacles with what the penalty needs of the arm: built once per task.
#[derive(Debug, Clone)]
pub(super) struct ObstacleField {
    obstacles: Vec<Obstacle>,
    shapes: Vec<ObstacleShape>,
    /// Where each moving body's capsule ends, in that body's frame (it starts at the origin).
    link_ends: Vec<[f64; 2]>,
    link_radius: f64,
    clearance: f64,
}

impl ObstacleField {
    /// The field of `obstacles` around `chain`'s links; `None` without obstacles (no term).
    pub fn new(
        chain: &PlanarChain,
        obstacles: &[Obstacle],
        link_radius: f64,
        clearance: f64,
    ) -> Option<Self> {
        if obstacles.is_empty() {
            return None;
        }
        Some(Self {
            obstacles: obstacles.to_vec(),
            shapes: obstacles.iter().map(ObstacleShape::of).collect(),
            link_ends: link_ends(chain),
            link_radius,
            clearance,
        })
    }

    /// The links' capsules (start, end) at the body poses `bodies` (base first).
    fn links<'a>(
        &'a self,
        bodies: &'a [PlanarPose],
    ) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + 'a {
        bodies[1..]
            .iter()
            .zip(&self.link_ends)
            .map(|(pose, end)| (pose.position(), pose.transform_point(*end)))
    }

    /// Σ_links Σ_obstacles max(0, clearance − d)² at joint positions `q`; `bodies` is a buffer
    /// of dof + 1 poses.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a `q` or buffer of the wrong length.
    pub fn penalty_at(
        &self,
        chain: &PlanarChain,
        q: &[f64],
        bodies: &mut [PlanarPose],
    ) -> Result<f64> {
        chain.body_poses_into(q, bodies)?;
        let mut sum = 0.0;
        for (a, b) in self.links(bodies) {
            let link = LinkCapsule::new(a, b, self.link_radius);
            for (shape, obstacle) in self.shapes.iter().zip(&self.obstacles) {
                // Most pairs are far apart: their term is 0 without a parry2d query.
                if shape.certainly_beyond(a, b, self.clearance + self.link_radius) {
                    continue;
                }
                let radii = link.radius + shape.radius;
                let contact = link
                    .contact(shape, self.clearance + radii)
                    .map_err(|_| unsupported(obstacle))?;
                if let Some(c) = contact {
                    let d = f64::from(c.dist) - radii;
                    sum += (self.clearance - d).max(0.0).powi(2);
                }
            }
        }
        Ok(sum)
    }

    /// The smallest signed distance between any link and any obstacle at joint positions `q`.
    ///
    /// # Errors
    /// As [`Self::penalty_at`].
    pub fn smallest_distance_at(
        &self,
        chain: &PlanarChain,
        q: &[f64],
        bodies: &mut [PlanarPose],
    ) -> Result<f64> {
        chain.body_poses_into(q, bodies)?;
        let mut smallest = f64::INFINITY;
        for (a, b) in self.links(bodies) {
            for obstacle in &self.obstacles {
                smallest = smallest.min(obstacle.signed_distance(a, b, self.link_radius)?);
            }
        }
        Ok(smallest)
    }
}

impl super::ReachTask {
    /// The obstacle term of an episode whose joint positions after steps 1, 2, … are
    /// `joints_after_steps` (a [`Rollout`](super::Rollout)'s `joints[1..]`): the same sum, in the same order,
    /// as [`Task::evaluate`](crate::task::Task::evaluate) takes from the simulator. 0 without obstacles.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a row without one entry per joint.
    pub fn obstacle_penalty_of(&self, joints_after_steps: &[Vec<f64>]) -> Result<f64> {
        let Some(field) = &self.obstacles else {
            return Ok(0.0);
        };
        let mut bodies = vec![PlanarPose::IDENTITY; self.chain.dof() + 1];
        let mut sum = 0.0;
        for q in joints_after_steps {
            sum += field.penalty_at(&self.chain, q, &mut bodies)?;
        }
        Ok(-self.config.obstacle_weight * sum * self.config.dmp.dt)
    }

    /// The smallest signed distance (m) between a link and an obstacle over the joint
    /// positions `joints` (negative = penetration depth); `None` without obstacles.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a row without one entry per joint.
    pub fn smallest_obstacle_distance(&self, joints: &[Vec<f64>]) -> Result<Option<f64>> {
        let Some(field) = &self.obstacles else {
            return Ok(None);
        };
        let mut bodies = vec![PlanarPose::IDENTITY; self.chain.dof() + 1];
        let mut smallest = f64::INFINITY;
        for q in joints {
            smallest = smallest.min(field.smallest_distance_at(&self.chain, q, &mut bodies)?);
        }
        Ok(Some(smallest))
    }
}

/// The distance from point `p` to the segment a–b.
fn segment_point_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (ab, ap) = ([b[0] - a[0], b[1] - a[1]], [p[0] - a[0], p[1] - a[1]]);
    let length2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if length2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / length2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (ap[0] - t * ab[0]).hypot(ap[1] - t * ab[1])
}

/// Where each moving body's capsule ends in its own frame: the next joint's origin; for the
/// last body the tip frame, or its frame farthest from its joint when the tip is elsewhere.
fn link_ends(chain: &PlanarChain) -> Vec<[f64; 2]> {
    let joints = chain.joints();
    let last = chain.dof();
    let tip = chain.tip_frame();
    let last_end = if tip.body == last {
        tip.pose.position()
    } else {
        chain
            .frames()
            .iter()
            .filter(|f| f.body == last)
            .map(|f| f.pose.position())
            .max_by(|p, q| p[0].hypot(p[1]).total_cmp(&q[0].hypot(q[1])))
            .unwrap_or([0.0, 0.0])
    };
    joints[1..]
        .iter()
        .map(|j| j.origin.position())
        .chain(std::iter::once(last_end))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The penalty (parry2d's contact with a prediction, far pairs skipped by their bounding
    /// circles) against the definition: Σ max(0, clearance − d)² with d from
    /// [`Obstacle::signed_distance`], over poses that put links inside, near and far from
    /// every obstacle.
    #[test]
    fn the_penalty_is_its_definition() {
        let chain = PlanarChain::from_urdf_file("robots/planar_3link.urdf").unwrap();
        let obstacles = [
            Obstacle::Circle {
                center: [0.0, 1.5],
                radius: 0.2,
            },
            Obstacle::Box {
                center: [1.2, 1.6],
                half_extents: [0.3, 0.15],
                angle: 0.4,
            },
            Obstacle::Capsule {
                a: [-1.5, 1.0],
                b: [-0.8, 2.2],
                radius: 0.1,
            },
        ];
        let (radius, clearance) = (0.03, 0.05);
        let field = ObstacleField::new(&chain, &obstacles, radius, clearance).unwrap();
        let mut bodies = vec![PlanarPose::IDENTITY; 4];
        let (mut touching, mut total) = (0, 0.0);
        for k in 0..400 {
            let t = f64::from(k) / 400.0;
            let q = [
                std::f64::consts::PI * (1.0 - t),
                0.8 * (7.0 * t).sin(),
                -0.6 * (3.0 * t).cos(),
            ];
            let penalty = field.penalty_at(&chain, &q, &mut bodies).unwrap();
            let mut expected = 0.0;
            for (a, b) in field.links(&bodies) {
                for obstacle in &obstacles {
                    let d = obstacle.signed_distance(a, b, radius).unwrap();
                    expected += (clearance - d).max(0.0).powi(2);
                }
            }
            assert!(
                (penalty - expected).abs() < 1e-6 * (1.0 + expected),
                "q = {q:?}: {penalty} vs {expected}"
            );
            touching += usize::from(expected > 0.0);
            total += expected;
        }
        assert!(touching > 20 && total > 0.1, "{touching} poses, {total}");
    }
}
