//! The study's fixed list of changes: what breaks, decided before any result was looked at.
//!
//! Ten changes are the same for every trial (a damaged URDF); three depend on the trained
//! policy: they take away or alter the reaching point at step 50 that the healthy policy's best
//! option uses (its *variant* v ∈ {0, 1, 2}, the index of that point), so that the backup
//! options are what is tested, whatever mode a trial's best option found. Those three have one
//! oracle per variant.

use std::path::Path;

use serde::Serialize;
use versatile::robot::Damage;
use versatile::task::{ReachTaskConfig, ViaPoint};
use versatile::{Error, Result};

/// How far a moved reaching point moves towards the arm's base (m). Our choice: 0.6 m brings
/// the default P50 points (2.2–2.5 m from the base) well inside the workspace, so the moved
/// point stays reachable but the healthy path misses it by more than ten times the 5 cm success
/// radius.
pub const MOVED_POINT_SHIFT: f64 = 0.6;
/// The radius of the obstacle placed across the healthy best path (m). Our choice: wider than
/// the links (0.03 m) and the 5 cm success radius, narrow enough that the other reaching points
/// stay free.
pub const OBSTACLE_RADIUS: f64 = 0.3;
/// Where on the segment from the base to the healthy best point the obstacle's centre lies:
/// 0.7 of the way. Our choice: the arm's links pass there on the way to that point, while the
/// point itself stays outside the obstacle (0.3 × 2.2 m > 0.3 m).
pub const OBSTACLE_POSITION: f64 = 0.7;

/// What a change does.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ChangeKind {
    /// The arm is damaged: these damages, applied to the healthy URDF.
    Damage {
        /// The damages, in order.
        damages: Vec<Damage>,
    },
    /// The healthy best option's step-50 point is removed.
    RemoveBestPoint,
    /// The healthy best option's step-50 point moves [`MOVED_POINT_SHIFT`] towards the base.
    MoveBestPoint,
    /// A circle of radius [`OBSTACLE_RADIUS`] across the way to the healthy best point.
    ObstacleOnBestPath,
}

/// One change of the study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Change {
    /// Short name (file names, tables).
    pub name: &'static str,
    /// What it is, for people.
    pub description: &'static str,
    /// What it does.
    pub kind: ChangeKind,
}

impl Change {
    /// Whether the changed task depends on the healthy best option's point (one oracle per
    /// variant).
    #[must_use]
    pub fn per_variant(&self) -> bool {
        !matches!(self.kind, ChangeKind::Damage { .. })
    }

    /// The oracle's name for `variant` (the change's own name when it has no variants).
    #[must_use]
    pub fn oracle_name(&self, variant: usize) -> String {
        if self.per_variant() {
            format!("{}-p{variant}", self.name)
        } else {
            self.name.to_owned()
        }
    }
}

fn lock(joint: &str, angle: f64) -> ChangeKind {
    ChangeKind::Damage {
        damages: vec![Damage::Lock {
            joint: joint.into(),
            angle,
        }],
    }
}

/// The study's changes, in report order. Angles: the shoulder stuck at 0.5 and 1.0 rad leaves
/// one or two of the three step-50 points and one step-100 point in reach (worked out from the
/// 1 m links before any run); elbow and wrist stuck at ±0.5 rad bend the arm one way or the
/// other; the offset (0.5 rad ≈ 29°) is smaller than Cully et al.'s 45° because our links are
/// 1 m long (45° at the elbow moves the tip by up to 1.5 m); the weak shoulder has 1 % of its
/// effort (100 N·m, below the few hundred N·m a 1 s swing of the 3 kg arm asks for); the
/// payload is 2 kg at the tip (two thirds of the arm's mass).
#[must_use]
pub fn changes() -> Vec<Change> {
    vec![
        Change {
            name: "stuck-shoulder-0.5",
            description: "shoulder (joint1) stuck at 0.5 rad",
            kind: lock("joint1", 0.5),
        },
        Change {
            name: "stuck-shoulder-1.0",
            description: "shoulder (joint1) stuck at 1.0 rad",
            kind: lock("joint1", 1.0),
        },
        Change {
            name: "stuck-elbow+0.5",
            description: "elbow (joint2) stuck at +0.5 rad",
            kind: lock("joint2", 0.5),
        },
        Change {
            name: "stuck-elbow-0.5",
            description: "elbow (joint2) stuck at −0.5 rad",
            kind: lock("joint2", -0.5),
        },
        Change {
            name: "stuck-wrist+0.5",
            description: "wrist (joint3) stuck at +0.5 rad",
            kind: lock("joint3", 0.5),
        },
        Change {
            name: "stuck-wrist-0.5",
            description: "wrist (joint3) stuck at −0.5 rad",
            kind: lock("joint3", -0.5),
        },
        Change {
            name: "offset-elbow",
            description: "elbow (joint2) zero offset by 0.5 rad",
            kind: ChangeKind::Damage {
                damages: vec![Damage::Offset {
                    joint: "joint2".into(),
                    radians: 0.5,
                }],
            },
        },
        Change {
            name: "short-link2",
            description: "second link shortened to 70 % (0.7 m)",
            kind: ChangeKind::Damage {
                damages: vec![Damage::ScaleLink {
                    link: "link2".into(),
                    factor: 0.7,
                }],
            },
        },
        Change {
            name: "weak-shoulder",
            description: "shoulder motor at 1 % of its effort (100 N·m)",
            kind: ChangeKind::Damage {
                damages: vec![Damage::Weaken {
                    joint: "joint1".into(),
                    factor: 0.01,
                }],
            },
        },
        Change {
            name: "payload",
            description: "2 kg payload at the tip",
            kind: ChangeKind::Damage {
                damages: vec![Damage::Payload {
                    link: "link3".into(),
                    mass: 2.0,
                }],
            },
        },
        Change {
            name: "removed-point",
            description: "the step-50 point the healthy best option uses is removed",
            kind: ChangeKind::RemoveBestPoint,
        },
        Change {
            name: "moved-point",
            description:
                "the step-50 point the healthy best option uses moves 0.6 m towards the base",
            kind: ChangeKind::MoveBestPoint,
        },
        Change {
            name: "obstacle",
            description: "a 0.3 m circle across the way to the healthy best option's step-50 point",
            kind: ChangeKind::ObstacleOnBestPath,
        },
    ]
}

