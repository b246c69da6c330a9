//! The named mission sets (MODEL §6, "Mission sets"): three disjoint ranges of episode seeds, the same for every
//! scenario (a scenario and a seed make one mission: the UAV's start and the fading).
//!
//! - `paper`: the paper's protocol, 25 missions from seed 1 000 000, kept so that the older
//!   tables stay comparable;
//! - `validation`: 50 missions from 2 000 000, for choices made while training (model selection,
//!   stopping);
//! - `test`: 100 missions from 3 000 000, never used for any choice: the figures we report.
//!
//! Training never flies a mission of a set: [`check_training_seeds`] walks every lane's chain of
//! episode seeds (the server's `next_episode_seed` after each episode) over the whole budget, and
//! [`crate::TrainConfig::validate`] refuses a config whose chain meets a set.
//!
//! The Python client carries the same three sets (`uavdc/missions.py`); a test here reads that file
//! and fails when the two disagree.

use serde::{Deserialize, Serialize};

/// One named set of missions: the episode seeds `first_seed .. first_seed + count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MissionSet {
    /// `paper`, `validation` or `test`.
    pub name: &'static str,
    /// The seed of its first mission.
    pub first_seed: u64,
    /// How many missions it holds.
    pub count: u32,
    /// What it is for.
    pub purpose: &'static str,
}

impl MissionSet {
    /// Whether `seed` is one of this set's missions.
    pub fn contains(&self, seed: u64) -> bool {
        (self.first_seed..self.first_seed + u64::from(self.count)).contains(&seed)
    }

    /// How a report records the missions it flew.
    pub fn missions(&self) -> Missions {
        Missions {
            set: self.name.to_owned(),
            first_seed: self.first_seed,
            count: self.count,
        }
    }
}

/// The paper's 25 missions.
pub const PAPER: MissionSet = MissionSet {
    name: "paper",
    first_seed: 1_000_000,
    count: 25,
    purpose: "the paper's protocol (comparable with the older tables)",
};

/// The missions for choices made while training.
pub const VALIDATION: MissionSet = MissionSet {
    name: "validation",
    first_seed: 2_000_000,
    count: 50,
    purpose: "choices made while training (model selection, stopping)",
};

/// The missions no choice is ever made on.
pub const TEST: MissionSet = MissionSet {
    name: "test",
    first_seed: 3_000_000,
    count: 100,
    purpose: "the reported figures; never used for any choice",
};

/// Every named set.
pub const SETS: [MissionSet; 3] = [PAPER, VALIDATION, TEST];

/// A set by name, as `trainer eval --set` takes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SetName {
    /// The paper's 25 missions.
    Paper,
    /// 50 missions for choices made while training.
    Validation,
    /// 100 missions never used for any choice.
    Test,
}

impl SetName {
    /// The set.
    pub fn set(self) -> MissionSet {
        match self {
            Self::Paper => PAPER,
            Self::Validation => VALIDATION,
            Self::Test => TEST,
        }
    }
}

/// The missions an evaluation flew: a named set, or `custom` (`--episodes/--seed` of anything
/// else).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Missions {
    /// `paper`, `validation`, `test` or `custom`.
    pub set: String,
    /// The first mission's episode seed.
    pub first_seed: u64,
    /// How many missions (seeds `first_seed ..`).
    pub count: u32,
}

impl Missions {
    /// The missions `first_seed .. first_seed + count`, named for the set they are when they are
    /// exactly one, else `custom`.
    pub fn of(first_seed: u64, count: u32) -> Self {
        let set = SETS
            .iter()
            .find(|s| s.first_seed == first_seed && s.count == count)
            .map_or("custom", |s| s.name);
        Self {
            set: set.to_owned(),
            first_seed,
            count,
        }
    }
}

/// The set that holds `seed`, if any.
pub fn containing(seed: u64) -> Option<&'static MissionSet> {
    SETS.iter().find(|s| s.contains(seed))
}

/// Checks that no training episode of a run with `lanes` lanes starting at `episode_seed`, over
/// `episodes` episodes, flies a mission of a named set: lane i's first episode is seeded
/// `episode_seed + i` and each next one `next_episode_seed` of the last (the server's autoreset),
/// and a lane flies at most `episodes` of them. The chains are walked back from each set's seeds
/// (the successor is a bijection), so the cost is the sets' size times `episodes`, whatever the
/// lanes. The error names the lane, the episode and the set.
pub fn check_training_seeds(episode_seed: u64, lanes: u32, episodes: u64) -> Result<(), String> {
    let starts = episode_seed..episode_seed.saturating_add(u64::from(lanes.max(1)));
    let mut first: Option<(u64, u64, u64, &MissionSet)> = None;
    for set in &SETS {
        for mission in set.first_seed..set.first_seed + u64::from(set.count) {
            let mut seed = mission;
            for episode in 0..episodes {
                if starts.contains(&seed) {
                    let hit = (episode, seed - episode_seed, mission, set);
                    if first.is_none_or(|f| (hit.0, hit.1) < (f.0, f.1)) {
                        first = Some(hit);
                    }
                    break;
                }
                seed = previous_episode_seed(seed);
            }
        }
    }
    match first {
        None => Ok(()),
        Some((episode, lane, seed, s)) => Err(format!(
            "training episode {episode} of lane {lane} would fly seed {seed}, a mission of the {} set (seeds {}..{}); choose another episode_seed",
            s.name,
            s.first_seed,
            s.first_seed + u64::from(s.count)
        )),
    }
}

