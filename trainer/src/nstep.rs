//! n-step returns (`[td3] n_step`, beyond the paper): each lane's last n steps wait in a window;
//! once it is full, its oldest step becomes a transition whose reward is the window's rewards
//! discounted, `R = Σₘ γᵐ rₘ`, whose next state is the state n steps on and whose bootstrap
//! discount is γⁿ; at an episode's end every step still waiting becomes one with the k steps
//! left (γᵏ), carrying how the episode ended.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};
use uavdc_learner::replay::Replay;

/// One step waiting in a lane's window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pending {
    /// The state acted from.
    pub obs: Vec<f32>,
    /// The action, in the actor's space.
    pub act: Vec<f32>,
    /// The step's reward.
    pub rew: f32,
    /// The teacher's label of the state, if it has one.
    pub label: Option<Vec<f32>>,
}

/// One step as it happened, borrowed: what [`store`] keeps.
#[derive(Clone, Copy, Debug)]
pub struct Step<'a> {
    /// The state acted from.
    pub obs: &'a [f32],
    /// The action, in the actor's space.
    pub act: &'a [f32],
    /// The step's reward.
    pub rew: f32,
    /// The teacher's label of the state, if it has one.
    pub label: Option<&'a [f32]>,
    /// The state reached (the episode's last observation when it ended).
    pub next: &'a [f32],
    /// The step served the last node.
    pub terminated: bool,
    /// The step hit the step cap.
    pub truncated: bool,
}

/// Stores `s` in `into`: through window `window` of `nstep` with n-step returns, else as a
/// one-step transition.
pub fn store(nstep: Option<&mut NStep>, window: usize, s: &Step<'_>, into: &mut Replay) {
    match nstep {
        Some(ns) => ns.push(
            window,
            Pending {
                obs: s.obs.to_vec(),
                act: s.act.to_vec(),
                rew: s.rew,
                label: s.label.map(<[f32]>::to_vec),
            },
            s.next,
            s.terminated,
            s.truncated,
            into,
        ),
        None => into.push_labelled(
            s.obs,
            s.act,
            s.rew,
            s.next,
            s.terminated,
            s.truncated,
            s.label,
        ),
    }
}

/// The windows of every lane.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NStep {
    /// n.
    pub n: usize,
    /// γ.
    pub gamma: f64,
    /// Per lane, its waiting steps, oldest first.
    pub windows: Vec<VecDeque<Pending>>,
}

impl NStep {
    /// Empty windows for `lanes` lanes.
    pub fn new(n: u32, gamma: f64, lanes: usize) -> Self {
        Self {
            n: n as usize,
            gamma,
            windows: vec![VecDeque::new(); lanes],
        }
    }

    /// Lane `lane` took `step`, reaching `next` (the episode's last observation when it ended,
    /// `terminated` or `truncated`): the transitions that are complete now go into `replay`.
    pub fn push(
        &mut self,
        lane: usize,
        step: Pending,
        next: &[f32],
        terminated: bool,
        truncated: bool,
        replay: &mut Replay,
    ) {
        let (n, gamma) = (self.n, self.gamma);
        let w = &mut self.windows[lane];
        w.push_back(step);
        let store = |w: &VecDeque<Pending>, replay: &mut Replay, term: bool, trunc: bool| {
            let k = w.len();
            let ret: f64 = w
                .iter()
                .enumerate()
                .map(|(m, p)| gamma.powi(m as i32) * f64::from(p.rew))
                .sum();
            let first = &w[0];
            replay.push_discounted(
                &first.obs,
                &first.act,
                ret as f32,
                next,
                term,
                trunc,
                first.label.as_deref(),
                Some(gamma.powi(k as i32) as f32),
            );
        };
        if terminated || truncated {
            while !w.is_empty() {
                store(w, replay, terminated, truncated);
                w.pop_front();
            }
        } else if w.len() == n {
            store(w, replay, false, false);
            w.pop_front();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(v: f32) -> Pending {
        Pending {
            obs: vec![v],
            act: vec![v, v],
            rew: v,
            label: None,
        }
    }

    /// A window of 3: nothing until it is full, then the oldest step with three rewards
    /// discounted and γ³; at the end every waiting step with what is left of the episode.
    #[test]
    fn windows_fill_then_flush_at_the_end_of_an_episode() {
        let mut r = Replay::new(16, 1).with_discounts();
        let mut ns = NStep::new(3, 0.5, 2);
        ns.push(0, step(1.0), &[2.0], false, false, &mut r);
        ns.push(0, step(2.0), &[3.0], false, false, &mut r);
        assert_eq!(r.len, 0);
        ns.push(0, step(3.0), &[4.0], false, false, &mut r);
        assert_eq!(r.len, 1);
        assert_eq!(r.rew[0], 1.0 + 0.5 * 2.0 + 0.25 * 3.0);
        assert_eq!((r.obs[0], r.next_obs[0]), (1.0, 4.0));
        assert_eq!(r.discount.as_ref().unwrap()[0], 0.125);
        // Lane 1 is its own window.
        ns.push(1, step(9.0), &[9.5], false, false, &mut r);
        assert_eq!(r.len, 1);
        // Lane 0 terminates: its two waiting steps flush, γ² and γ¹, terminated.
        ns.push(0, step(4.0), &[5.0], true, false, &mut r);
        assert_eq!(r.len, 4);
        assert_eq!(r.rew[1..4], [2.0 + 1.5 + 1.0, 3.0 + 2.0, 4.0]);
        assert_eq!(r.discount.as_ref().unwrap()[1..4], [0.125, 0.25, 0.5]);
        assert_eq!(r.terminated[1..4], [1.0, 1.0, 1.0]);
        assert!(r.next_obs[1..4].iter().all(|&v| v == 5.0));
        assert!(ns.windows[0].is_empty() && ns.windows[1].len() == 1);
    }
}