/// The changed task of `change` for variant `variant` (ignored by damages), from the healthy
/// task; a damage's URDF is `robots_dir/<name>.urdf` (written by [`write_damaged_urdfs`]).
///
/// # Errors
/// [`Error::InvalidParameter`] for a variant beyond the step-50 points.
pub fn changed_task_config(
    healthy: &ReachTaskConfig,
    change: &Change,
    variant: usize,
    robots_dir: &Path,
) -> Result<ReachTaskConfig> {
    let mut config = healthy.clone();
    let set = healthy.diversity_via_point;
    let point = |config: &ReachTaskConfig| -> Result<[f64; 2]> {
        config.via_points[set]
            .points
            .get(variant)
            .copied()
            .ok_or_else(|| Error::invalid("variant", variant, "beyond the step-50 points"))
    };
    match &change.kind {
        ChangeKind::Damage { .. } => {
            config.urdf = robots_dir.join(format!("{}.urdf", change.name));
        }
        ChangeKind::RemoveBestPoint => {
            config = config.without_point(set, variant)?;
        }
        ChangeKind::MoveBestPoint => {
            let p = point(&config)?;
            let norm = p[0].hypot(p[1]);
            let scale = (norm - MOVED_POINT_SHIFT) / norm;
            let via: &mut ViaPoint = &mut config.via_points[set];
            via.points[variant] = [p[0] * scale, p[1] * scale];
        }
        ChangeKind::ObstacleOnBestPath => {
            let p = point(&config)?;
            config
                .obstacles
                .push(versatile::task::reach::Obstacle::Circle {
                    center: [OBSTACLE_POSITION * p[0], OBSTACLE_POSITION * p[1]],
                    radius: OBSTACLE_RADIUS,
                });
        }
    }
    Ok(config)
}

/// Writes `robots_dir/<name>.urdf` for every damage change, from the healthy URDF.
///
/// # Errors
/// The damage's own errors (an unknown joint, …), or a file that cannot be written.
pub fn write_damaged_urdfs(healthy_urdf: &Path, robots_dir: &Path) -> Result<()> {
    let text = std::fs::read_to_string(healthy_urdf).map_err(|e| Error::Urdf {
        path: healthy_urdf.display().to_string(),
        reason: e.to_string(),
    })?;
    std::fs::create_dir_all(robots_dir).map_err(|e| Error::io(robots_dir, e))?;
    for change in changes() {
        if let ChangeKind::Damage { damages } = &change.kind {
            let damaged =
                versatile::robot::damage_urdf(&text, &healthy_urdf.display().to_string(), damages)?;
            let path = robots_dir.join(format!("{}.urdf", change.name));
            versatile::experiment::records::write_atomic(&path, damaged.urdf.as_bytes())?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_least_twelve_changes_with_unique_names() {
        let all = changes();
        assert!(all.len() >= 12);
        let mut names: Vec<_> = all.iter().map(|c| c.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), all.len());
    }

    #[test]
    fn the_moved_point_moves_towards_the_base() {
        let healthy = ReachTaskConfig::default();
        let moved = changes()
            .into_iter()
            .find(|c| c.name == "moved-point")
            .unwrap();
        let config = changed_task_config(&healthy, &moved, 1, Path::new("/nowhere")).unwrap();
        let [x, y] = config.via_points[0].points[1];
        assert!((x - 0.0).abs() < 1e-12 && (y - (2.5 - MOVED_POINT_SHIFT)).abs() < 1e-12);
        assert_eq!(
            config.via_points[0].points[0],
            healthy.via_points[0].points[0]
        );
    }
}
