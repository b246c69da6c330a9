//! Where each part of a lane's observation lies, read from the spec's named fields
//! (`EnvSpec.observation`) rather than counted out by every reader.

use std::fmt;

use crate::v1 as pb;

/// One UAV's fields in the observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UavFields {
    /// `x/D` (`x_m/D` in a fleet).
    pub x: usize,
    /// `y/D`.
    pub y: usize,
    /// `h/h_max`, with altitude control.
    pub h: Option<usize>,
}

/// The index of every field of a lane's observation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObsLayout {
    /// Per node, `b_k`: covered by some UAV now.
    pub covered: Vec<usize>,
    /// Per node, `c_k`: served in this episode.
    pub served: Vec<usize>,
    /// Per UAV, in order.
    pub uavs: Vec<UavFields>,
    /// `zeta/(K*kappa_cov)`, the normalised pheromone.
    pub zeta: usize,
    /// Values per lane.
    pub dim: usize,
}

/// A spec whose observation lacks a field its counts call for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LayoutError(String);

impl fmt::Display for LayoutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "observation layout: {}", self.0)
    }
}

impl std::error::Error for LayoutError {}

impl ObsLayout {
    /// The layout a server's spec describes (a spec of a server from before fleets, without
    /// `num_uavs`, is one UAV's).
    pub fn from_spec(spec: &pb::EnvSpec) -> Result<Self, LayoutError> {
        let names: Vec<&str> = spec.observation.iter().map(|f| f.name.as_str()).collect();
        if names.len() != spec.obs_dim as usize {
            return Err(LayoutError(format!(
                "{} named fields for obs_dim {}",
                names.len(),
                spec.obs_dim
            )));
        }
        Self::from_names(
            &names,
            spec.num_nodes as usize,
            spec.num_uavs.max(1) as usize,
            spec.altitude_control,
        )
    }

    /// The layout of the fields `names` (in order) for K = `nodes` and M = `uavs`.
    pub fn from_names(
        names: &[&str],
        nodes: usize,
        uavs: usize,
        altitude_control: bool,
    ) -> Result<Self, LayoutError> {
        let find = |name: &str| {
            names
                .iter()
                .position(|n| *n == name)
                .ok_or_else(|| LayoutError(format!("no field {name:?} among {}", names.len())))
        };
        let per_node = |what: &str| {
            (1..=nodes)
                .map(|k| find(&format!("{what}_{k}")))
                .collect::<Result<Vec<_>, _>>()
        };
        let uavs = (1..=uavs)
            .map(|m| {
                let suffix = if uavs == 1 {
                    String::new()
                } else {
                    format!("_{m}")
                };
                Ok(UavFields {
                    x: find(&format!("x{suffix}/D"))?,
                    y: find(&format!("y{suffix}/D"))?,
                    h: if altitude_control {
                        Some(find(&format!("h{suffix}/h_max"))?)
                    } else {
                        None
                    },
                })
            })
            .collect::<Result<Vec<_>, LayoutError>>()?;
        Ok(Self {
            covered: per_node("b")?,
            served: per_node("c")?,
            uavs,
            zeta: find("zeta/(K*kappa_cov)")?,
            dim: names.len(),
        })
    }

    /// The served flags of one lane's observation.
    pub fn served(&self, obs: &[f32]) -> Vec<bool> {
        self.served.iter().map(|&i| obs[i] > 0.5).collect()
    }

    /// UAV `m`'s `[x, y]` in metres, the area's side being `side`.
    pub fn position(&self, obs: &[f32], m: usize, side: f64) -> [f64; 2] {
        let u = self.uavs[m];
        [f64::from(obs[u.x]) * side, f64::from(obs[u.y]) * side]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_follows_the_names_and_refuses_a_missing_field() {
        let names = [
            "b_1",
            "b_2",
            "c_1",
            "c_2",
            "x_1/D",
            "y_1/D",
            "h_1/h_max",
            "x_2/D",
            "y_2/D",
            "h_2/h_max",
            "zeta/(K*kappa_cov)",
        ];
        let l = ObsLayout::from_names(&names, 2, 2, true).unwrap();
        assert_eq!(l.covered, [0, 1]);
        assert_eq!(l.served, [2, 3]);
        assert_eq!(
            l.uavs,
            [
                UavFields {
                    x: 4,
                    y: 5,
                    h: Some(6)
                },
                UavFields {
                    x: 7,
                    y: 8,
                    h: Some(9)
                }
            ]
        );
        assert_eq!((l.zeta, l.dim), (10, 11));
        let obs = [0.0, 1.0, 1.0, 0.0, 0.25, 0.5, 0.3, 0.75, 1.0, 0.4, 0.0];
        assert_eq!(l.served(&obs), [true, false]);
        assert_eq!(l.position(&obs, 1, 1000.0), [750.0, 1000.0]);
        let one = ["b_1", "c_1", "x/D", "y/D", "zeta/(K*kappa_cov)"];
        assert_eq!(
            ObsLayout::from_names(&one, 1, 1, false).unwrap().uavs,
            [UavFields {
                x: 2,
                y: 3,
                h: None
            }]
        );
        let e = ObsLayout::from_names(&one, 1, 1, true).unwrap_err();
        assert!(e.to_string().contains("\"h/h_max\""), "{e}");
    }
}
