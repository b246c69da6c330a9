//! The urban map: the ITU-R P.1410 lattice of box buildings or a user's explicit map, and the
//! ground nodes, all fixed by the scenario seed (MODEL §1).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::ScenarioConfig;
use crate::error::ConfigError;
pub use crate::geometry::{Building, ExplicitMap, Point};

/// Most placement attempts per node before the scenario is declared unplaceable.
const PLACEMENT_ATTEMPTS_PER_NODE: u32 = 100_000;

/// The buildings and nodes of a validated scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct CityMap {
    /// Every building.
    pub buildings: Vec<Building>,
    /// Every ground node, in index order.
    pub nodes: Vec<Point>,
}

impl CityMap {
    /// Builds the map of a validated scenario: the explicit map, or the seeded lattice and nodes.
    pub fn generate(cfg: &ScenarioConfig) -> Result<Self, ConfigError> {
        if let Some(map) = &cfg.map {
            return Ok(Self {
                buildings: map.buildings.clone(),
                nodes: map.nodes.clone(),
            });
        }
        // One generator for the whole scenario: heights first (row-major), then the nodes.
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.scenario_seed);
        let buildings = lattice_buildings(cfg, &mut rng);
        let nodes = place_nodes(cfg, &buildings, &mut rng)?;
        Ok(Self { buildings, nodes })
    }
}

/// ITU-R P.1410 lattice centred in the area, Rayleigh heights clipped to the range (MODEL §1).
fn lattice_buildings(cfg: &ScenarioConfig, rng: &mut ChaCha8Rng) -> Vec<Building> {
    let footprints = lattice_footprints(cfg);
    let mut out = Vec::with_capacity(footprints.len());
    for b in footprints {
        out.push(Building {
            height: rayleigh(rng, cfg.height_scale).clamp(cfg.height_min, cfg.height_max),
            ..b
        });
    }
    out
}

/// The lattice's buildings in their order (row-major: y outer, x inner) with their footprints and
/// the height `height_max` in place of the drawn one (which is at most that). The map and the
/// memory estimate both take the footprints from here.
pub(crate) fn lattice_footprints(cfg: &ScenarioConfig) -> impl ExactSizeIterator<Item = Building> {
    let l = cfg.lattice();
    let n = if cfg.built_up_ratio == 0.0 {
        0
    } else {
        l.per_side as usize
    };
    let offset = (cfg.area_side - l.pitch * n as f64) / 2.0 + l.street / 2.0;
    let height = cfg.height_max;
    (0..n * n).map(move |idx| {
        let (j, i) = (idx / n, idx % n);
        let x0 = offset + l.pitch * i as f64;
        let y0 = offset + l.pitch * j as f64;
        Building {
            x0,
            y0,
            x1: x0 + l.width,
            y1: y0 + l.width,
            height,
        }
    })
}

/// A Rayleigh draw with scale σ by inversion: σ·sqrt(−2 ln U), U ∈ (0, 1].
fn rayleigh(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    sigma * (-2.0 * u.ln()).sqrt()
}

/// K nodes uniform in the area, rejection-sampled outside every footprint (MODEL §1, choice).
fn place_nodes(
    cfg: &ScenarioConfig,
    buildings: &[Building],
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Point>, ConfigError> {
    let k = cfg.k() as usize;
    let l = cfg.lattice();
    let offset = (cfg.area_side - l.pitch * l.per_side as f64) / 2.0 + l.street / 2.0;
    let n = l.per_side as i64;
    // The lattice makes the footprint test O(1): only the lattice cell under the point can hold it.
    let inside = |x: f64, y: f64| {
        if buildings.is_empty() {
            return false;
        }
        let ci = ((x - offset) / l.pitch).floor() as i64;
        let cj = ((y - offset) / l.pitch).floor() as i64;
        (ci - 1..=ci + 1).any(|i| {
            (cj - 1..=cj + 1).any(|j| {
                (0..n).contains(&i)
                    && (0..n).contains(&j)
                    && buildings[(j * n + i) as usize].contains_2d(x, y)
            })
        })
    };
    let mut nodes = Vec::with_capacity(k);
    for idx in 0..k {
        let mut placed = false;
        for _ in 0..PLACEMENT_ATTEMPTS_PER_NODE {
            let x = rng.random::<f64>() * cfg.area_side;
            let y = rng.random::<f64>() * cfg.area_side;
            if !inside(x, y) {
                nodes.push(Point { x, y });
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(ConfigError::field(
                "num_nodes",
                format!(
                    "could not place node {idx} outside the buildings in {PLACEMENT_ATTEMPTS_PER_NODE} tries"
                ),
            ));
        }
    }
    Ok(nodes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lattice_is_centred_and_heights_clipped() {
        let cfg = ScenarioConfig::default();
        let map = CityMap::generate(&cfg).unwrap();
        assert_eq!(map.buildings.len(), 144);
        let first = map.buildings[0];
        let last = map.buildings[143];
        assert!(
            (first.x0 - (cfg.area_side - last.x1)).abs() < 1e-9,
            "{first:?} {last:?}"
        );
        assert!((first.y0 - (cfg.area_side - last.y1)).abs() < 1e-9);
        assert!(
            map.buildings
                .iter()
                .all(|b| (10.0..=50.0).contains(&b.height))
        );
        // Rayleigh(σ = 50) clipped at 50 puts P(X > σ) = e^(-1/2) ≈ 61% of the mass on the upper
        // clip (≈ 87 of 144) and P(X < 10) ≈ 2% on the lower one.
        let at_top = map.buildings.iter().filter(|b| b.height == 50.0).count();
        assert!((70..105).contains(&at_top), "{at_top}");
    }

    #[test]
    fn nodes_avoid_footprints_and_depend_on_the_seed_only() {
        let cfg = ScenarioConfig {
            num_nodes: Some(200),
            ..Default::default()
        };
        let a = CityMap::generate(&cfg).unwrap();
        let b = CityMap::generate(&cfg).unwrap();
        assert_eq!(a, b);
        for n in &a.nodes {
            assert!(
                !a.buildings.iter().any(|bd| bd.contains_2d(n.x, n.y)),
                "{n:?}"
            );
            assert!((0.0..=cfg.area_side).contains(&n.x) && (0.0..=cfg.area_side).contains(&n.y));
        }
        let c = CityMap::generate(&ScenarioConfig {
            scenario_seed: 1,
            ..cfg
        })
        .unwrap();
        assert_ne!(a.nodes, c.nodes);
    }

    #[test]
    fn zero_built_up_ratio_has_no_buildings() {
        let cfg = ScenarioConfig {
            built_up_ratio: 0.0,
            ..Default::default()
        };
        assert!(CityMap::generate(&cfg).unwrap().buildings.is_empty());
    }
}
