//! The minimum-jerk joint reference that the `episodes` bench and `examples/batch_profile.rs`
//! track, and whose shape `tests/batch.rs` gives each of its lanes.

/// Steps of one episode.
pub const STEPS: usize = 100;
/// The simulator's time step (s): `STEPS` of them make the 1 s move.
pub const DT: f64 = 0.01;

/// A 1 s minimum-jerk move from `from` to `to` at time `s` (s, from 0 to 1): its rows are the
/// joint positions, velocities and accelerations.
pub fn minimum_jerk(from: [f64; 3], to: [f64; 3], s: f64) -> [[f64; 3]; 3] {
    let p = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
    let v = 30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4);
    let a = 60.0 * s - 180.0 * s.powi(2) + 120.0 * s.powi(3);
    let mut r = [[0.0; 3]; 3];
    for j in 0..3 {
        let d = to[j] - from[j];
        r[0][j] = from[j] + d * p;
        r[1][j] = d * v;
        r[2][j] = d * a;
    }
    r
}

/// A minimum-jerk reference from (π, 0, 0) to (π − 1, 1, −1) over 1 s, precomputed.
pub fn reference() -> Vec<[[f64; 3]; 3]> {
    let (from, to) = (
        [std::f64::consts::PI, 0.0, 0.0],
        [std::f64::consts::PI - 1.0, 1.0, -1.0],
    );
    (0..STEPS)
        .map(|k| minimum_jerk(from, to, k as f64 * DT))
        .collect()
}
