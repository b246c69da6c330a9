//! The map's value types: buildings, node positions and a user's explicit map (MODEL §1). No
//! behaviour beyond their own geometry, so that the scenario (`config`) and the map generator
//! (`map`) can both use them.

use serde::{Deserialize, Serialize};

/// An axis-aligned building `[x0,x1]×[y0,y1]×[0,height]`, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Building {
    /// Lower x of the footprint.
    pub x0: f64,
    /// Lower y of the footprint.
    pub y0: f64,
    /// Upper x of the footprint.
    pub x1: f64,
    /// Upper y of the footprint.
    pub y1: f64,
    /// Roof height above ground.
    pub height: f64,
}

impl Building {
    /// Whether `(x, y)` lies in the closed footprint.
    pub fn contains_2d(&self, x: f64, y: f64) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }

    /// A finite, non-degenerate box with a non-negative height.
    pub fn validate(&self) -> Result<(), String> {
        let all = [self.x0, self.y0, self.x1, self.y1, self.height];
        if !all.iter().all(|v| v.is_finite()) {
            return Err(format!("coordinates must be finite, got {all:?}"));
        }
        if self.x1 < self.x0 || self.y1 < self.y0 {
            return Err(format!(
                "needs x0 <= x1 and y0 <= y1, got x [{}, {}], y [{}, {}]",
                self.x0, self.x1, self.y0, self.y1
            ));
        }
        if self.height < 0.0 {
            return Err(format!("height must be >= 0, got {}", self.height));
        }
        Ok(())
    }
}

/// A ground node position, metres (height 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Point {
    /// x coordinate.
    pub x: f64,
    /// y coordinate.
    pub y: f64,
}

/// A user-supplied map: buildings and node positions.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExplicitMap {
    /// Buildings as boxes.
    pub buildings: Vec<Building>,
    /// Ground nodes; inside the area and outside every footprint.
    pub nodes: Vec<Point>,
}
