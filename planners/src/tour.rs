//! Tours over points: their length, nearest-neighbour and 2-opt, ant-colony optimisation, the
//! split of one tour between a fleet, and greedy goals for a fleet.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::BaselineConfig;
use crate::geometry::{P2, dist};

/// Length of the open tour `start → order[0] → order[1] → …`.
pub fn tour_length(start: P2, pts: &[P2], order: &[usize]) -> f64 {
    let mut len = 0.0;
    let mut at = start;
    for &i in order {
        len += dist(at, pts[i]);
        at = pts[i];
    }
    len
}

/// The nearest-neighbour open tour from `start`.
pub fn nearest_neighbour_tour(start: P2, pts: &[P2]) -> Vec<usize> {
    let mut left: Vec<usize> = (0..pts.len()).collect();
    let mut at = start;
    let mut order = Vec::with_capacity(pts.len());
    while !left.is_empty() {
        let (j, _) = left
            .iter()
            .enumerate()
            .min_by(|a, b| dist(at, pts[*a.1]).total_cmp(&dist(at, pts[*b.1])))
            .unwrap_or((0, &0));
        let i = left.swap_remove(j);
        at = pts[i];
        order.push(i);
    }
    order
}

/// 2-opt on an open tour with a fixed start: reverses sub-sequences while that shortens it.
pub fn two_opt(start: P2, pts: &[P2], order: &mut [usize]) {
    let n = order.len();
    let at = |order: &[usize], i: usize| if i == 0 { start } else { pts[order[i - 1]] };
    let mut improved = true;
    while improved {
        improved = false;
        for i in 0..n {
            for j in i + 1..n {
                // Reverse order[i..=j]: edges (i-1, i) and (j, j+1) become (i-1, j) and (i, j+1).
                let a = at(order, i);
                let (b, c) = (pts[order[i]], pts[order[j]]);
                let before = dist(a, b)
                    + if j + 1 < n {
                        dist(c, pts[order[j + 1]])
                    } else {
                        0.0
                    };
                let after = dist(a, c)
                    + if j + 1 < n {
                        dist(b, pts[order[j + 1]])
                    } else {
                        0.0
                    };
                if after + 1e-9 < before {
                    order[i..=j].reverse();
                    improved = true;
                }
            }
        }
    }
}

/// Ant-colony optimisation of the open tour over `pts` from `start` (Ant System with an elitist
/// best-so-far deposit and 2-opt on each iteration's best ant). Never longer than the
/// nearest-neighbour tour, which seeds the best-so-far.
pub fn aco_tour(start: P2, pts: &[P2], cfg: &BaselineConfig, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let n = pts.len();
    if n <= 1 {
        return (0..n).collect();
    }
    // Index n is the start; pheromone on every directed edge (i → j), i ∈ 0..=n, j ∈ 0..n.
    let p = |i: usize| if i == n { start } else { pts[i] };
    let mut best = nearest_neighbour_tour(start, pts);
    two_opt(start, pts, &mut best);
    let mut best_len = tour_length(start, pts, &best);
    let tau0 = 1.0 / (n as f64 * best_len.max(1e-9));
    let mut tau = vec![vec![tau0; n]; n + 1];
    let eta: Vec<Vec<f64>> = (0..=n)
        .map(|i| (0..n).map(|j| 1.0 / dist(p(i), pts[j]).max(1e-6)).collect())
        .collect();
    let mut weights = vec![0.0; n];
    for _ in 0..cfg.aco_iterations {
        let mut iter_best: Option<(f64, Vec<usize>)> = None;
        for _ in 0..cfg.aco_ants {
            let mut visited = vec![false; n];
            let mut order = Vec::with_capacity(n);
            let mut at = n;
            for _ in 0..n {
                let mut total = 0.0;
                for j in 0..n {
                    weights[j] = if visited[j] {
                        0.0
                    } else {
                        tau[at][j].powf(cfg.aco_alpha) * eta[at][j].powf(cfg.aco_beta)
                    };
                    total += weights[j];
                }
                let mut pick = rng.random::<f64>() * total;
                let mut next = (0..n).find(|&j| !visited[j]).unwrap_or(0);
                for (j, &w) in weights.iter().enumerate() {
                    if w > 0.0 {
                        next = j;
                        if pick < w {
                            break;
                        }
                        pick -= w;
                    }
                }
                visited[next] = true;
                order.push(next);
                at = next;
            }
            let len = tour_length(start, pts, &order);
            if iter_best.as_ref().is_none_or(|b| len < b.0) {
                iter_best = Some((len, order));
            }
        }
        if let Some((_, mut order)) = iter_best {
            two_opt(start, pts, &mut order);
            let len = tour_length(start, pts, &order);
            if len < best_len {
                best_len = len;
                best = order;
            }
        }
        for row in &mut tau {
            for t in row.iter_mut() {
                *t *= 1.0 - cfg.aco_evaporation;
            }
        }
        let mut at = n;
        for &j in &best {
            tau[at][j] += 1.0 / best_len.max(1e-9);
            at = j;
        }
    }
    best
}

