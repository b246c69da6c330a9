//! The air-to-ground channel (MODEL §2): free-space path loss with Al-Hourani's excess loss,
//! Rician (LoS) or Rayleigh (NLoS) small-scale fading, SNR and coverage.
//!
//! The hot path works in the linear domain: `ρ = G_los|nlos · |h̃|² / d²` with the gains folded
//! once from the dB formula, so a step needs no logarithm per node.

use rand::{Rng, RngExt};
use rand_distr::StandardNormal;

use crate::config::ScenarioConfig;

/// Speed of light, m/s (MODEL §2).
pub const SPEED_OF_LIGHT: f64 = 299_792_458.0;

/// Converts dB to a linear power ratio.
pub fn db_to_lin(db: f64) -> f64 {
    10f64.powf(db / 10.0)
}

/// Converts a linear power ratio to dB.
pub fn lin_to_db(lin: f64) -> f64 {
    10.0 * lin.log10()
}

/// Precomputed channel constants of one scenario.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Channel {
    /// 20log10(f_c) + 20log10(4π/c), dB: the distance-free part of the FSPL (MODEL §2).
    pub fspl_constant_db: f64,
    /// P_tx·10^(−(FSPL₀+η_LoS)/10)/P_N: SNR·d² in LoS with |h̃|² = 1.
    pub gain_los: f64,
    /// The same in NLoS.
    pub gain_nlos: f64,
    /// ρ_th, linear.
    pub threshold: f64,
    /// Mean (specular) amplitude of the Rician fading, sqrt(K/(K+1)).
    rician_mean: f64,
    /// Per-dimension std of the Rician scatter, sqrt(1/(2(K+1))).
    rician_sigma: f64,
}

impl Channel {
    /// The constants of a validated scenario.
    pub fn new(cfg: &ScenarioConfig) -> Self {
        let fspl_constant_db = 20.0 * cfg.carrier_frequency.log10()
            + 20.0 * (4.0 * std::f64::consts::PI / SPEED_OF_LIGHT).log10();
        let budget = cfg.tx_power_dbm - cfg.noise_power_dbm - fspl_constant_db;
        let k = db_to_lin(cfg.rician_k_db);
        Self {
            fspl_constant_db,
            gain_los: db_to_lin(budget - cfg.eta_los),
            gain_nlos: db_to_lin(budget - cfg.eta_nlos),
            threshold: db_to_lin(cfg.snr_threshold_db),
            rician_mean: (k / (k + 1.0)).sqrt(),
            rician_sigma: (1.0 / (2.0 * (k + 1.0))).sqrt(),
        }
    }

    /// Path loss in dB at slant distance `d` (MODEL §2); for reports and tests, not the hot path.
    pub fn path_loss_db(&self, cfg: &ScenarioConfig, d: f64, los: bool) -> f64 {
        20.0 * d.log10() + self.fspl_constant_db + if los { cfg.eta_los } else { cfg.eta_nlos }
    }

    /// One draw of |h̃|², E|h̃|² = 1: Rician with factor K in LoS, Rayleigh otherwise. Always
    /// consumes exactly two standard normals, so the stream does not depend on the geometry.
    #[inline]
    pub fn fading_power<R: Rng + ?Sized>(&self, rng: &mut R, los: bool) -> f64 {
        let a: f64 = rng.sample(StandardNormal);
        let b: f64 = rng.sample(StandardNormal);
        if los {
            let re = self.rician_mean + self.rician_sigma * a;
            let im = self.rician_sigma * b;
            re * re + im * im
        } else {
            0.5 * (a * a + b * b)
        }
    }

    /// Linear SNR at squared slant distance `d2` with fading power `h2`.
    #[inline]
    pub fn snr(&self, d2: f64, los: bool, h2: f64) -> f64 {
        (if los { self.gain_los } else { self.gain_nlos }) * h2 / d2
    }

    /// Largest slant distance at which a LoS link with |h̃|² = 1 is covered, m.
    pub fn los_coverage_slant(&self) -> f64 {
        (self.gain_los / self.threshold).sqrt()
    }

    /// Horizontal LoS coverage radius at altitude `h` with |h̃|² = 1, m (0 if out of reach).
    pub fn los_coverage_radius(&self, h: f64) -> f64 {
        let d = self.los_coverage_slant();
        if d > h { (d * d - h * h).sqrt() } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn fspl_constant_and_coverage_radius_match_spec() {
        let cfg = ScenarioConfig::default();
        let ch = Channel::new(&cfg);
        // 20log10(2e9) + 20log10(4π/c) = 38.4684 dB.
        assert!(
            (ch.fspl_constant_db - 38.4684).abs() < 1e-4,
            "{}",
            ch.fspl_constant_db
        );
        // ≈210 m slant, ≈187 m horizontal at H = 95 m.
        let slant = ch.los_coverage_slant();
        assert!((slant - 209.8).abs() < 0.5, "{slant}");
        let r = ch.los_coverage_radius(95.0);
        assert!((r - 187.1).abs() < 0.5, "{r}");
        // At the slant radius the dB formula gives exactly the threshold.
        let snr_db = cfg.tx_power_dbm - cfg.noise_power_dbm - ch.path_loss_db(&cfg, slant, true);
        assert!((snr_db - cfg.snr_threshold_db).abs() < 1e-9, "{snr_db}");
        // The linear hot path agrees with the dB formula.
        let d = 150.0;
        let lin = lin_to_db(ch.snr(d * d, false, 1.0));
        let db = cfg.tx_power_dbm - cfg.noise_power_dbm - ch.path_loss_db(&cfg, d, false);
        assert!((lin - db).abs() < 1e-9);
    }

    fn moments(ch: &Channel, los: bool, n: usize) -> (f64, f64) {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let xs: Vec<f64> = (0..n).map(|_| ch.fading_power(&mut rng, los)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        (mean, var)
    }

    #[test]
    fn fading_has_unit_power_and_the_right_variance() {
        let cfg = ScenarioConfig::default();
        let ch = Channel::new(&cfg);
        let n = 400_000;
        // Rician: E|h|² = 1, Var|h|² = (1 + 2K)/(K + 1)².
        let k = db_to_lin(cfg.rician_k_db);
        let (m, v) = moments(&ch, true, n);
        let want = (1.0 + 2.0 * k) / (k + 1.0).powi(2);
        assert!((m - 1.0).abs() < 0.002, "rician mean {m}");
        assert!((v - want).abs() / want < 0.02, "rician var {v} vs {want}");
        // Rayleigh: |h|² ~ Exp(1): mean 1, variance 1.
        let (m, v) = moments(&ch, false, n);
        assert!((m - 1.0).abs() < 0.01, "rayleigh mean {m}");
        assert!((v - 1.0).abs() < 0.03, "rayleigh var {v}");
    }
}
