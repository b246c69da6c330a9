//! The baselines of MODEL §6 (and their fleet versions, §8) as evaluation policies: the planners
//! of `uavdc-planners`, each built from its group's Describe reply once the evaluation has
//! connected ([`Policy::bind`]), so that it plans on the map and the observation layout the
//! server describes.

use uavdc_planners::{Planner, Scene};
use uavdc_proto::v1 as pb;

use crate::eval::Policy;

pub use uavdc_planners::{BaselineConfig, NAMES, ORACLE_ALT, PLANNERS};

/// A planner as an evaluation policy; it plans once bound to its group.
#[derive(Debug)]
pub struct Baseline {
    name: &'static str,
    cfg: BaselineConfig,
    planner: Option<Box<dyn Planner>>,
}

impl Policy for Baseline {
    fn name(&self) -> String {
        self.name.into()
    }

    fn bind(&mut self, described: &pb::DescribeResponse) -> anyhow::Result<()> {
        let scene = Scene::from_describe(described)?;
        self.planner = Some(uavdc_planners::by_name(self.name, &scene, &self.cfg)?);
        Ok(())
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        self.planner_mut().start_episode(lane, obs);
    }

    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        self.planner_mut().actions(lanes, obs)
    }
}

impl Baseline {
    fn planner_mut(&mut self) -> &mut dyn Planner {
        match &mut self.planner {
            Some(p) => p.as_mut(),
            None => panic!(
                "the {} baseline acts only once bound to its group (Policy::bind, which evaluate calls)",
                self.name
            ),
        }
    }
}

/// A baseline by name (one of [`PLANNERS`]); an unknown name is an error naming them.
pub fn by_name(name: &str, b: &BaselineConfig) -> anyhow::Result<Box<dyn Policy>> {
    Ok(Box::new(Baseline {
        name: uavdc_planners::check_name(name)?,
        cfg: b.clone(),
        planner: None,
    }))
}