/// The most UAVs whose every order [`split_tour`] and the band assignment of [`crate::Scan`] try; larger
/// fleets take one order chosen greedily.
pub(crate) const MAX_PERMUTED: usize = 6;

/// Every permutation of `0..m`, in lexicographic order.
pub(crate) fn permutations(m: usize) -> Vec<Vec<usize>> {
    let mut p: Vec<usize> = (0..m).collect();
    let mut out = vec![p.clone()];
    while let Some(i) = (1..m).rev().find(|&i| p[i - 1] < p[i]) {
        let j = (i..m).rev().find(|&j| p[j] > p[i - 1]).unwrap_or(i);
        p.swap(i - 1, j);
        p[i..].reverse();
        out.push(p.clone());
    }
    out
}

/// Splits the open tour `order` over `pts` into one contiguous part per UAV (an mTSP heuristic:
/// route first, split second). A UAV flies from its start in `starts` to the nearer end of its
/// part and along it; the split and the UAVs' order along the tour are those whose longest such
/// flight is shortest (dynamic programming over the cuts, for every order of up to
/// [`MAX_PERMUTED`] UAVs; a larger fleet in the order of the tour position of each UAV's nearest
/// node). Returns each UAV's part, in flying order from the end it reaches first; a part may be
/// empty. With one UAV the part is `order`.
pub fn split_tour(starts: &[P2], pts: &[P2], order: &[usize]) -> Vec<Vec<usize>> {
    let (m, n) = (starts.len(), order.len());
    if m <= 1 {
        return vec![order.to_vec(); m];
    }
    // prefix[i]: the tour's length from order[0] to order[i].
    let mut prefix = vec![0.0; n];
    for i in 1..n {
        prefix[i] = prefix[i - 1] + dist(pts[order[i - 1]], pts[order[i]]);
    }
    // UAV u over order[i..j].
    let flight = |u: usize, i: usize, j: usize| {
        if i == j {
            0.0
        } else {
            prefix[j - 1] - prefix[i]
                + dist(starts[u], pts[order[i]]).min(dist(starts[u], pts[order[j - 1]]))
        }
    };
    let orders = if m <= MAX_PERMUTED {
        permutations(m)
    } else {
        let nearest = |u: usize| {
            (0..n)
                .min_by(|&a, &b| {
                    dist(starts[u], pts[order[a]]).total_cmp(&dist(starts[u], pts[order[b]]))
                })
                .unwrap_or(0)
        };
        let mut by_tour: Vec<usize> = (0..m).collect();
        by_tour.sort_by_key(|&u| nearest(u));
        vec![by_tour]
    };
    let mut best: Option<(f64, Vec<usize>, Vec<usize>)> = None;
    for uavs in orders {
        // f[t][j]: the shortest longest flight of the first t UAVs over order[..j]; cut[t][j]
        // where the t-th one's part starts.
        let mut f = vec![vec![f64::INFINITY; n + 1]; m + 1];
        let mut cut = vec![vec![0; n + 1]; m + 1];
        f[0][0] = 0.0;
        for t in 0..m {
            for j in 0..=n {
                for i in 0..=j {
                    let c = f[t][i].max(flight(uavs[t], i, j));
                    if c < f[t + 1][j] {
                        f[t + 1][j] = c;
                        cut[t + 1][j] = i;
                    }
                }
            }
        }
        if best.as_ref().is_none_or(|b| f[m][n] < b.0) {
            let mut cuts = vec![n; m + 1];
            for t in (1..=m).rev() {
                cuts[t - 1] = cut[t][cuts[t]];
            }
            best = Some((f[m][n], uavs, cuts));
        }
    }
    let mut parts = vec![Vec::new(); m];
    if let Some((_, uavs, cuts)) = best {
        for (t, &u) in uavs.iter().enumerate() {
            let mut part = order[cuts[t]..cuts[t + 1]].to_vec();
            if let (Some(&a), Some(&b)) = (part.first(), part.last())
                && dist(starts[u], pts[b]) < dist(starts[u], pts[a])
            {
                part.reverse();
            }
            parts[u] = part;
        }
    }
    parts
}

