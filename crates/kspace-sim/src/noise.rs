//! The simulators' pixel noise.

use rand::Rng;

/// A draw from the standard normal distribution (Box-Muller; `u1` in
/// (0, 1] keeps the log finite).
pub(crate) fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
