//! Helpers shared by the damaged-arm tests (`robot_damage.rs`, `robot_damage_sim.rs`).
#![allow(dead_code)]

use std::path::PathBuf;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use versatile::robot::{damage_urdf, Damage, DamagedUrdf, PlanarChain};
use versatile::Error;

pub fn manifest(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

pub fn shipped_3link() -> String {
    std::fs::read_to_string(manifest("robots/planar_3link.urdf")).unwrap()
}

pub fn random_q(rng: &mut ChaCha8Rng) -> [f64; 3] {
    [
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
    ]
}

pub fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

pub const G: f64 = 9.81;

pub fn damage(file: &str, damages: &[Damage]) -> Result<DamagedUrdf, Error> {
    let text = std::fs::read_to_string(manifest(file)).unwrap();
    damage_urdf(&text, file, damages)
}

pub fn damaged(file: &str, damages: &[Damage]) -> DamagedUrdf {
    damage(file, damages).unwrap()
}

pub fn lock(joint: &str, angle: f64) -> Damage {
    Damage::Lock {
        joint: joint.into(),
        angle,
    }
}

pub fn offset(joint: &str, radians: f64) -> Damage {
    Damage::Offset {
        joint: joint.into(),
        radians,
    }
}

pub fn scale(link: &str, factor: f64) -> Damage {
    Damage::ScaleLink {
        link: link.into(),
        factor,
    }
}

pub fn weaken(joint: &str, factor: f64) -> Damage {
    Damage::Weaken {
        joint: joint.into(),
        factor,
    }
}

pub fn payload(link: &str, mass: f64) -> Damage {
    Damage::Payload {
        link: link.into(),
        mass,
    }
}

/// The undamaged chain of `file`.
pub fn intact(file: &str) -> PlanarChain {
    PlanarChain::from_urdf_file(manifest(file)).unwrap()
}

pub const ARM: &str = "robots/planar_3link.urdf";
