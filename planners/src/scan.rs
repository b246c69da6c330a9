//! The lawn-mower scan, in one band per UAV.

use crate::geometry::{ARRIVED, EDGE, Geometry, P2, Waypoints, dist, per_lane};
use crate::tour::{MAX_PERMUTED, permutations};
use crate::{BaselineConfig, Planner, Scene};

/// The lawn-mower scan (MODEL §6); a fleet flies one band of the area per UAV.
#[derive(Debug)]
pub struct Scan {
    geo: Geometry,
    /// Per band (M of them, bottom to top): its track.
    bands: Vec<Vec<P2>>,
    /// Per UAV ([`Geometry::slot`]): the band it flies.
    band_of: Vec<usize>,
    paths: Waypoints,
}

impl Scan {
    /// The tracks for `cfg`: the area cut into `num_uavs` horizontal bands of equal height, each
    /// with an even number of strips at most `scan_spacing · r` apart, r the LoS coverage radius
    /// at the altitude (one band: the whole area).
    pub fn new(scene: &Scene, b: &BaselineConfig) -> Self {
        let (cfg, world) = (&scene.world.cfg, &scene.world);
        let geo = Geometry::new(scene);
        let spacing = b.scan_spacing * world.coverage_radius();
        let (side, m) = (cfg.area_side, geo.uavs);
        let bands = (0..m)
            .map(|i| {
                let edge = |i: usize| {
                    if i == m {
                        side
                    } else {
                        i as f64 * side / m as f64
                    }
                };
                scan_band(side, edge(i), edge(i + 1), spacing)
            })
            .collect();
        Self {
            geo,
            bands,
            band_of: Vec::new(),
            paths: Waypoints::default(),
        }
    }

    /// The track of the first band: the whole area's with one UAV.
    pub fn track(&self) -> &[P2] {
        &self.bands[0]
    }

    /// Every band's track, bottom to top.
    pub fn bands(&self) -> &[Vec<P2>] {
        &self.bands
    }

    /// Which band each UAV flies from `starts`: the assignment whose longest flight from a start
    /// to its band's first corner is shortest (every assignment for up to [`MAX_PERMUTED`] UAVs;
    /// a larger fleet takes the bands in the order of its UAVs' starts from the bottom).
    pub fn assign(&self, starts: &[P2]) -> Vec<usize> {
        let m = starts.len();
        let approach = |u: usize, band: usize| dist(starts[u], self.bands[band][0]);
        if m > MAX_PERMUTED {
            let mut by_y: Vec<usize> = (0..m).collect();
            by_y.sort_by(|&a, &b| starts[a][1].total_cmp(&starts[b][1]));
            let mut band_of = vec![0; m];
            for (band, u) in by_y.into_iter().enumerate() {
                band_of[u] = band;
            }
            return band_of;
        }
        let longest = |p: &[usize]| {
            p.iter()
                .enumerate()
                .map(|(u, &band)| approach(u, band))
                .fold(0.0, f64::max)
        };
        let mut best = (0..m).collect::<Vec<_>>();
        let mut best_len = longest(&best);
        for p in permutations(m) {
            let len = longest(&p);
            if len < best_len {
                (best, best_len) = (p, len);
            }
        }
        best
    }
}

/// Corners of a boustrophedon over `[0, side]²` with strips at most `spacing` apart (every point
/// within `spacing / 2` of the track), starting at the lower-left corner and ending at the
/// upper-left one.
pub fn scan_track(side: f64, spacing: f64) -> Vec<P2> {
    scan_band(side, 0.0, side, spacing)
}

/// The boustrophedon of [`scan_track`] over the band `[0, side] × [y0, y1]`.
pub fn scan_band(side: f64, y0: f64, y1: f64, spacing: f64) -> Vec<P2> {
    let mut n = ((y1 - y0) / spacing.max(1e-6)).ceil().max(1.0) as usize;
    if n % 2 == 1 {
        n += 1;
    }
    // Ends inset by EDGE: a move aimed exactly at the border can overshoot it by rounding, and a
    // move that leaves the area is cancelled.
    let (lo, hi) = (EDGE.min(side / 2.0), (side - EDGE).max(side / 2.0));
    let mut pts = Vec::with_capacity(2 * n);
    for i in 0..n {
        let y = y0 + (i as f64 + 0.5) * (y1 - y0) / n as f64;
        if i % 2 == 0 {
            pts.push([lo, y]);
            pts.push([hi, y]);
        } else {
            pts.push([hi, y]);
            pts.push([lo, y]);
        }
    }
    pts
}

