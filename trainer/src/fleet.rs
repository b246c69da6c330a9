//! The shared fleet learner's transitions (`[td3] fleet = "shared"`, beyond the paper; MODEL §8):
//! one lane step stored as one transition per UAV, from the UAV's own view.

use uavdc_learner::nets::{Shape, own_action, own_views};
use uavdc_learner::replay::Replay;

use crate::nstep::{NStep, Step, store};

/// One lane's step, as the lane saw it.
#[derive(Clone, Copy, Debug)]
pub struct LaneStep<'a> {
    /// The lane's observation acted from.
    pub obs: &'a [f32],
    /// The lane's observation after the step (the final one, if its episode ended).
    pub next: &'a [f32],
    /// The joint action flown, in the actor's space.
    pub act: &'a [f32],
    /// A teacher's label of the state (its joint action, in the actor's space).
    pub label: Option<&'a [f32]>,
    /// Each UAV's credit for the step.
    pub credits: &'a [f64],
    /// The step served the last node.
    pub terminated: bool,
    /// The step hit the step cap.
    pub truncated: bool,
}

/// Stores lane `lane`'s step `s` as one transition per UAV: UAV m's own view of the observation
/// before and after ([`own_views`]), the joint action (and the label) as m sees it
/// ([`own_action`]), m's credit as its reward; the lane's terminated and truncated flags for all.
/// With n-step returns UAV m of lane `lane` has the window `lane·M + m`.
pub fn push_per_uav(
    shape: Shape,
    lane: usize,
    s: &LaneStep<'_>,
    nstep: Option<&mut NStep>,
    into: &mut Replay,
) -> anyhow::Result<()> {
    let (m, dim) = (shape.uavs, shape.obs_dim());
    anyhow::ensure!(
        s.credits.len() == m,
        "lane {lane}'s step gave {} UAV credits for a fleet of {m}",
        s.credits.len()
    );
    let (views, next_views) = (own_views(shape, s.obs, 1), own_views(shape, s.next, 1));
    let mut nstep = nstep;
    for (u, &credit) in s.credits.iter().enumerate() {
        let a = own_action(shape, s.act, u);
        let label = s.label.map(|l| own_action(shape, l, u));
        let step = Step {
            obs: &views[u * dim..(u + 1) * dim],
            act: &a,
            rew: credit as f32,
            label: label.as_deref(),
            next: &next_views[u * dim..(u + 1) * dim],
            terminated: s.terminated,
            truncated: s.truncated,
        };
        store(nstep.as_deref_mut(), lane * m + u, &step, into);
    }
    Ok(())
}
