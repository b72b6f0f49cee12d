//! Motion profiles shared by the controllers.

/// Minimum-jerk shape `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` and its derivative
/// `ds/dτ = 30τ²(1 − τ)²`, τ clamped to [0, 1] (Flash & Hogan 1985). The one minimum-jerk
/// profile of the runtime: the replay's approach and the supervisor's transfer blend
/// ([`crate::supervisor::smoothstep_weight`]) both use it.
pub fn minimum_jerk(tau: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let s = t * t * t * (10.0 + t * (-15.0 + 6.0 * t));
    let ds = 30.0 * t * t * (1.0 - t) * (1.0 - t);
    (s, ds)
}
