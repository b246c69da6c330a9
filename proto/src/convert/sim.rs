//! The conversions between the wire messages and the simulation core's types (feature `sim`).

use super::pack_f32;
use crate::v1 as pb;
use uavdc_sim::{
    Autoreset, Building, ExplicitMap, Point, Propulsion, ScenarioConfig, VecEnv, World,
};

/// The scenario of a request: model defaults overridden by every field that is set.
pub fn scenario_from_proto(s: Option<&pb::Scenario>) -> ScenarioConfig {
    let mut c = ScenarioConfig::default();
    let Some(s) = s else { return c };
    macro_rules! set {
        ($($f:ident),*) => { $( if let Some(v) = s.$f { c.$f = v; } )* };
    }
    set!(
        area_side,
        built_up_ratio,
        buildings_per_km2,
        height_scale,
        height_min,
        height_max,
        altitude,
        scenario_seed,
        carrier_frequency,
        eta_los,
        eta_nlos,
        rician_k_db,
        tx_power_dbm,
        noise_power_dbm,
        snr_threshold_db,
        max_served_per_step,
        bandwidth,
        file_size_bits,
        rate_guard,
        flight_time,
        max_speed,
        kappa_cov,
        kappa_dis,
        max_steps,
        reward_shaping,
        num_uavs,
        altitude_control,
        altitude_max,
        climb_rate
    );
    c.num_nodes = s.num_nodes;
    c.min_separation = s.min_separation;
    c.altitude_min = s.altitude_min;
    c.boundary_penalty = s.boundary_penalty;
    if let Some(p) = &s.propulsion {
        let q = &mut c.propulsion;
        macro_rules! setp {
            ($($f:ident),*) => { $( if let Some(v) = p.$f { q.$f = v; } )* };
        }
        setp!(
            blade_power,
            induced_power,
            tip_speed,
            mean_induced_velocity,
            fuselage_drag_ratio,
            rotor_solidity,
            air_density,
            rotor_disc_area,
            weight
        );
    }
    if let Some(m) = &s.explicit_map {
        c.map = Some(map_from_proto(&m.buildings, &m.nodes));
    }
    c
}

/// An explicit map from the wire's buildings and nodes (a request's `explicit_map`, or the map a
/// Describe reply lists).
pub fn map_from_proto(buildings: &[pb::Building], nodes: &[pb::Point]) -> ExplicitMap {
    ExplicitMap {
        buildings: buildings
            .iter()
            .map(|b| Building {
                x0: b.x0,
                y0: b.y0,
                x1: b.x1,
                y1: b.y1,
                height: b.height,
            })
            .collect(),
        nodes: nodes.iter().map(|p| Point { x: p.x, y: p.y }).collect(),
    }
}

/// A request scenario for `c`: every field set. With `with_map`, the explicit map too.
pub fn scenario_to_proto(c: &ScenarioConfig, with_map: bool) -> pb::Scenario {
    let Propulsion {
        blade_power,
        induced_power,
        tip_speed,
        mean_induced_velocity,
        fuselage_drag_ratio,
        rotor_solidity,
        air_density,
        rotor_disc_area,
        weight,
    } = c.propulsion;
    pb::Scenario {
        area_side: Some(c.area_side),
        built_up_ratio: Some(c.built_up_ratio),
        buildings_per_km2: Some(c.buildings_per_km2),
        height_scale: Some(c.height_scale),
        height_min: Some(c.height_min),
        height_max: Some(c.height_max),
        altitude: Some(c.altitude),
        num_nodes: Some(c.k()),
        scenario_seed: Some(c.scenario_seed),
        explicit_map: c
            .map
            .as_ref()
            .filter(|_| with_map)
            .map(|m| pb::ExplicitMap {
                buildings: m.buildings.iter().map(building_to_proto).collect(),
                nodes: m
                    .nodes
                    .iter()
                    .map(|p| pb::Point { x: p.x, y: p.y })
                    .collect(),
            }),
        carrier_frequency: Some(c.carrier_frequency),
        eta_los: Some(c.eta_los),
        eta_nlos: Some(c.eta_nlos),
        rician_k_db: Some(c.rician_k_db),
        tx_power_dbm: Some(c.tx_power_dbm),
        noise_power_dbm: Some(c.noise_power_dbm),
        snr_threshold_db: Some(c.snr_threshold_db),
        max_served_per_step: Some(c.max_served_per_step),
        bandwidth: Some(c.bandwidth),
        file_size_bits: Some(c.file_size_bits),
        rate_guard: Some(c.rate_guard),
        flight_time: Some(c.flight_time),
        propulsion: Some(pb::Propulsion {
            blade_power: Some(blade_power),
            induced_power: Some(induced_power),
            tip_speed: Some(tip_speed),
            mean_induced_velocity: Some(mean_induced_velocity),
            fuselage_drag_ratio: Some(fuselage_drag_ratio),
            rotor_solidity: Some(rotor_solidity),
            air_density: Some(air_density),
            rotor_disc_area: Some(rotor_disc_area),
            weight: Some(weight),
        }),
        max_speed: Some(c.max_speed),
        kappa_cov: Some(c.kappa_cov),
        kappa_dis: Some(c.kappa_dis),
        boundary_penalty: Some(c.boundary_penalty()),
        max_steps: Some(c.max_steps),
        reward_shaping: Some(c.reward_shaping),
        num_uavs: Some(c.num_uavs),
        min_separation: c.min_separation,
        altitude_control: Some(c.altitude_control),
        altitude_min: Some(c.altitude_min()),
        altitude_max: Some(c.altitude_max),
        climb_rate: Some(c.climb_rate),
    }
}

