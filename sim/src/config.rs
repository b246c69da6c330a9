//! The scenario: every parameter of MODEL §1–4 with its default, loadable from TOML or
//! JSON, and validated as a whole (every bad field reported, by name).

use serde::{Deserialize, Serialize};

use crate::error::{ConfigError, FieldError};
use crate::geometry::{Building, ExplicitMap};

/// Rotary-wing propulsion parameters (MODEL §3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Propulsion {
    /// P0, blade profile power in hover, W.
    pub blade_power: f64,
    /// P1, induced power in hover, W.
    pub induced_power: f64,
    /// U_tip, rotor blade tip speed, m/s.
    pub tip_speed: f64,
    /// v0, mean rotor induced velocity in hover, m/s.
    pub mean_induced_velocity: f64,
    /// d0, fuselage drag ratio.
    pub fuselage_drag_ratio: f64,
    /// s, rotor solidity.
    pub rotor_solidity: f64,
    /// ρ, air density, kg/m³.
    pub air_density: f64,
    /// A, rotor disc area, m².
    pub rotor_disc_area: f64,
    /// W, the UAV's weight, N: climbing at rate v_z costs W·v_z on top of the level-flight power
    /// (3D flight only; MODEL §8).
    pub weight: f64,
}

impl Default for Propulsion {
    fn default() -> Self {
        Self {
            blade_power: 79.8563,
            induced_power: 88.6279,
            tip_speed: 120.0,
            mean_induced_velocity: 4.03,
            fuselage_drag_ratio: 0.6,
            rotor_solidity: 0.05,
            air_density: 1.225,
            rotor_disc_area: 0.503,
            weight: 20.0,
        }
    }
}

/// Every parameter of one scenario. `Default` is the model's default scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScenarioConfig {
    /// D, side of the square area, m (§1).
    pub area_side: f64,
    /// α, built-up ratio of ITU-R P.1410 (§1).
    pub built_up_ratio: f64,
    /// β, buildings per km² (§1).
    pub buildings_per_km2: f64,
    /// λ, Rayleigh scale of building heights, m (§1).
    pub height_scale: f64,
    /// Lower clip of building heights, m (§1).
    pub height_min: f64,
    /// Upper clip of building heights, m (§1).
    pub height_max: f64,
    /// H, UAV altitude, m (§1).
    pub altitude: f64,
    /// K, number of ground nodes. `None`: 25, or the explicit map's node count (§1).
    pub num_nodes: Option<u32>,
    /// Seed fixing the map and the nodes (§1).
    pub scenario_seed: u64,
    /// A user-supplied map replacing the lattice and the node placement (§1).
    pub map: Option<ExplicitMap>,
    /// f_c, carrier frequency, Hz (§2).
    pub carrier_frequency: f64,
    /// η_LoS, excess path loss in LoS, dB (§2).
    pub eta_los: f64,
    /// η_NLoS, excess path loss in NLoS, dB (§2).
    pub eta_nlos: f64,
    /// Rician K factor of LoS links, dB (§2).
    pub rician_k_db: f64,
    /// P_tx, node transmit power, dBm (§2).
    pub tx_power_dbm: f64,
    /// P_N, noise power, dBm (§2).
    pub noise_power_dbm: f64,
    /// ρ_th, coverage SNR threshold, dB (§2).
    pub snr_threshold_db: f64,
    /// K_up, most nodes served in one step (§3).
    pub max_served_per_step: u32,
    /// W, bandwidth per node, Hz (§3).
    pub bandwidth: f64,
    /// D_file, data per node, bits (§3).
    pub file_size_bits: f64,
    /// κ, guard against a zero rate in the hover time (§3).
    pub rate_guard: f64,
    /// δ_ft, flight time of one step, s (§3).
    pub flight_time: f64,
    /// Propulsion power model (§3).
    pub propulsion: Propulsion,
    /// v_max, m/s (§4).
    pub max_speed: f64,
    /// κ_cov, pheromone per newly served node (§4).
    pub kappa_cov: f64,
    /// κ_dis, pheromone lost per step (§4).
    pub kappa_dis: f64,
    /// P_ob, pheromone lost on a cancelled move. `None`: 1/K (§4).
    pub boundary_penalty: Option<f64>,
    /// N_max, steps per episode (§4).
    pub max_steps: u32,
    /// Dense reward (true) or completion bonus only (false) (§5, trick 2).
    pub reward_shaping: bool,
    /// M, UAVs per lane; 1 is the paper's model (§8, fleet).
    pub num_uavs: u32,
    /// Smallest distance between two UAVs, m: a move that would bring two UAVs closer than this
    /// (and closer than they were) is cancelled like a boundary violation. `None`: no limit (§8).
    pub min_separation: Option<f64>,
    /// Each UAV's altitude for the next step as a third action component; `false` flies at
    /// `altitude` throughout, as the paper does (§8, 3D flight).
    pub altitude_control: bool,
    /// h_min, the lowest altitude an action may ask for, m. `None`: the tallest building the
    /// scenario can hold (`height_max`, or the explicit map's tallest) plus
    /// [`ALTITUDE_MARGIN`] (§8).
    pub altitude_min: Option<f64>,
    /// h_max, the highest altitude an action may ask for, m (§8).
    pub altitude_max: f64,
    /// Largest climb or descent rate, m/s: a step changes the altitude by at most this times δ_ft
    /// (§8).
    pub climb_rate: f64,
}

