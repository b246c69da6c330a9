//! Exact line-of-sight between the UAV and a ground node (MODEL §2): the segment
//! `(x̄,ȳ,0) → (x,y,H)` is blocked iff it meets a closed building box.
//!
//! The accelerated test stays exact: a uniform grid over the area lists, per cell, every building
//! whose footprint touches the cell; the query visits a conservative superset of the cells that the
//! segment's horizontal projection crosses, restricted to the part of the segment that is not above
//! the tallest roof, and runs the same slab test as the brute force on each listed box.

use crate::map::Building;

/// Padding added around each column's y-range so rounding never skips a crossed cell.
const CELL_PAD: f64 = 1e-6;

/// Whether the segment from the ground node `(nx, ny, 0)` to the UAV `(ux, uy, h)` meets `b`.
///
/// Slab test over the segment parameter `t ∈ [0, 1]` (t = 0 at the node); boxes are closed.
#[inline]
pub fn segment_hits_box(nx: f64, ny: f64, ux: f64, uy: f64, h: f64, b: &Building) -> bool {
    let mut t0: f64 = 0.0;
    // z(t) = h·t ≤ height ⇔ t ≤ height / h; z ≥ 0 always holds on the segment.
    let mut t1: f64 = (b.height / h).min(1.0);
    for (p, d, lo, hi) in [(nx, ux - nx, b.x0, b.x1), (ny, uy - ny, b.y0, b.y1)] {
        if d == 0.0 {
            if p < lo || p > hi {
                return false;
            }
        } else {
            let inv = 1.0 / d;
            let (mut ta, mut tb) = ((lo - p) * inv, (hi - p) * inv);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
    }
    t0 <= t1
}

/// LoS by testing every building: the reference the grid is checked against.
pub fn los_brute_force(buildings: &[Building], nx: f64, ny: f64, ux: f64, uy: f64, h: f64) -> bool {
    !buildings
        .iter()
        .any(|b| segment_hits_box(nx, ny, ux, uy, h, b))
}

/// Cells per side (1 to 4096) and the exact cell edge of a grid over `[0, side]²` asked for cells
/// of about `cell` metres.
fn grid_dims(side: f64, cell: f64) -> (usize, f64) {
    let n = ((side / cell).ceil() as usize).clamp(1, 4096);
    (n, side / n as f64)
}

/// The cells `(i0, i1, j0, j1)` that `b`'s footprint touches, or None when the box can block
/// nothing: entirely outside the area (it can never meet a segment that lies inside it) or flat.
fn cell_span(b: &Building, side: f64, cell: f64, n: usize) -> Option<(usize, usize, usize, usize)> {
    if b.x1 < 0.0 || b.y1 < 0.0 || b.x0 > side || b.y0 > side || b.height <= 0.0 {
        return None;
    }
    let clamp = |v: f64| ((v / cell).floor().max(0.0) as usize).min(n - 1);
    Some((clamp(b.x0), clamp(b.x1), clamp(b.y0), clamp(b.y1)))
}

/// A uniform grid over `[0, side]²` listing the buildings that touch each cell.
#[derive(Clone, Debug)]
pub struct LosGrid {
    /// The boxes, copied so one cache line holds each.
    boxes: Vec<Building>,
    /// Edge of one square cell, m.
    cell: f64,
    /// Cells per side.
    n: usize,
    /// CSR offsets into `items`, `n*n + 1` entries.
    start: Vec<u32>,
    /// Box indices, grouped by cell.
    items: Vec<u32>,
    /// The tallest roof; above it nothing can block.
    max_height: f64,
}

impl LosGrid {
    /// Indexes `buildings` over `[0, side]²` with cells of about `cell` metres.
    pub fn new(buildings: &[Building], side: f64, cell: f64) -> Self {
        let (n, cell) = grid_dims(side, cell);
        let mut counts = vec![0u32; n * n + 1];
        let mut spans = Vec::with_capacity(buildings.len());
        for b in buildings {
            let Some(span) = cell_span(b, side, cell, n) else {
                spans.push(None);
                continue;
            };
            for j in span.2..=span.3 {
                for i in span.0..=span.1 {
                    counts[j * n + i + 1] += 1;
                }
            }
            spans.push(Some(span));
        }
        for c in 1..counts.len() {
            counts[c] += counts[c - 1];
        }
        let start = counts.clone();
        let mut fill = counts;
        let mut items = vec![0u32; start[n * n] as usize];
        for (idx, span) in spans.iter().enumerate() {
            let Some((i0, i1, j0, j1)) = *span else {
                continue;
            };
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let slot = &mut fill[j * n + i];
                    items[*slot as usize] = idx as u32;
                    *slot += 1;
                }
            }
        }
        let max_height = buildings.iter().map(|b| b.height).fold(0.0, f64::max);
        Self {
            boxes: buildings.to_vec(),
            cell,
            n,
            start,
            items,
            max_height,
        }
    }

    /// What [`LosGrid::new`] would allocate for `boxes` over `[0, side]²` with cells of about
    /// `cell` metres, in bytes, without building it: the copied boxes, the `n² + 1` offsets and one
    /// index per (box, cell) pair. Only the footprints and the sign of each height matter, so the
    /// boxes may be placeholders with the real footprints. Equals [`LosGrid::heap_bytes`] of the
    /// grid built from the same boxes (tested).
    pub fn estimated_bytes(
        boxes: impl ExactSizeIterator<Item = Building>,
        side: f64,
        cell: f64,
    ) -> u64 {
        let (n, cell) = grid_dims(side, cell);
        let count = boxes.len() as u64;
        let items: u64 = boxes
            .filter_map(|b| cell_span(&b, side, cell, n))
            .map(|(i0, i1, j0, j1)| ((i1 - i0 + 1) * (j1 - j0 + 1)) as u64)
            .sum();
        count * size_of::<Building>() as u64
            + ((n * n + 1) as u64 + items) * size_of::<u32>() as u64
    }

    /// The bytes this grid's buffers hold (their capacities).
    pub fn heap_bytes(&self) -> u64 {
        (self.boxes.capacity() * size_of::<Building>()
            + (self.start.capacity() + self.items.capacity()) * size_of::<u32>()) as u64
    }

    /// Whether the node `(nx, ny, 0)` sees the UAV `(ux, uy, h)`; both must lie in `[0, side]²`.
    #[inline]
    pub fn los(&self, nx: f64, ny: f64, ux: f64, uy: f64, h: f64) -> bool {
        if self.items.is_empty() {
            return true;
        }
        // Beyond t = max_height / h the segment is above every roof.
        let s = (self.max_height / h).min(1.0);
        let (ex, ey) = (nx + (ux - nx) * s, ny + (uy - ny) * s);
        let (xa, xb) = (nx.min(ex), nx.max(ex));
        let (ya, yb) = (ny.min(ey), ny.max(ey));
        let last = self.n - 1;
        let cell_of = |v: f64| ((v / self.cell).floor().max(0.0) as usize).min(last);
        let (ci0, ci1) = (cell_of(xa - CELL_PAD), cell_of(xb + CELL_PAD));
        let dx = ex - nx;
        let slope = if dx.abs() > 1e-12 {
            (ey - ny) / dx
        } else {
            f64::NAN
        };
        for ci in ci0..=ci1 {
            // The part of the projection inside this column, and its y extent.
            let (ylo, yhi) = if slope.is_nan() {
                (ya, yb)
            } else {
                let xl = xa.max(ci as f64 * self.cell);
                let xr = xb.min((ci + 1) as f64 * self.cell);
                let y_l = ny + (xl - nx) * slope;
                let y_r = ny + (xr - nx) * slope;
                (y_l.min(y_r).max(ya), y_l.max(y_r).min(yb))
            };
            let (cj0, cj1) = (cell_of(ylo - CELL_PAD), cell_of(yhi + CELL_PAD));
            for cj in cj0..=cj1 {
                let c = cj * self.n + ci;
                let (a, b) = (self.start[c] as usize, self.start[c + 1] as usize);
                for &bi in &self.items[a..b] {
                    if segment_hits_box(nx, ny, ux, uy, h, &self.boxes[bi as usize]) {
                        return false;
                    }
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn b(x0: f64, y0: f64, x1: f64, y1: f64, height: f64) -> Building {
        Building {
            x0,
            y0,
            x1,
            y1,
            height,
        }
    }

    #[test]
    fn slab_test_cases() {
        let tower = b(40.0, -10.0, 60.0, 10.0, 50.0);
        // Passes through the tower low down.
        assert!(segment_hits_box(0.0, 0.0, 100.0, 0.0, 95.0, &tower));
        // At x = 40 the segment is at 38 m < 50: blocked; a short building is cleared.
        assert!(!segment_hits_box(
            0.0,
            0.0,
            100.0,
            0.0,
            95.0,
            &b(40.0, -10.0, 60.0, 10.0, 30.0)
        ));
        // Beside the tower.
        assert!(!segment_hits_box(0.0, 20.0, 100.0, 20.0, 95.0, &tower));
        // Vertical segment straight above a point outside the footprint.
        assert!(!segment_hits_box(0.0, 0.0, 0.0, 0.0, 95.0, &tower));
        // Grazing a roof edge counts as blocked (closed boxes).
        let h = 100.0;
        let roof = b(50.0, -1.0, 60.0, 1.0, 50.0);
        assert!(segment_hits_box(0.0, 0.0, 100.0, 0.0, h, &roof));
    }

    fn random_city(rng: &mut ChaCha8Rng, side: f64, count: usize) -> Vec<Building> {
        (0..count)
            .map(|_| {
                let x0 = rng.random::<f64>() * side * 1.1 - side * 0.05;
                let y0 = rng.random::<f64>() * side * 1.1 - side * 0.05;
                let w = rng.random::<f64>() * side * 0.15;
                let d = rng.random::<f64>() * side * 0.15;
                b(x0, y0, x0 + w, y0 + d, rng.random::<f64>() * 60.0)
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// The grid gives the brute-force answer on random maps, cell sizes and segments,
        /// including axis-parallel and degenerate (vertical) segments.
        #[test]
        fn grid_equals_brute_force(seed in any::<u64>(), cell in 5.0f64..400.0, count in 0usize..80) {
            let side = 1000.0;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let city = random_city(&mut rng, side, count);
            let grid = LosGrid::new(&city, side, cell);
            for q in 0..300 {
                let mut p = [0.0f64; 4];
                for v in &mut p {
                    *v = rng.random::<f64>() * side;
                }
                match q % 5 {
                    0 => p[2] = p[0],                // same x
                    1 => p[3] = p[1],                // same y
                    2 => { p[2] = p[0]; p[3] = p[1]; } // vertical
                    3 => { p[0] = ((p[0] / cell).round() * cell).min(side); p[2] = ((p[2] / cell).round() * cell).min(side); } // on cell lines
                    _ => {}
                }
                let h = 20.0 + rng.random::<f64>() * 100.0;
                prop_assert_eq!(
                    grid.los(p[0], p[1], p[2], p[3], h),
                    los_brute_force(&city, p[0], p[1], p[2], p[3], h),
                    "node ({}, {}) uav ({}, {}, {})", p[0], p[1], p[2], p[3], h
                );
            }
        }
    }

    #[test]
    fn grid_equals_brute_force_on_the_lattice() {
        let cfg = crate::config::ScenarioConfig::default();
        let map = crate::map::CityMap::generate(&cfg).unwrap();
        let grid = LosGrid::new(&map.buildings, cfg.area_side, cfg.lattice().pitch);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut blocked = 0;
        for _ in 0..20_000 {
            let n = map.nodes[rng.random_range(0..map.nodes.len())];
            let (ux, uy) = (rng.random::<f64>() * 1000.0, rng.random::<f64>() * 1000.0);
            let g = grid.los(n.x, n.y, ux, uy, 95.0);
            assert_eq!(g, los_brute_force(&map.buildings, n.x, n.y, ux, uy, 95.0));
            blocked += usize::from(!g);
        }
        assert!(
            blocked > 1000,
            "the city should block some links: {blocked}"
        );
    }
}
