//! PNG figures of a run: learning curves from `metrics.jsonl`, and the trajectory of an evaluated
//! episode on the map (buildings shaded by height, nodes, path, start) from `map.json` and
//! `eval.json`. Text uses the embedded DejaVu Sans, so no system font is needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::Context;
use plotters::prelude::*;
use plotters::style::FontStyle;
use serde::{Deserialize, Serialize};

use crate::eval::EvalReport;
use crate::metrics::{self, EpisodeRecord};

static FONT: Once = Once::new();

fn font() {
    FONT.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// What a map figure needs, written by `trainer train` into the run directory.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MapInfo {
    /// Side of the area, m.
    pub area_side: f64,
    /// `[x0, y0, x1, y1, height]` per building.
    pub buildings: Vec<[f64; 5]>,
    /// `[x, y]` per node.
    pub nodes: Vec<[f64; 2]>,
    /// Horizontal LoS coverage radius, m.
    pub coverage_radius: f64,
}

impl MapInfo {
    /// From a Describe reply.
    pub fn from_describe(d: &uavdc_proto::v1::DescribeResponse) -> Self {
        Self {
            area_side: d.scenario.as_ref().and_then(|s| s.area_side).unwrap_or(0.0),
            buildings: d
                .buildings
                .iter()
                .map(|b| [b.x0, b.y0, b.x1, b.y1, b.height])
                .collect(),
            nodes: d.nodes.iter().map(|p| [p.x, p.y]).collect(),
            coverage_radius: d.coverage_radius,
        }
    }
}

/// Trailing moving average over `w` values, skipping non-finite ones (an episode without
/// updates has no loss); NaN where a window holds none.
pub fn moving_average(v: &[f64], w: usize) -> Vec<f64> {
    let w = w.max(1);
    (0..v.len())
        .map(|i| {
            let win = v[i.saturating_sub(w - 1)..=i]
                .iter()
                .copied()
                .filter(|x| x.is_finite());
            let (sum, n) = win.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
            if n == 0 { f64::NAN } else { sum / n as f64 }
        })
        .collect()
}

type Err = Box<dyn std::error::Error + Send + Sync>;

