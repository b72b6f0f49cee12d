//! Figures of the paper's kind (section IV, Figs. 4–7), as SVG (plotters; text needs no system
//! fonts in SVG). All axes in millimetres, as in the paper; the slave base frame with `y` up, so
//! the plate's four holes lie in the `x–z` plane and a top view is `x` against `z`.
//!
//! - [`takes_figure`]: recorded takes in a top view and per axis against time, the start of each
//!   marked by a circle and its end by a square (Figs. 2, 5a, 6a, 7a).
//! - [`phase_figure`]: one axis of every take against the phase a method estimated for it, with
//!   the learned trajectory over it (Fig. 4).
//! - [`reproductions_figure`]: reproductions in a top view with the holes drawn, and their height
//!   against time with the plate top and the insertion threshold (Figs. 5b–d, 6b–d, 7b–d).

use crate::error::{bail, CellError, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use reprise_learn::{Demonstration, LearnReport, Trajectory};
use reprise_sim::{ScoreConfig, WorldConfig};
use std::f64::consts::TAU;
use std::path::Path;

/// Line colours, cycled.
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

/// Most points drawn per line: longer paths are decimated (a 1 kHz take has thousands of
/// samples; the figure needs a few hundred per panel).
const MAX_POINTS: usize = 1500;

/// Every `len/MAX_POINTS`-th point of `pts`, plus the last.
fn decimate(pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let stride = pts.len().div_ceil(MAX_POINTS).max(1);
    let mut out: Vec<(f64, f64)> = pts.iter().step_by(stride).copied().collect();
    if let (Some(last), Some(end)) = (pts.last(), out.last()) {
        if last != end {
            out.push(*last);
        }
    }
    out
}

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

const AXES: [&str; 3] = ["x", "y", "z"];

/// A labelled 3-D path over time, slave frame, m.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// Legend label.
    pub label: String,
    /// Time, s.
    pub t_s: Vec<f64>,
    /// Positions `[x, y, z]`, m.
    pub x_m: Vec<[f64; 3]>,
}

impl Track {
    /// A demonstration's first three DOF as a track, time from its first row.
    pub fn from_demo(label: &str, d: &Demonstration) -> Self {
        let t0 = d.t_s.first().copied().unwrap_or(0.0);
        let col = |k: usize, i: usize| {
            d.columns
                .get(k)
                .and_then(|c| c.get(i))
                .copied()
                .unwrap_or(0.0)
        };
        Self {
            label: label.to_string(),
            t_s: d.t_s.iter().map(|t| t - t0).collect(),
            x_m: (0..d.len())
                .map(|i| [col(0, i), col(1, i), col(2, i)])
                .collect(),
        }
    }

    /// A rollout as a track.
    pub fn from_trajectory(label: &str, t: &Trajectory) -> Self {
        let col = |x: &Vec<f64>, k: usize| x.get(k).copied().unwrap_or(0.0);
        Self {
            label: label.to_string(),
            t_s: t.t_s.clone(),
            x_m: t
                .x
                .iter()
                .map(|x| [col(x, 0), col(x, 1), col(x, 2)])
                .collect(),
        }
    }
}

/// `(lo, hi)` of `v` padded by 5 % (at least `min_pad`), never empty.
fn bounds(v: impl Iterator<Item = f64>, min_pad: f64) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = (0.05 * (hi - lo)).max(min_pad);
    (lo - pad, hi + pad)
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Start (circle) and end (square) markers of a path of points in chart coordinates.
fn draw_ends<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    pts: &[(f64, f64)],
    c: RGBColor,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    if let (Some(first), Some(last)) = (pts.first(), pts.last()) {
        chart
            .draw_series(std::iter::once(Circle::new(*first, 5, c.stroke_width(2))))
            .map_err(|e| CellError::Invalid(format!("drawing a marker: {e}")))?;
        chart
            .draw_series(std::iter::once(
                EmptyElement::at(*last) + Rectangle::new([(-5, -5), (5, 5)], c.stroke_width(2)),
            ))
            .map_err(|e| CellError::Invalid(format!("drawing a marker: {e}")))?;
    }
    Ok(())
}

/// The four holes as circles of the hole radius in a top view (mm).
fn hole_outlines(world: &WorldConfig) -> Vec<Vec<(f64, f64)>> {
    (0..WorldConfig::HOLES)
        .map(|k| {
            let c = world.hole_centre_m(k);
            let r = world.plate.hole_radius_m;
            (0..=64)
                .map(|i| {
                    let a = TAU * i as f64 / 64.0;
                    ((c.x + r * a.cos()) * 1e3, (c.z + r * a.sin()) * 1e3)
                })
                .collect()
        })
        .collect()
}