impl Planner for Scan {
    fn name(&self) -> &'static str {
        "scan"
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        let (starts, _) = self.geo.read(obs);
        self.geo.cover(&mut self.band_of, lane, || 0);
        for (u, band) in self.assign(&starts).into_iter().enumerate() {
            let slot = self.geo.slot(lane, u);
            self.band_of[slot] = band;
            self.paths.set(slot, self.bands[band].clone());
        }
    }

    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        per_lane(lanes, obs, |lane, o| {
            let (pos, _) = self.geo.read(o);
            let mut moves = Vec::with_capacity(pos.len());
            for (u, &p) in pos.iter().enumerate() {
                let slot = self.geo.slot(lane, u);
                let target = match self.paths.next(slot, p, ARRIVED) {
                    Some(w) => w,
                    None => {
                        // Track done but nodes left (a fading miss): fly it again, backwards.
                        // A lane that started no episode flies UAV u's band u.
                        let band = self.band_of.get(slot).copied().unwrap_or(u);
                        let mut back = self.bands[band].clone();
                        back.reverse();
                        self.paths.set(slot, back);
                        self.paths.next(slot, p, ARRIVED).unwrap_or(p)
                    }
                };
                moves.push(self.geo.towards(p, target));
            }
            self.geo.action(&moves)
        })
    }
}

#[cfg(test)]
mod tests {
    use uavdc_sim::ScenarioConfig;

    use super::*;

    /// The point of a 10 m grid over the default 1 km square farthest from every track, and how
    /// far it is from the nearest.
    fn farthest(tracks: &[Vec<P2>]) -> (P2, f64) {
        let seg_dist = |p: P2, a: P2, b: P2| {
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy).max(1e-12))
                .clamp(0.0, 1.0);
            dist(p, [a[0] + t * dx, a[1] + t * dy])
        };
        let mut worst = ([0.0, 0.0], 0.0);
        for i in 0..=100 {
            for j in 0..=100 {
                let p = [i as f64 * 10.0, j as f64 * 10.0];
                let d = tracks
                    .iter()
                    .flat_map(|t| t.windows(2).map(|w| seg_dist(p, w[0], w[1])))
                    .fold(f64::INFINITY, f64::min);
                if d > worst.1 {
                    worst = (p, d);
                }
            }
        }
        worst
    }

    #[test]
    fn scan_track_covers_the_whole_area() {
        let cfg = ScenarioConfig::default();
        let scene = Scene::from_config(cfg.clone()).unwrap();
        let world = &scene.world;
        let r = world.coverage_radius();
        let track = scan_track(cfg.area_side, 2.0 * r);
        assert_eq!(track.first().unwrap()[0], EDGE, "starts on the left");
        assert_eq!(track.last().unwrap()[0], EDGE, "ends on the left");
        assert!(
            track.first().unwrap()[1] < track.last().unwrap()[1],
            "from bottom to top"
        );
        let (p, d) = farthest(&[track]);
        assert!(d <= r + 1e-9, "{p:?} is {d} m from the track");
    }

    #[test]
    fn a_fleet_scan_covers_the_whole_area_in_bands() {
        let cfg = ScenarioConfig {
            num_uavs: 3,
            ..ScenarioConfig::default()
        };
        let scene = Scene::from_config(cfg.clone()).unwrap();
        let world = &scene.world;
        let r = world.coverage_radius();
        let scan = Scan::new(&scene, &BaselineConfig::default());
        assert_eq!(scan.bands().len(), 3);
        for (i, band) in scan.bands().iter().enumerate() {
            let (y0, y1) = (i as f64 * 1000.0 / 3.0, (i + 1) as f64 * 1000.0 / 3.0);
            assert!(band.iter().all(|p| p[1] > y0 && p[1] < y1), "band {i}");
            assert_eq!(band.first().unwrap()[0], EDGE, "starts on the left");
            assert_eq!(band.last().unwrap()[0], EDGE, "ends on the left");
        }
        let (p, d) = farthest(scan.bands());
        assert!(d <= r / 2.0 + EDGE, "{p:?} is {d} m from every band");
        // The UAV at the top takes the top band, the one at the bottom the bottom band.
        let starts = [[500.0, 990.0], [500.0, 10.0], [500.0, 500.0]];
        assert_eq!(scan.assign(&starts), vec![2, 0, 1]);
        assert_eq!(
            scan_band(1000.0, 0.0, 1000.0, 77.0),
            scan_track(1000.0, 77.0),
            "one band is the whole area's track"
        );
    }
}