/// Clearance above the tallest building of the default lowest altitude h_min, m (MODEL §8).
pub const ALTITUDE_MARGIN: f64 = 10.0;

/// The default K when neither `num_nodes` nor an explicit map says otherwise.
pub const DEFAULT_NUM_NODES: u32 = 25;

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            area_side: 1000.0,
            built_up_ratio: 0.3,
            buildings_per_km2: 144.0,
            height_scale: 50.0,
            height_min: 10.0,
            height_max: 50.0,
            altitude: 95.0,
            num_nodes: None,
            scenario_seed: 0,
            map: None,
            carrier_frequency: 2e9,
            eta_los: 0.1,
            eta_nlos: 21.0,
            rician_k_db: 15.0,
            tx_power_dbm: 10.0,
            noise_power_dbm: -75.0,
            snr_threshold_db: 0.0,
            max_served_per_step: 6,
            bandwidth: 10e6,
            file_size_bits: 10e6,
            rate_guard: 1e-9,
            flight_time: 2.5,
            propulsion: Propulsion::default(),
            max_speed: 20.0,
            kappa_cov: 10.0,
            kappa_dis: 1.0,
            boundary_penalty: None,
            max_steps: 200,
            reward_shaping: true,
            num_uavs: 1,
            min_separation: None,
            altitude_control: false,
            altitude_min: None,
            altitude_max: 200.0,
            climb_rate: 5.0,
        }
    }
}

/// Geometry of the ITU-R P.1410 lattice implied by α, β and D (MODEL §1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lattice {
    /// Footprint side W = 1000·sqrt(α/β), m.
    pub width: f64,
    /// Street width S = 1000/sqrt(β) − W, m.
    pub street: f64,
    /// Pitch W + S, m.
    pub pitch: f64,
    /// Buildings per row (and per column): ⌊D / pitch⌋.
    pub per_side: u64,
}