fn building_to_proto(b: &Building) -> pb::Building {
    pb::Building {
        x0: b.x0,
        y0: b.y0,
        x1: b.x1,
        y1: b.y1,
        height: b.height,
    }
}

/// The autoreset mode of the wire.
pub fn autoreset_from_proto(mode: pb::AutoresetMode) -> Autoreset {
    match mode {
        pb::AutoresetMode::AutoresetSameStep => Autoreset::SameStep,
        pb::AutoresetMode::AutoresetDisabled => Autoreset::Disabled,
    }
}

/// The statement of the autoreset rule sent in every spec.
pub fn autoreset_rule(mode: Autoreset) -> &'static str {
    match mode {
        Autoreset::SameStep => {
            "same-step: a lane whose episode ends (terminated or truncated) is reset within the same Step; \
             that step's reward/terminated/truncated belong to the ending step, obs holds the first \
             observation of the next episode, and StepResponse.finished carries the final observation and \
             metrics. The next episode's seed is next_episode_seed(seed) = splitmix64 finaliser of \
             (seed + 0x9E3779B97F4A7C15)."
        }
        Autoreset::Disabled => {
            "disabled: a lane whose episode ends stays finished (obs holds its final observation, \
             StepResponse.finished its metrics); stepping the group again is FAILED_PRECONDITION until \
             that lane is reset."
        }
    }
}

/// The spec of a group.
pub fn spec(env: &VecEnv) -> pb::EnvSpec {
    let w: &World = env.world();
    let mode = env.autoreset();
    let actions = w.action_layout();
    pb::EnvSpec {
        protocol_version: crate::PROTOCOL_VERSION,
        num_nodes: w.num_nodes() as u32,
        max_steps: w.cfg.max_steps,
        num_lanes: env.num_lanes() as u32,
        obs_dim: w.obs_dim() as u32,
        observation: w
            .observation_layout()
            .into_iter()
            .map(|(name, low, high)| pb::ObservationField { name, low, high })
            .collect(),
        action_low: actions.iter().map(|a| a.1).collect(),
        action_high: actions.iter().map(|a| a.2).collect(),
        action_names: actions.into_iter().map(|a| a.0).collect(),
        num_uavs: w.num_uavs() as u32,
        altitude_control: w.cfg.altitude_control,
        action_dim: w.action_dim() as u32,
        autoreset: match mode {
            Autoreset::SameStep => pb::AutoresetMode::AutoresetSameStep,
            Autoreset::Disabled => pb::AutoresetMode::AutoresetDisabled,
        } as i32,
        autoreset_rule: autoreset_rule(mode).to_owned(),
    }
}