/// The seed whose [`uavdc_sim::vec_env::next_episode_seed`] is `next` (SplitMix64's finaliser,
/// `seed + 0x9E3779B97F4A7C15` mixed by two xor-shift-multiplies, is a bijection; this undoes it).
pub fn previous_episode_seed(next: u64) -> u64 {
    let unshift = |z: u64, k: u32| {
        let mut x = z;
        for _ in 0..(64 / k) {
            x = z ^ (x >> k);
        }
        x
    };
    const M2: u64 = inverse(0x94D0_49BB_1331_11EB);
    const M1: u64 = inverse(0xBF58_476D_1CE4_E5B9);
    let mut z = unshift(next, 31);
    z = unshift(z.wrapping_mul(M2), 27);
    z = unshift(z.wrapping_mul(M1), 30);
    z.wrapping_sub(0x9E37_79B9_7F4A_7C15)
}

/// The inverse of an odd multiplier mod 2^64, by Newton's iteration (each step doubles the
/// correct low bits: 3, 6, …, 192 ≥ 64).
const fn inverse(a: u64) -> u64 {
    let mut x = a;
    let mut i = 0;
    while i < 6 {
        x = x.wrapping_mul(2u64.wrapping_sub(a.wrapping_mul(x)));
        i += 1;
    }
    x
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_sets_are_disjoint_and_named_once() {
        for (i, a) in SETS.iter().enumerate() {
            for b in &SETS[i + 1..] {
                assert_ne!(a.name, b.name);
                let (a_end, b_end) = (
                    a.first_seed + u64::from(a.count),
                    b.first_seed + u64::from(b.count),
                );
                assert!(
                    a_end <= b.first_seed || b_end <= a.first_seed,
                    "{} and {} overlap",
                    a.name,
                    b.name
                );
            }
        }
        const { assert!(TEST.count >= 100) };
        for n in [SetName::Paper, SetName::Validation, SetName::Test] {
            assert_eq!(
                Missions::of(n.set().first_seed, n.set().count).set,
                n.set().name
            );
        }
        assert_eq!(Missions::of(1_000_000, 24).set, "custom");
    }

    #[test]
    fn training_seeds_that_meet_a_set_are_refused() {
        // The inverse undoes the successor.
        for seed in [0, 1, 12345, TEST.first_seed, u64::MAX] {
            assert_eq!(
                previous_episode_seed(uavdc_sim::vec_env::next_episode_seed(seed)),
                seed
            );
        }
        // The default run (lane seeds 1.., 8000 episodes) and a wide one never fly a set's mission.
        check_training_seeds(1, 1, 8000).unwrap();
        check_training_seeds(1, 16, 4000).unwrap();
        // A run started on a set's seed, or whose later lanes start in one, is refused.
        let e = check_training_seeds(TEST.first_seed + 3, 1, 1).unwrap_err();
        assert!(e.contains("lane 0") && e.contains("test set"), "{e}");
        let e = check_training_seeds(VALIDATION.first_seed - 2, 4, 10).unwrap_err();
        assert!(e.contains("lane 2") && e.contains("validation set"), "{e}");
        // A chain that reaches a set only at its second episode: the start is the seed whose
        // successor is a test mission (the successor function inverted).
        let start = previous_episode_seed(TEST.first_seed + 5);
        assert_eq!(
            uavdc_sim::vec_env::next_episode_seed(start),
            TEST.first_seed + 5
        );
        check_training_seeds(start, 1, 1).unwrap();
        let e = check_training_seeds(start, 1, 2).unwrap_err();
        assert!(e.contains("training episode 1 of lane 0"), "{e}");
    }

    /// `3000000` as Python writes it here: `3_000_000`.
    fn underscored(n: u64) -> String {
        let digits = n.to_string();
        let groups: Vec<&str> = digits
            .as_bytes()
            .rchunks(3)
            .rev()
            .map(|c| std::str::from_utf8(c).unwrap())
            .collect();
        groups.join("_")
    }

    /// The Python client's copy of the sets (`client-py/uavdc/missions.py`) is this one.
    #[test]
    fn the_python_client_has_the_same_sets() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../client-py/uavdc/missions.py"
        );
        let py = std::fs::read_to_string(path).unwrap();
        for s in SETS {
            let line = format!(
                "\"{}\": MissionSet(\"{}\", {}, {}),",
                s.name,
                s.name,
                underscored(s.first_seed),
                s.count
            );
            assert!(py.contains(&line), "{path} lacks {line}");
        }
        assert_eq!(py.matches("MissionSet(\"").count(), SETS.len(), "{path}");
    }
}