fn curve(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    title: &str,
    xs: &[f64],
    series: &[(&str, Vec<f64>, RGBColor)],
) -> Result<(), Err> {
    let finite = series
        .iter()
        .flat_map(|s| s.1.iter().copied())
        .filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (lo, hi) = if lo.is_finite() {
        (lo, if hi > lo { hi } else { lo + 1.0 })
    } else {
        (0.0, 1.0)
    };
    let pad = (hi - lo) * 0.05;
    let x_hi = xs.last().copied().unwrap_or(1.0).max(1.0);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..x_hi, (lo - pad)..(hi + pad))?;
    chart
        .configure_mesh()
        .x_desc("episode")
        .label_style(("sans-serif", 12))
        .draw()?;
    for (name, ys, color) in series {
        let pts: Vec<(f64, f64)> = xs
            .iter()
            .copied()
            .zip(ys.iter().copied())
            .filter(|p| p.1.is_finite())
            .collect();
        let c = *color;
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Return, completion rate and critic loss against the episode, as one PNG.
pub fn learning_curves(records: &[EpisodeRecord], out: &Path) -> anyhow::Result<()> {
    font();
    let draw = || -> Result<(), Err> {
        let root = BitMapBackend::new(out, (900, 900)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((3, 1));
        let xs: Vec<f64> = records.iter().map(|r| r.episode as f64).collect();
        let w = (records.len() / 50).clamp(1, 100);
        let ret: Vec<f64> = records.iter().map(|r| r.episode_return).collect();
        let comp: Vec<f64> = records
            .iter()
            .map(|r| f64::from(u8::from(r.completed)))
            .collect();
        let loss: Vec<f64> = records
            .iter()
            .map(|r| r.critic_loss.unwrap_or(f64::NAN))
            .collect();
        curve(
            &panels[0],
            "episode return",
            &xs,
            &[
                ("return", ret.clone(), RGBColor(170, 170, 220)),
                (&format!("mean of {w}"), moving_average(&ret, w), BLUE),
            ],
        )?;
        curve(
            &panels[1],
            "completion rate",
            &xs,
            &[(
                &format!("mean of {w}"),
                moving_average(&comp, w),
                RGBColor(0, 140, 0),
            )],
        )?;
        curve(
            &panels[2],
            "critic loss (mean per episode)",
            &xs,
            &[("critic loss", loss, RED)],
        )?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("plotting {}: {e}", out.display()))
}

/// One trajectory on the map, top view.
pub fn trajectory(map: &MapInfo, path: &[[f64; 2]], title: &str, out: &Path) -> anyhow::Result<()> {
    let one: Vec<[f64; 3]> = path.iter().map(|p| [p[0], p[1], 0.0]).collect();
    fleet_trajectory(map, &[one], title, out)
}

/// The colour of UAV `u`'s path: blue for the first (the single UAV's colour), then the palette.
fn uav_colour(u: usize) -> RGBColor {
    if u == 0 {
        BLUE
    } else {
        PALETTE[u % PALETTE.len()]
    }
}

/// Every UAV's trajectory (`paths[u]`: `[x, y, h]` per step) on the map, top view, one colour
/// per UAV with a legend when there are several.
pub fn fleet_trajectory(
    map: &MapInfo,
    paths: &[Vec<[f64; 3]>],
    title: &str,
    out: &Path,
) -> anyhow::Result<()> {
    font();
    let draw = || -> Result<(), Err> {
        let root = BitMapBackend::new(out, (800, 800)).into_drawing_area();
        root.fill(&WHITE)?;
        let d = map.area_side;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..d, 0.0..d)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .label_style(("sans-serif", 12))
            .draw()?;
        let hmax = map.buildings.iter().map(|b| b[4]).fold(1.0, f64::max);
        chart.draw_series(map.buildings.iter().map(|b| {
            let g = (230.0 - 170.0 * b[4] / hmax) as u8;
            Rectangle::new([(b[0], b[1]), (b[2], b[3])], RGBColor(g, g, g).filled())
        }))?;
        for (u, path) in paths.iter().enumerate() {
            let c = uav_colour(u);
            let pts: Vec<(f64, f64)> = path.iter().map(|p| (p[0], p[1])).collect();
            let line = chart.draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?;
            if paths.len() > 1 {
                line.label(format!("UAV {}", u + 1)).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            }
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 2, c.filled())))?;
            if let Some(&s) = pts.first() {
                chart.draw_series(std::iter::once(TriangleMarker::new(s, 9, GREEN.filled())))?;
            }
        }
        chart.draw_series(
            map.nodes
                .iter()
                .map(|n| Cross::new((n[0], n[1]), 6, RED.stroke_width(2))),
        )?;
        if paths.len() > 1 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .draw()?;
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("plotting {}: {e}", out.display()))
}

/// The figures of a run directory; returns the files written.
pub fn run_plots(run_dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let records = metrics::read(run_dir)?;
    if records.is_empty() {
        anyhow::bail!(
            "{} has no episodes yet",
            run_dir.join("metrics.jsonl").display()
        );
    }
    let mut written = Vec::new();
    let curves = run_dir.join("learning_curves.png");
    learning_curves(&records, &curves)?;
    written.push(curves);
    let (map_p, eval_p) = (run_dir.join("map.json"), run_dir.join("eval.json"));
    if map_p.exists() && eval_p.exists() {
        let map: MapInfo =
            serde_json::from_str(&std::fs::read_to_string(&map_p)?).context("map.json")?;
        let report: EvalReport =
            serde_json::from_str(&std::fs::read_to_string(&eval_p)?).context("eval.json")?;
        if let Some(ep) = report.per_episode.iter().find(|e| !e.trajectory.is_empty()) {
            let out = run_dir.join("trajectory.png");
            let title = format!(
                "{}: seed {}, {} steps, {:.1} s, {}",
                report.policy,
                ep.seed,
                ep.steps,
                ep.completion_time,
                if ep.completed {
                    "all served"
                } else {
                    "incomplete"
                }
            );
            let out3 = run_dir.join("trajectory-3d.png");
            if ep.uav_trajectories.is_empty() {
                trajectory(&map, &ep.trajectory, &title, &out)?;
                // The 3D view flies at the run's altitude (from its config.toml).
                let cfg = crate::config::TrainConfig::from_path(&run_dir.join("config.toml"))?;
                trajectory_3d(&map, &ep.trajectory, cfg.scenario.altitude, &title, &out3)?;
            } else {
                // A fleet, or altitude control: every UAV, at the altitudes it flew.
                fleet_trajectory(&map, &ep.uav_trajectories, &title, &out)?;
                fleet_trajectory_3d(&map, &ep.uav_trajectories, &title, &out3)?;
            }
            written.push(out);
            written.push(out3);
        }
    }
    Ok(written)
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// One line per series over a swept parameter (an experiment's figure).
pub fn sweep(
    series: &[(String, Vec<(f64, f64)>)],
    x_name: &str,
    y_name: &str,
    title: &str,
    out: &Path,
) -> anyhow::Result<()> {
    font();
    let draw = || -> Result<(), Err> {
        let root = BitMapBackend::new(out, (800, 500)).into_drawing_area();
        root.fill(&WHITE)?;
        let pts = series.iter().flat_map(|s| s.1.iter().copied());
        let (x0, x1, y0, y1) = pts.fold(
            (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ),
            |a, p| (a.0.min(p.0), a.1.max(p.0), a.2.min(p.1), a.3.max(p.1)),
        );
        let (x0, x1) = if x1 > x0 {
            (x0, x1)
        } else {
            (x0 - 1.0, x0 + 1.0)
        };
        let pad = ((y1 - y0) * 0.1).max(1e-3);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, (y0 - pad).min(0.0)..(y1 + pad))?;
        chart
            .configure_mesh()
            .x_desc(x_name)
            .y_desc(y_name)
            .label_style(("sans-serif", 12))
            .draw()?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let c = PALETTE[i % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 12))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("plotting {}: {e}", out.display()))
}