/// Top view (`x` against `z`, mm) of `tracks` on `area`, holes drawn if `world` is given.
fn top_view(
    area: &Area<'_>,
    caption: &str,
    tracks: &[Track],
    world: Option<&WorldConfig>,
    ends: bool,
) -> Result<()> {
    let holes = world.map(hole_outlines).unwrap_or_default();
    let xs = tracks
        .iter()
        .flat_map(|t| t.x_m.iter().map(|p| p[0] * 1e3))
        .chain(holes.iter().flatten().map(|p| p.0));
    let zs = tracks
        .iter()
        .flat_map(|t| t.x_m.iter().map(|p| p[2] * 1e3))
        .chain(holes.iter().flatten().map(|p| p.1));
    let (x0, x1) = bounds(xs, 1.0);
    let (z0, z1) = bounds(zs, 1.0);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, z0..z1)?;
    chart
        .configure_mesh()
        .x_desc("x (mm)")
        .y_desc("z (mm)")
        .draw()?;
    for h in holes {
        chart.draw_series(LineSeries::new(h, BLACK.stroke_width(1)))?;
    }
    for (i, t) in tracks.iter().enumerate() {
        let c = colour(i);
        let pts: Vec<(f64, f64)> = decimate(
            &t.x_m
                .iter()
                .map(|p| (p[0] * 1e3, p[2] * 1e3))
                .collect::<Vec<_>>(),
        );
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(1)))?
            .label(t.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
        if ends {
            draw_ends(&mut chart, &pts, c)?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()?;
    Ok(())
}

/// Axis `k` of `tracks` against time (mm) on `area`; optional horizontal reference lines (mm).
fn axis_view(
    area: &Area<'_>,
    k: usize,
    tracks: &[Track],
    ends: bool,
    lines: &[(f64, &str)],
) -> Result<()> {
    let (t0, t1) = bounds(tracks.iter().flat_map(|t| t.t_s.iter().copied()), 0.1);
    let (v0, v1) = bounds(
        tracks
            .iter()
            .flat_map(|t| t.x_m.iter().map(move |p| p[k] * 1e3))
            .chain(lines.iter().map(|l| l.0)),
        1.0,
    );
    let name = AXES.get(k).copied().unwrap_or("?");
    let mut chart = ChartBuilder::on(area)
        .caption(format!("{name} against time"), ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(t0..t1, v0..v1)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(format!("{name} (mm)"))
        .draw()?;
    for &(v, _) in lines {
        chart.draw_series(LineSeries::new(
            [(t0, v), (t1, v)],
            BLACK.mix(0.5).stroke_width(1),
        ))?;
    }
    for (i, t) in tracks.iter().enumerate() {
        let c = colour(i);
        let pts: Vec<(f64, f64)> = decimate(
            &t.t_s
                .iter()
                .zip(&t.x_m)
                .map(|(s, p)| (*s, p[k] * 1e3))
                .collect::<Vec<_>>(),
        );
        chart.draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(1)))?;
        if ends {
            draw_ends(&mut chart, &pts, c)?;
        }
    }
    Ok(())
}