impl ScenarioConfig {
    /// Parses a scenario from TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))
    }

    /// Parses a scenario from JSON text.
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        serde_json::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))
    }

    /// Reads a scenario file; `.json` is JSON, anything else TOML.
    pub fn from_path(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Parse(format!("{}: {e}", path.display())))?;
        let parsed = if path.extension().is_some_and(|e| e == "json") {
            Self::from_json(&text)
        } else {
            Self::from_toml(&text)
        };
        parsed.map_err(|e| match e {
            ConfigError::Parse(m) => ConfigError::Parse(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// K: the explicit map's node count, else `num_nodes`, else 25.
    pub fn k(&self) -> u32 {
        match (&self.map, self.num_nodes) {
            (Some(map), _) => u32::try_from(map.nodes.len()).unwrap_or(u32::MAX),
            (None, Some(k)) => k,
            (None, None) => DEFAULT_NUM_NODES,
        }
    }

    /// P_ob: the configured boundary penalty, else 1/K (MODEL §4).
    pub fn boundary_penalty(&self) -> f64 {
        self.boundary_penalty
            .unwrap_or_else(|| 1.0 / f64::from(self.k().max(1)))
    }

    /// Observation length: `2K + M·(2 + altitude_control) + 1`, 2K + 3 in the paper's model
    /// (MODEL §4, §8).
    pub fn obs_dim(&self) -> usize {
        2 * self.k() as usize + self.num_uavs as usize * self.uav_obs_dim() + 1
    }

    /// Observation entries per UAV: `x/D, y/D` and, with altitude control, `h/h_max`.
    pub fn uav_obs_dim(&self) -> usize {
        2 + usize::from(self.altitude_control)
    }

    /// Action components per UAV: `[θ, v]`, or `[θ, v, h]` with altitude control.
    pub fn uav_action_dim(&self) -> usize {
        2 + usize::from(self.altitude_control)
    }

    /// Action components per lane: M × [`uav_action_dim`](Self::uav_action_dim).
    pub fn action_dim(&self) -> usize {
        self.num_uavs as usize * self.uav_action_dim()
    }

    /// The tallest building the scenario can hold, m: the explicit map's tallest, else the
    /// lattice's upper height clip.
    pub fn tallest_building(&self) -> f64 {
        match &self.map {
            Some(m) => m.buildings.iter().map(|b| b.height).fold(0.0, f64::max),
            None => self.height_max,
        }
    }

    /// The time a node's file takes to upload over a link of linear SNR `snr`, s (MODEL §3):
    /// `S / (W·log2(1 + SNR) + guard)`.
    pub fn upload_time(&self, snr: f64) -> f64 {
        self.file_size_bits / (self.bandwidth * (1.0 + snr).log2() + self.rate_guard)
    }

    /// h_min: the configured lowest altitude, else the tallest building plus
    /// [`ALTITUDE_MARGIN`] (MODEL §8).
    pub fn altitude_min(&self) -> f64 {
        self.altitude_min
            .unwrap_or_else(|| self.tallest_building() + ALTITUDE_MARGIN)
    }

    /// The lattice implied by α, β, D (MODEL §1).
    pub fn lattice(&self) -> Lattice {
        let width = 1000.0 * (self.built_up_ratio / self.buildings_per_km2).sqrt();
        let pitch = 1000.0 / self.buildings_per_km2.sqrt();
        // A tiny tolerance so that D = 1000, β = 144 gives 12 and not 11.999…
        let per_side = (self.area_side / pitch * (1.0 + 1e-12)).floor();
        Self::lattice_from(width, pitch, per_side)
    }

    fn lattice_from(width: f64, pitch: f64, per_side: f64) -> Lattice {
        let per_side = if per_side.is_finite() && per_side > 0.0 {
            per_side.min(u32::MAX as f64) as u64
        } else {
            0
        };
        Lattice {
            width,
            street: pitch - width,
            pitch,
            per_side,
        }
    }

    /// Number of buildings the scenario will hold (explicit or lattice), without building it.
    pub fn building_count(&self) -> u64 {
        match &self.map {
            Some(map) => map.buildings.len() as u64,
            None if self.built_up_ratio == 0.0 => 0,
            None => self
                .lattice()
                .per_side
                .saturating_mul(self.lattice().per_side),
        }
    }

    /// Checks every field; returns all problems at once, each naming its field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut errs = Vec::new();
        let mut check = |field: &str, ok: bool, what: &str, value: String| {
            if !ok {
                errs.push(FieldError {
                    field: field.to_owned(),
                    message: format!("{what}, got {value}"),
                });
            }
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let fin = |v: f64| v.is_finite();

        check(
            "area_side",
            pos(self.area_side),
            "must be a finite number > 0",
            self.area_side.to_string(),
        );
        check(
            "built_up_ratio",
            self.built_up_ratio.is_finite() && (0.0..1.0).contains(&self.built_up_ratio),
            "must be in [0, 1)",
            self.built_up_ratio.to_string(),
        );
        check(
            "buildings_per_km2",
            pos(self.buildings_per_km2),
            "must be a finite number > 0",
            self.buildings_per_km2.to_string(),
        );
        check(
            "height_scale",
            pos(self.height_scale),
            "must be a finite number > 0",
            self.height_scale.to_string(),
        );
        check(
            "height_min",
            nonneg(self.height_min),
            "must be a finite number >= 0",
            self.height_min.to_string(),
        );
        check(
            "height_max",
            fin(self.height_max) && self.height_max >= self.height_min,
            "must be finite and >= height_min",
            self.height_max.to_string(),
        );
        check(
            "altitude",
            pos(self.altitude),
            "must be a finite number > 0",
            self.altitude.to_string(),
        );
        if let Some(k) = self.num_nodes {
            check("num_nodes", k >= 1, "must be >= 1", k.to_string());
            if let Some(map) = &self.map {
                check(
                    "num_nodes",
                    k as usize == map.nodes.len(),
                    "must equal the explicit map's node count (or be left unset)",
                    format!("{k} for {} nodes", map.nodes.len()),
                );
            }
        }
        check(
            "carrier_frequency",
            pos(self.carrier_frequency),
            "must be a finite number > 0",
            self.carrier_frequency.to_string(),
        );
        check(
            "eta_los",
            fin(self.eta_los),
            "must be finite",
            self.eta_los.to_string(),
        );
        check(
            "eta_nlos",
            fin(self.eta_nlos),
            "must be finite",
            self.eta_nlos.to_string(),
        );
        check(
            "rician_k_db",
            fin(self.rician_k_db),
            "must be finite",
            self.rician_k_db.to_string(),
        );
        check(
            "tx_power_dbm",
            fin(self.tx_power_dbm),
            "must be finite",
            self.tx_power_dbm.to_string(),
        );
        check(
            "noise_power_dbm",
            fin(self.noise_power_dbm),
            "must be finite",
            self.noise_power_dbm.to_string(),
        );
        check(
            "snr_threshold_db",
            fin(self.snr_threshold_db),
            "must be finite",
            self.snr_threshold_db.to_string(),
        );
        check(
            "max_served_per_step",
            self.max_served_per_step >= 1,
            "must be >= 1",
            self.max_served_per_step.to_string(),
        );
        check(
            "bandwidth",
            pos(self.bandwidth),
            "must be a finite number > 0",
            self.bandwidth.to_string(),
        );
        check(
            "file_size_bits",
            nonneg(self.file_size_bits),
            "must be a finite number >= 0",
            self.file_size_bits.to_string(),
        );
        check(
            "rate_guard",
            pos(self.rate_guard),
            "must be a finite number > 0",
            self.rate_guard.to_string(),
        );
        check(
            "flight_time",
            pos(self.flight_time),
            "must be a finite number > 0",
            self.flight_time.to_string(),
        );
        let p = &self.propulsion;
        for (name, v) in [
            ("propulsion.blade_power", p.blade_power),
            ("propulsion.induced_power", p.induced_power),
            ("propulsion.fuselage_drag_ratio", p.fuselage_drag_ratio),
            ("propulsion.rotor_solidity", p.rotor_solidity),
            ("propulsion.air_density", p.air_density),
            ("propulsion.rotor_disc_area", p.rotor_disc_area),
        ] {
            check(
                name,
                nonneg(v),
                "must be a finite number >= 0",
                v.to_string(),
            );
        }
        for (name, v) in [
            ("propulsion.tip_speed", p.tip_speed),
            ("propulsion.mean_induced_velocity", p.mean_induced_velocity),
        ] {
            check(name, pos(v), "must be a finite number > 0", v.to_string());
        }
        check(
            "max_speed",
            nonneg(self.max_speed),
            "must be a finite number >= 0",
            self.max_speed.to_string(),
        );
        check(
            "kappa_cov",
            pos(self.kappa_cov),
            "must be a finite number > 0",
            self.kappa_cov.to_string(),
        );
        check(
            "kappa_dis",
            nonneg(self.kappa_dis),
            "must be a finite number >= 0",
            self.kappa_dis.to_string(),
        );
        if let Some(pob) = self.boundary_penalty {
            check(
                "boundary_penalty",
                nonneg(pob),
                "must be a finite number >= 0",
                pob.to_string(),
            );
        }
        check(
            "max_steps",
            self.max_steps >= 1,
            "must be >= 1",
            self.max_steps.to_string(),
        );
        check(
            "propulsion.weight",
            nonneg(p.weight),
            "must be a finite number >= 0",
            p.weight.to_string(),
        );
        check(
            "num_uavs",
            self.num_uavs >= 1,
            "must be >= 1",
            self.num_uavs.to_string(),
        );
        if let Some(s) = self.min_separation {
            check(
                "min_separation",
                nonneg(s),
                "must be a finite number >= 0",
                s.to_string(),
            );
        }
        if self.altitude_control {
            let (lo, hi) = (self.altitude_min(), self.altitude_max);
            check(
                "altitude_min",
                pos(lo),
                "must be a finite number > 0",
                lo.to_string(),
            );
            check(
                "altitude_max",
                fin(hi) && hi > lo,
                "must be finite and > altitude_min",
                format!("{hi} (altitude_min {lo})"),
            );
            check(
                "altitude",
                (lo..=hi).contains(&self.altitude),
                "is the start altitude with altitude_control and must lie in [altitude_min, altitude_max]",
                format!("{} for [{lo}, {hi}]", self.altitude),
            );
            check(
                "climb_rate",
                pos(self.climb_rate),
                "must be a finite number > 0",
                self.climb_rate.to_string(),
            );
        }

        if let Some(map) = &self.map {
            check(
                "map.nodes",
                !map.nodes.is_empty(),
                "must hold at least one node",
                "0 nodes".into(),
            );
            for (i, b) in map.buildings.iter().enumerate() {
                if let Err(m) = b.validate() {
                    errs.push(FieldError {
                        field: format!("map.buildings[{i}]"),
                        message: m,
                    });
                }
            }
            for (i, n) in map.nodes.iter().enumerate() {
                let field = format!("map.nodes[{i}]");
                if !(n.x.is_finite() && n.y.is_finite()) {
                    errs.push(FieldError {
                        field,
                        message: format!("must be finite, got ({}, {})", n.x, n.y),
                    });
                } else if !(0.0..=self.area_side).contains(&n.x)
                    || !(0.0..=self.area_side).contains(&n.y)
                {
                    errs.push(FieldError {
                        field,
                        message: format!(
                            "({}, {}) lies outside the area [0, {}]^2",
                            n.x, n.y, self.area_side
                        ),
                    });
                } else if let Some(j) = map
                    .buildings
                    .iter()
                    .position(|b: &Building| b.contains_2d(n.x, n.y))
                {
                    errs.push(FieldError {
                        field,
                        message: format!("({}, {}) lies inside building {j}", n.x, n.y),
                    });
                }
            }
        }
        if errs.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Invalid(errs))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Point;

    #[test]
    fn default_lattice_matches_spec() {
        let c = ScenarioConfig::default();
        let l = c.lattice();
        assert!((l.width - 45.6435).abs() < 1e-3, "{}", l.width);
        assert!((l.street - 37.6898).abs() < 1e-3, "{}", l.street);
        assert!((l.pitch - 83.3333).abs() < 1e-3, "{}", l.pitch);
        assert_eq!(l.per_side, 12);
        assert_eq!(c.building_count(), 144);
        assert_eq!(c.k(), 25);
        assert_eq!(c.obs_dim(), 53);
        assert!((c.boundary_penalty() - 0.04).abs() < 1e-15);
    }

    #[test]
    fn validate_reports_every_bad_field() {
        let c = ScenarioConfig {
            area_side: -1.0,
            altitude: f64::NAN,
            num_nodes: Some(0),
            max_steps: 0,
            ..Default::default()
        };
        let ConfigError::Invalid(errs) = c.validate().unwrap_err() else {
            panic!("expected Invalid");
        };
        let fields: Vec<_> = errs.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(fields, ["area_side", "altitude", "num_nodes", "max_steps"]);
    }

    #[test]
    fn explicit_nodes_outside_or_inside_buildings_are_rejected() {
        let c = ScenarioConfig {
            map: Some(ExplicitMap {
                buildings: vec![Building {
                    x0: 10.0,
                    y0: 10.0,
                    x1: 20.0,
                    y1: 20.0,
                    height: 30.0,
                }],
                nodes: vec![
                    Point { x: 15.0, y: 15.0 },
                    Point { x: 2000.0, y: 1.0 },
                    Point { x: 1.0, y: 1.0 },
                ],
            }),
            ..Default::default()
        };
        let msg = c.validate().unwrap_err().to_string();
        assert!(
            msg.contains("map.nodes[0]") && msg.contains("inside building 0"),
            "{msg}"
        );
        assert!(
            msg.contains("map.nodes[1]") && msg.contains("outside the area"),
            "{msg}"
        );
        assert!(!msg.contains("map.nodes[2]"), "{msg}");
        assert_eq!(c.k(), 3);
    }

    #[test]
    fn toml_and_json_round_trip() {
        let c = ScenarioConfig {
            num_nodes: Some(40),
            altitude: 80.0,
            ..Default::default()
        };
        let t = toml::to_string(&c).unwrap();
        assert_eq!(ScenarioConfig::from_toml(&t).unwrap(), c);
        let j = serde_json::to_string(&c).unwrap();
        assert_eq!(ScenarioConfig::from_json(&j).unwrap(), c);
        let partial =
            ScenarioConfig::from_toml("num_nodes = 10\n[propulsion]\ntip_speed = 100.0\n").unwrap();
        assert_eq!(partial.k(), 10);
        assert_eq!(partial.propulsion.tip_speed, 100.0);
        assert_eq!(partial.altitude, 95.0);
        assert!(ScenarioConfig::from_toml("altitud = 3").is_err());
    }
}