/// Moving averages (10 episodes) of the return of several runs, their completion rate and their
/// critic loss.
pub fn curves(
    runs: &[(String, Vec<EpisodeRecord>)],
    title: &str,
    out: &Path,
) -> anyhow::Result<()> {
    font();
    let draw = || -> Result<(), Err> {
        let root = BitMapBackend::new(out, (900, 1100)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((3, 1));
        for (panel, (what, get)) in panels.iter().zip([
            (
                "return",
                (|e: &EpisodeRecord| e.episode_return) as fn(&EpisodeRecord) -> f64,
            ),
            ("completion rate", |e: &EpisodeRecord| {
                f64::from(u8::from(e.completed))
            }),
            ("critic loss", |e: &EpisodeRecord| {
                e.critic_loss.unwrap_or(f64::NAN)
            }),
        ]) {
            let longest = runs.iter().map(|r| r.1.len()).max().unwrap_or(1);
            let series: Vec<(String, Vec<f64>, RGBColor)> = runs
                .iter()
                .enumerate()
                .map(|(i, (name, recs))| {
                    let v: Vec<f64> = recs.iter().map(get).collect();
                    (
                        name.clone(),
                        moving_average(&v, 10),
                        PALETTE[i % PALETTE.len()],
                    )
                })
                .collect();
            let xs: Vec<f64> = (1..=longest).map(|e| e as f64).collect();
            let series_ref: Vec<(&str, Vec<f64>, RGBColor)> = series
                .iter()
                .map(|(n, v, c)| (n.as_str(), v.clone(), *c))
                .collect();
            curve(panel, &format!("{title}: {what}"), &xs, &series_ref)?;
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("plotting {}: {e}", out.display()))
}

/// A 3D view of the city (buildings as boxes), the nodes on the ground and the flight path at
/// its altitude.
pub fn trajectory_3d(
    map: &MapInfo,
    path: &[[f64; 2]],
    altitude: f64,
    title: &str,
    out: &Path,
) -> anyhow::Result<()> {
    let one: Vec<[f64; 3]> = path.iter().map(|p| [p[0], p[1], altitude]).collect();
    fleet_trajectory_3d(map, &[one], title, out)
}

/// A 3D view of the city, the nodes and every UAV's path at the altitudes it flew
/// (`paths[u]`: `[x, y, h]` per step), one colour per UAV.
pub fn fleet_trajectory_3d(
    map: &MapInfo,
    paths: &[Vec<[f64; 3]>],
    title: &str,
    out: &Path,
) -> anyhow::Result<()> {
    font();
    let draw = || -> Result<(), Err> {
        let root = BitMapBackend::new(out, (900, 800)).into_drawing_area();
        root.fill(&WHITE)?;
        let d = map.area_side;
        let highest = paths.iter().flatten().map(|p| p[2]).fold(1.0, f64::max);
        let top = highest * 1.1;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .build_cartesian_3d(0.0..d, 0.0..top, 0.0..d)?;
        chart.with_projection(|mut p| {
            p.pitch = 0.55;
            p.yaw = 0.6;
            p.scale = 0.85;
            p.into_matrix()
        });
        chart
            .configure_axes()
            .label_style(("sans-serif", 11))
            .draw()?;
        let hmax = map.buildings.iter().map(|b| b[4]).fold(1.0, f64::max);
        chart.draw_series(map.buildings.iter().map(|b| {
            let g = (230.0 - 150.0 * b[4] / hmax) as u8;
            Cubiod::new(
                [(b[0], 0.0, b[1]), (b[2], b[4], b[3])],
                RGBColor(g, g, g).mix(0.6).filled(),
                RGBColor(90, 90, 90),
            )
        }))?;
        chart.draw_series(
            map.nodes
                .iter()
                .map(|n| Circle::new((n[0], 0.0, n[1]), 4, RED.filled())),
        )?;
        for (u, path) in paths.iter().enumerate() {
            let pts: Vec<(f64, f64, f64)> = path.iter().map(|p| (p[0], p[2], p[1])).collect();
            chart.draw_series(LineSeries::new(pts.clone(), uav_colour(u).stroke_width(2)))?;
            if let Some(&s) = pts.first() {
                chart.draw_series(std::iter::once(Circle::new(s, 6, GREEN.filled())))?;
            }
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("plotting {}: {e}", out.display()))
}

/// One arm's performance profile: the fraction of missions whose ratio to the Oracle is at most
/// τ, for each τ, with its 95 % band.
#[derive(Clone, Debug)]
pub struct Profile {
    /// The arm (`td3 (5 seeds)`, `greedy`).
    pub name: String,
    /// τ.
    pub taus: Vec<f64>,
    /// The fraction at each τ, with its band.
    pub values: Vec<crate::stats::Estimate>,
}

/// Performance profiles, one panel per sweep point (`panels`: its title and its arms' curves),
/// each curve with its band shaded.
pub fn profiles(panels: &[(String, Vec<Profile>)], title: &str, out: &Path) -> anyhow::Result<()> {
    font();
    let draw = || -> Result<(), Err> {
        let cols = panels.len().clamp(1, 3);
        let rows = panels.len().div_ceil(cols).max(1);
        let root = BitMapBackend::new(out, (430 * cols as u32, 60 + 360 * rows as u32))
            .into_drawing_area();
        root.fill(&WHITE)?;
        let (head, body) = root.split_vertically(40);
        head.titled(title, ("sans-serif", 18))?;
        let cells = body.split_evenly((rows, cols));
        for (cell, (name, arms)) in cells.iter().zip(panels) {
            let (t0, t1) = arms
                .iter()
                .flat_map(|a| a.taus.iter().copied())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |a, t| {
                    (a.0.min(t), a.1.max(t))
                });
            let (t0, t1) = if t1 > t0 { (t0, t1) } else { (0.0, 2.0) };
            let mut chart = ChartBuilder::on(cell)
                .caption(name, ("sans-serif", 14))
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(45)
                .build_cartesian_2d(t0..t1, 0.0..1.0)?;
            chart
                .configure_mesh()
                .x_desc("τ: time over the Oracle's")
                .y_desc("missions with ratio ≤ τ")
                .label_style(("sans-serif", 11))
                .draw()?;
            for (i, arm) in arms.iter().enumerate() {
                let c = PALETTE[i % PALETTE.len()];
                let band: Vec<(f64, f64)> = arm
                    .taus
                    .iter()
                    .zip(&arm.values)
                    .map(|(&t, e)| (t, e.hi))
                    .chain(
                        arm.taus
                            .iter()
                            .zip(&arm.values)
                            .rev()
                            .map(|(&t, e)| (t, e.lo)),
                    )
                    .collect();
                chart.draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))?;
                let line: Vec<(f64, f64)> = arm
                    .taus
                    .iter()
                    .zip(&arm.values)
                    .map(|(&t, e)| (t, e.point))
                    .collect();
                chart
                    .draw_series(LineSeries::new(line, c.stroke_width(2)))?
                    .label(arm.name.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .label_font(("sans-serif", 11))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("plotting {}: {e}", out.display()))
}