/// Takes in a top view and per axis against time; start circle, end square.
pub fn takes_figure(
    path: &Path,
    title: &str,
    takes: &[Track],
    world: Option<&WorldConfig>,
) -> Result<()> {
    if takes.is_empty() {
        bail!("no takes to plot");
    }
    let root = SVGBackend::new(path, (1200, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let panels = root.split_evenly((2, 2));
    if let [a, b, c, d] = panels.as_slice() {
        top_view(a, "top view (holes: plate)", takes, world, true)?;
        axis_view(b, 0, takes, true, &[])?;
        axis_view(c, 1, takes, true, &[])?;
        axis_view(d, 2, takes, true, &[])?;
    }
    root.present()?;
    Ok(())
}

/// Splits `(phase, value)` points at the wraps of the phase, so no line crosses the plot.
fn split_at_wraps(pts: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    let mut prev: Option<f64> = None;
    for &(s, v) in pts {
        if prev.is_some_and(|p| (s - p).abs() > std::f64::consts::PI) {
            out.push(Vec::new());
        }
        if let Some(last) = out.last_mut() {
            last.push((s, v));
        }
        prev = Some(s);
    }
    out.retain(|s| !s.is_empty());
    out
}

/// Axis `axis` of every demonstration against the phase `report` estimated for it (first model
/// group; rad, wrapped into `[0, 2π)`), with the learned trajectory (`rollout`) over it.
pub fn phase_figure(
    path: &Path,
    title: &str,
    axis: usize,
    demos: &[Demonstration],
    report: &LearnReport,
    rollout: Option<&Trajectory>,
) -> Result<()> {
    let name = AXES.get(axis).copied().unwrap_or("?");
    let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for (j, (d, tr)) in demos.iter().zip(&report.takes).enumerate() {
        let Some(prog) = tr.progress.first() else {
            continue;
        };
        let Some(col) = d.columns.get(axis) else {
            continue;
        };
        let t0 = d.t_s.first().copied().unwrap_or(0.0);
        let rel: Vec<f64> = d.t_s.iter().map(|t| t - t0).collect();
        let pts = tr
            .t_s
            .iter()
            .zip(prog)
            .map(|(t, u)| {
                let i = rel
                    .partition_point(|x| *x < *t)
                    .min(col.len().saturating_sub(1));
                (
                    (TAU * u).rem_euclid(TAU),
                    col.get(i).copied().unwrap_or(0.0) * 1e3,
                )
            })
            .collect();
        series.push((format!("take {j}"), pts));
    }
    let learned: Vec<(f64, f64)> = rollout
        .map(|r| {
            r.phase
                .iter()
                .zip(&r.x)
                .map(|(s, x)| (s.rem_euclid(TAU), x.get(axis).copied().unwrap_or(0.0) * 1e3))
                .collect()
        })
        .unwrap_or_default();
    let (v0, v1) = bounds(
        series
            .iter()
            .flat_map(|s| s.1.iter().map(|p| p.1))
            .chain(learned.iter().map(|p| p.1)),
        1.0,
    );
    let root = SVGBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..TAU, v0..v1)?;
    chart
        .configure_mesh()
        .x_desc("phase (rad)")
        .y_desc(format!("{name} (mm)"))
        .draw()?;
    for (i, (label, pts)) in series.iter().enumerate() {
        let c = colour(i);
        for (n, seg) in split_at_wraps(pts).into_iter().enumerate() {
            let s = chart.draw_series(LineSeries::new(seg, c.mix(0.7).stroke_width(1)))?;
            if n == 0 {
                s.label(label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            }
        }
    }
    for (n, seg) in split_at_wraps(&learned).into_iter().enumerate() {
        let s = chart.draw_series(LineSeries::new(seg, BLACK.stroke_width(3)))?;
        if n == 0 {
            s.label("learned").legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(3))
            });
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()?;
    root.present()?;
    Ok(())
}

/// Reproductions in a top view with the holes, and their height against time with the plate top
/// and the insertion threshold of the score.
pub fn reproductions_figure(
    path: &Path,
    title: &str,
    runs: &[Track],
    world: &WorldConfig,
) -> Result<()> {
    if runs.is_empty() {
        bail!("no reproductions to plot");
    }
    let root = SVGBackend::new(path, (1200, 500 * runs.len().div_ceil(2).max(1) as u32))
        .into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let top = world.plate_top_y_m() * 1e3;
    let threshold = top - ScoreConfig::default().insertion_threshold_m * 1e3;
    let rows = runs.len().div_ceil(2).max(1);
    let panels = root.split_evenly((rows, 2));
    for (i, (pair, r)) in panels.chunks(2).zip(runs.chunks(2)).enumerate() {
        let _ = i;
        for (area, run) in pair.iter().zip(r) {
            let (a, b) = area.split_horizontally(area.dim_in_pixel().0 / 2);
            top_view(
                &a,
                &format!("{}: top view", run.label),
                std::slice::from_ref(run),
                Some(world),
                true,
            )?;
            axis_view(
                &b,
                1,
                std::slice::from_ref(run),
                true,
                &[(top, "plate top"), (threshold, "insertion threshold")],
            )?;
        }
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wrapping_phase_is_split_where_it_jumps_back() {
        let pts = [(6.0, 1.0), (6.2, 2.0), (0.1, 3.0), (0.3, 4.0)];
        let s = split_at_wraps(&pts);
        assert_eq!(s.len(), 2);
        assert_eq!(s[1][0], (0.1, 3.0));
    }

    #[test]
    fn figures_are_written_as_svg() {
        let dir = tempfile::tempdir().unwrap();
        let world = WorldConfig::default();
        let track = Track {
            label: "a".into(),
            t_s: (0..100).map(|i| i as f64 * 0.01).collect(),
            x_m: (0..100)
                .map(|i| {
                    [
                        0.03 * (i as f64 * 0.1).cos(),
                        -0.04,
                        0.03 * (i as f64 * 0.1).sin(),
                    ]
                })
                .collect(),
        };
        let p = dir.path().join("t.svg");
        takes_figure(&p, "takes", std::slice::from_ref(&track), Some(&world)).unwrap();
        reproductions_figure(
            &dir.path().join("r.svg"),
            "runs",
            &[track.clone(), track],
            &world,
        )
        .unwrap();
        let svg = std::fs::read_to_string(&p).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("x (mm)"));
    }
}