/// Every UAV's goal for greedy flight: the pair of UAV and unserved node closest together is taken
/// first (ties: lower node, then lower UAV), then the closest of the rest, until every UAV has a
/// node or none is left (a UAV without one gets `None`). With one UAV: its nearest unserved node.
pub fn distinct_goals(pos: &[P2], nodes: &[P2], served: &[bool]) -> Vec<Option<usize>> {
    let mut goals = vec![None; pos.len()];
    let mut taken = served.to_vec();
    for _ in 0..pos.len() {
        let mut best: Option<(f64, usize, usize)> = None;
        for (k, q) in nodes.iter().enumerate().filter(|(k, _)| !taken[*k]) {
            for (u, p) in pos.iter().enumerate().filter(|(u, _)| goals[*u].is_none()) {
                let d = dist(*p, *q);
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, u, k));
                }
            }
        }
        let Some((_, u, k)) = best else { break };
        goals[u] = Some(k);
        taken[k] = true;
    }
    goals
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn aco_is_never_longer_than_nearest_neighbour() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let cfg = BaselineConfig {
            aco_iterations: 30,
            ..BaselineConfig::default()
        };
        for _ in 0..20 {
            let pts: Vec<P2> = (0..15)
                .map(|_| [rng.random::<f64>() * 1000.0, rng.random::<f64>() * 1000.0])
                .collect();
            let start = [rng.random::<f64>() * 1000.0, rng.random::<f64>() * 1000.0];
            let nn = tour_length(start, &pts, &nearest_neighbour_tour(start, &pts));
            let tour = aco_tour(start, &pts, &cfg, &mut rng);
            let mut sorted = tour.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..15).collect::<Vec<_>>(), "a permutation");
            assert!(tour_length(start, &pts, &tour) <= nn + 1e-9);
        }
    }

    #[test]
    fn permutations_are_every_order_once() {
        assert_eq!(permutations(1), vec![vec![0]]);
        let p = permutations(3);
        assert_eq!(
            p,
            vec![
                vec![0, 1, 2],
                vec![0, 2, 1],
                vec![1, 0, 2],
                vec![1, 2, 0],
                vec![2, 0, 1],
                vec![2, 1, 0]
            ]
        );
        assert_eq!(permutations(5).len(), 120);
    }

    /// A UAV's flight over its part: to the part's first node, then along it.
    fn flight(start: P2, pts: &[P2], part: &[usize]) -> f64 {
        tour_length(start, pts, part)
    }

    #[test]
    fn split_tour_gives_every_node_to_one_uav_and_shortens_the_longest_flight() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for m in [1, 2, 3, 7] {
            for _ in 0..10 {
                let pts: Vec<P2> = (0..30)
                    .map(|_| [rng.random::<f64>() * 1000.0, rng.random::<f64>() * 1000.0])
                    .collect();
                let starts: Vec<P2> = (0..m)
                    .map(|_| [rng.random::<f64>() * 1000.0, rng.random::<f64>() * 1000.0])
                    .collect();
                let mut order = nearest_neighbour_tour(starts[0], &pts);
                two_opt(starts[0], &pts, &mut order);
                let parts = split_tour(&starts, &pts, &order);
                assert_eq!(parts.len(), m);
                if m == 1 {
                    assert_eq!(parts[0], order);
                    continue;
                }
                let mut all: Vec<usize> = parts.iter().flatten().copied().collect();
                all.sort_unstable();
                assert_eq!(all, (0..30).collect::<Vec<_>>(), "a partition");
                let longest = (0..m)
                    .map(|u| flight(starts[u], &pts, &parts[u]))
                    .fold(0.0, f64::max);
                // Any one UAV flying the whole tour (from its nearer end) is a split too.
                let alone = (0..m)
                    .map(|u| {
                        let mut back = order.clone();
                        back.reverse();
                        flight(starts[u], &pts, &order).min(flight(starts[u], &pts, &back))
                    })
                    .fold(f64::INFINITY, f64::min);
                assert!(longest < alone, "{longest} vs {alone}");
            }
        }
    }

    #[test]
    fn split_tour_sends_each_uav_to_the_cluster_beside_it() {
        // Two clusters of three nodes in opposite corners; UAV 0 starts by the upper-right one.
        let pts = vec![
            [10.0, 10.0],
            [20.0, 10.0],
            [10.0, 20.0],
            [990.0, 990.0],
            [980.0, 990.0],
            [990.0, 980.0],
        ];
        let starts = [[1000.0, 1000.0], [0.0, 0.0]];
        let order = nearest_neighbour_tour(starts[0], &pts);
        let mut parts = split_tour(&starts, &pts, &order);
        for p in &mut parts {
            p.sort_unstable();
        }
        assert_eq!(parts, vec![vec![3, 4, 5], vec![0, 1, 2]]);
    }

    #[test]
    fn distinct_goals_send_the_uavs_to_different_nodes() {
        let nodes = [[0.0, 0.0], [100.0, 0.0], [500.0, 0.0]];
        // Both UAVs are nearest to node 0; UAV 1 is nearer, so UAV 0 takes node 1.
        let pos = [[40.0, 0.0], [10.0, 0.0]];
        assert_eq!(
            distinct_goals(&pos, &nodes, &[false; 3]),
            vec![Some(1), Some(0)]
        );
        assert_eq!(
            distinct_goals(&pos, &nodes, &[true, false, true]),
            vec![Some(1), None],
            "one node left: the UAV nearer to it goes, the other hovers"
        );
        assert_eq!(
            distinct_goals(&pos[..1], &nodes, &[true, false, false]),
            vec![Some(1)]
        );
    }
}