/// The Describe reply of a group; `estimated_bytes` is its share of the memory budget.
pub fn describe(env: &VecEnv, estimated_bytes: u64) -> pb::DescribeResponse {
    let w = env.world();
    pb::DescribeResponse {
        estimated_bytes,
        spec: Some(spec(env)),
        scenario: Some(scenario_to_proto(&w.cfg, false)),
        buildings: w.map.buildings.iter().map(building_to_proto).collect(),
        nodes: w
            .map
            .nodes
            .iter()
            .map(|p| pb::Point { x: p.x, y: p.y })
            .collect(),
        coverage_radius: w.coverage_radius(),
        lanes: env
            .lanes()
            .iter()
            .map(|l| {
                let (x, y) = l.position();
                pb::LaneState {
                    active: l.status() == uavdc_sim::LaneStatus::Running,
                    x,
                    y,
                    steps: l.steps(),
                    seed: l.seed(),
                    uavs: l
                        .uav_positions()
                        .map(|(x, y, altitude)| pb::UavPosition { x, y, altitude })
                        .collect(),
                }
            })
            .collect(),
    }
}

/// The wire form of one step's info.
pub fn info_to_proto(i: &uavdc_sim::StepInfo) -> pb::StepInfo {
    pb::StepInfo {
        x: i.x,
        y: i.y,
        pheromone: i.pheromone,
        snr_db: i.snr_db.clone(),
        los: i.los.clone(),
        served_now: i.served_now.clone(),
        hover_time: i.hover_time,
        step_time: i.step_time,
        step_energy: i.step_energy,
        boundary_violation: i.boundary_violation,
        elapsed_time: i.elapsed_time,
        energy: i.energy,
        steps: i.steps,
        served_total: i.served_total,
        uavs: i
            .uavs
            .iter()
            .map(|u| pb::UavInfo {
                x: u.x,
                y: u.y,
                altitude: u.altitude,
                hover_time: u.hover_time,
                step_energy: u.step_energy,
                energy: u.energy,
                served_now: u.served_now.clone(),
                boundary_violation: u.boundary_violation,
                pheromone: u.pheromone,
                credit: u.credit,
            })
            .collect(),
    }
}

/// The wire form of episode metrics.
pub fn metrics_to_proto(m: &uavdc_sim::EpisodeMetrics) -> pb::EpisodeMetrics {
    pb::EpisodeMetrics {
        completed: m.completed,
        steps: m.steps,
        completion_time: m.completion_time,
        flight_energy: m.flight_energy,
        path_length: m.path_length,
        boundary_violations: m.boundary_violations,
        los_service_ratio: m.los_service_ratio,
        episode_return: m.episode_return,
        served: m.served,
    }
}

/// The Step reply for a batch.
pub fn step_response(b: &uavdc_sim::StepBatch) -> pb::StepResponse {
    pb::StepResponse {
        obs: pack_f32(&b.obs),
        rewards: b.rewards.clone(),
        terminated: b.terminated.clone(),
        truncated: b.truncated.clone(),
        finished: b
            .finished
            .iter()
            .map(|f| pb::EpisodeEnd {
                lane: f.lane,
                final_obs: pack_f32(&f.final_obs),
                metrics: Some(metrics_to_proto(&f.metrics)),
                seed: f.seed,
                next_seed: f.next_seed,
                final_info: f.final_info.as_ref().map(info_to_proto),
            })
            .collect(),
        infos: b.infos.iter().map(info_to_proto).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolved_scenario_round_trips() {
        let c = ScenarioConfig {
            num_nodes: Some(12),
            altitude: 80.0,
            ..Default::default()
        };
        let back = scenario_from_proto(Some(&scenario_to_proto(&c, true)));
        // Resolution fills in P_ob = 1/K and h_min (the tallest building + 10 m); everything
        // else is equal.
        assert_eq!(
            back,
            ScenarioConfig {
                boundary_penalty: Some(1.0 / 12.0),
                altitude_min: Some(60.0),
                ..c.clone()
            }
        );
        // The fleet and 3D settings travel too.
        let fleet = ScenarioConfig {
            num_uavs: 3,
            min_separation: Some(25.0),
            altitude_control: true,
            altitude_min: Some(70.0),
            altitude_max: 180.0,
            climb_rate: 4.0,
            propulsion: Propulsion {
                weight: 30.0,
                ..Default::default()
            },
            ..c
        };
        let back = scenario_from_proto(Some(&scenario_to_proto(&fleet, true)));
        assert_eq!(
            back,
            ScenarioConfig {
                boundary_penalty: Some(1.0 / 12.0),
                ..fleet
            }
        );
        assert_eq!(scenario_from_proto(None), ScenarioConfig::default());
    }
}
