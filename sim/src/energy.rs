//! Rotary-wing propulsion power (MODEL §3).

use crate::config::Propulsion;

/// Propulsion power at horizontal speed `v` (m/s), W:
/// `P0(1+3v²/U²) + P1·(sqrt(1+v⁴/(4v0⁴)) − v²/(2v0²))^½ + ½·d0·ρ·s·A·v³` (MODEL §3).
pub fn propulsion_power(p: &Propulsion, v: f64) -> f64 {
    let v2 = v * v;
    let v0_2 = p.mean_induced_velocity * p.mean_induced_velocity;
    let blade = p.blade_power * (1.0 + 3.0 * v2 / (p.tip_speed * p.tip_speed));
    let induced_term = (1.0 + v2 * v2 / (4.0 * v0_2 * v0_2)).sqrt() - v2 / (2.0 * v0_2);
    // The bracket is positive in exact arithmetic; clamp rounding at large v.
    let induced = p.induced_power * induced_term.max(0.0).sqrt();
    let parasite =
        0.5 * p.fuselage_drag_ratio * p.air_density * p.rotor_solidity * p.rotor_disc_area * v2 * v;
    blade + induced + parasite
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_values_from_spec() {
        let p = Propulsion::default();
        for (v, want) in [(0.0, 168.484), (10.0, 126.029), (20.0, 178.296)] {
            let got = propulsion_power(&p, v);
            assert!((got - want).abs() < 5e-4, "P({v}) = {got}, want {want}");
        }
    }
}
