//! `hexd bench stand|pause|walk --plot DIR`: SVG figures of the runs behind the tables.
//!
//! One figure per terrain ([`Comparison`]): open loop on the left, reactive on the right; copper
//! loss per leg and in total on top (both columns on the same scale), the true leg angles below.
//! Drawn with plotters' SVG backend, so no font files or raster libraries are needed (the
//! viewer renders the text).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::paper::{Comparison, Trace};
use hexd_core::config::LEG_COUNT;

/// Figure size, px.
pub const SIZE: (u32, u32) = (1200, 760);

/// Leg colours (the dashboard's).
const LEG_COLORS: [RGBColor; LEG_COUNT] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
];

/// Window of [`tail_mean_w`], s (the tables' window).
const TAIL_S: f64 = super::paper::MEAN_WINDOW_S;

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("drawing {what}: {message}")]
    Draw { what: String, message: String },
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}: nothing was recorded")]
    Empty(String),
}

/// The file name of a figure: `stand-slope_19_0.svg`, `walk-step_0.092-seed1.svg`.
pub fn file_name(c: &Comparison) -> String {
    let terrain: String = c
        .terrain
        .chars()
        .map(|ch| {
            if ch.is_ascii_alphanumeric() || ch == '-' || ch == '.' {
                ch
            } else {
                '_'
            }
        })
        .collect();
    match c.seed {
        Some(seed) => format!("{}-{terrain}-seed{seed}.svg", c.bench),
        None => format!("{}-{terrain}.svg", c.bench),
    }
}

/// Write every figure into `dir` (created if missing); the paths written.
pub fn write_all(dir: &Path, comparisons: &[Comparison]) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    for c in comparisons {
        let path = dir.join(file_name(c));
        let svg = svg(c)?;
        std::fs::write(&path, svg).map_err(|source| PlotError::Io {
            path: path.clone(),
            source,
        })?;
        written.push(path);
    }
    Ok(written)
}

fn total(legs: &[f64; LEG_COUNT]) -> f64 {
    legs.iter().sum()
}

/// Mean total copper loss over the trace's last [`TAIL_S`], W.
pub fn tail_mean_w(t: &Trace) -> f64 {
    let Some(&end) = t.time_s.last() else {
        return f64::NAN;
    };
    let v: Vec<f64> = t
        .time_s
        .iter()
        .zip(&t.leg_copper_w)
        .filter(|(time, _)| **time >= end - TAIL_S)
        .map(|(_, w)| total(w))
        .collect();
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Degrees wrapped to [-180, 180).
fn wrap_deg(rad: f64) -> f64 {
    (rad.to_degrees() + 180.0).rem_euclid(360.0) - 180.0
}

/// One leg's wrapped angle as line pieces, split where it wraps around (a turning leg).
fn angle_pieces(t: &Trace, k: usize) -> Vec<Vec<(f64, f64)>> {
    let mut pieces: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    let mut last: Option<f64> = None;
    for (time, a) in t.time_s.iter().zip(&t.angle_rad) {
        let d = wrap_deg(a[k]);
        if last.is_some_and(|l| (d - l).abs() > 180.0) {
            pieces.push(Vec::new());
        }
        last = Some(d);
        if let Some(p) = pieces.last_mut() {
            p.push((*time, d));
        }
    }
    pieces.retain(|p| !p.is_empty());
    pieces
}

/// The figure as an SVG document.
pub fn svg(c: &Comparison) -> Result<String, PlotError> {
    for t in [&c.open_loop, &c.reactive] {
        if t.time_s.is_empty() {
            return Err(PlotError::Empty(format!("{} on {}", t.label, c.terrain)));
        }
    }
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, SIZE).into_drawing_area();
        draw(&root, c).map_err(|message| PlotError::Draw {
            what: file_name(c),
            message,
        })?;
        root.present().map_err(|e| PlotError::Draw {
            what: file_name(c),
            message: e.to_string(),
        })?;
    }
    Ok(out)
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, c: &Comparison) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let what = match c.bench.as_str() {
        "stand" => "Table II, reactive stand from sitting",
        "pause" => "Table III, pause-and-stand after walking",
        "walk" => "Table IV, walk",
        other => other,
    };
    let seed = c.seed.map(|s| format!(", seed {s}")).unwrap_or_default();
    let title = format!(
        "hexd bench {}: {what} on {}{seed} (lockstep simulator, ground truth)",
        c.bench, c.terrain
    );
    let body = root.titled(&title, ("sans-serif", 20)).map_err(e)?;
    let (legend, body) = body.split_vertically(24);
    draw_legend(&legend, &c.leg_names).map_err(e)?;
    let panels = body.split_evenly((2, 2));
    let traces = [&c.open_loop, &c.reactive];
    let t_max = traces
        .iter()
        .filter_map(|t| t.time_s.last().copied())
        .fold(0.1f64, f64::max);
    let w_max = traces
        .iter()
        .flat_map(|t| t.leg_copper_w.iter().map(total))
        .fold(0.0f64, f64::max)
        .max(0.01)
        * 1.05;
    // Angle range: the data's, padded; a full turn when a leg went round.
    let (mut a_lo, mut a_hi) = traces
        .iter()
        .flat_map(|t| {
            t.angle_rad
                .iter()
                .flat_map(|a| a.iter().map(|x| wrap_deg(*x)))
        })
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
            (lo.min(d), hi.max(d))
        });
    let pad = ((a_hi - a_lo) * 0.1).max(2.0);
    a_lo = (a_lo - pad).max(-180.0);
    a_hi = (a_hi + pad).min(180.0);

    for (col, t) in traces.iter().enumerate() {
        // Copper loss.
        let caption = if t.note.is_empty() {
            format!("{}: copper loss", t.label)
        } else {
            format!("{}: copper loss ({})", t.label, t.note)
        };
        let mut chart = ChartBuilder::on(&panels[col])
            .caption(caption, ("sans-serif", 15))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(0.0..t_max, 0.0..w_max)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("time since the command, s")
            .y_desc("copper loss, W")
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(e)?;
        for (k, color) in LEG_COLORS.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(
                    t.time_s
                        .iter()
                        .zip(&t.leg_copper_w)
                        .map(|(x, w)| (*x, w[k])),
                    color.stroke_width(1),
                ))
                .map_err(e)?;
        }
        chart
            .draw_series(LineSeries::new(
                t.time_s
                    .iter()
                    .zip(&t.leg_copper_w)
                    .map(|(x, w)| (*x, total(w))),
                BLACK.stroke_width(2),
            ))
            .map_err(e)?;

        // Leg angles.
        let mut chart = ChartBuilder::on(&panels[2 + col])
            .caption(
                format!("{}: leg angles (true, wrapped to ±180°)", t.label),
                ("sans-serif", 15),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(0.0..t_max, a_lo..a_hi)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("time since the command, s")
            .y_desc("leg angle, °")
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(e)?;
        for (k, color) in LEG_COLORS.iter().enumerate() {
            for piece in angle_pieces(t, k) {
                chart
                    .draw_series(LineSeries::new(piece, color.stroke_width(1)))
                    .map_err(e)?;
            }
        }
    }
    Ok(())
}

/// One row under the title: each leg's colour and name, then the total's.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    leg_names: &[String],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, h) = area.dim_in_pixel();
    let y = h as i32 / 2;
    let entries: Vec<(String, ShapeStyle)> = LEG_COLORS
        .iter()
        .enumerate()
        .map(|(k, color)| {
            let name = leg_names
                .get(k)
                .cloned()
                .unwrap_or_else(|| format!("leg {k}"));
            (name, color.stroke_width(2))
        })
        .chain(std::iter::once((
            "total".to_string(),
            BLACK.stroke_width(3),
        )))
        .collect();
    let step = 130;
    let mut x = (w as i32 - step * entries.len() as i32) / 2;
    let font =
        TextStyle::from(("sans-serif", 14).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    for (name, style) in entries {
        area.draw(&PathElement::new([(x, y), (x + 22, y)], style))?;
        area.draw(&Text::new(name, (x + 28, y), font.clone()))?;
        x += step;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn trace(label: &str, loss: f64, turning: bool) -> Trace {
        let mut t = Trace::default();
        t.label = label.into();
        t.note = format!("mean {:.3} W", loss * LEG_COUNT as f64);
        for i in 0..200 {
            let time = i as f64 * 0.02;
            t.time_s.push(time);
            t.leg_copper_w.push([loss; LEG_COUNT]);
            let a = if turning { time * 2.0 * PI } else { 0.1 };
            t.angle_rad.push([a; LEG_COUNT]);
        }
        t
    }

    fn comparison(bench: &str, seed: Option<u64>) -> Comparison {
        Comparison {
            bench: bench.into(),
            terrain: "slope:19:0".into(),
            seed,
            leg_names: (0..LEG_COUNT).map(|k| format!("leg{k}")).collect(),
            open_loop: trace("open loop", 5.0, true),
            reactive: trace("reactive", 0.5, false),
        }
    }

    #[test]
    fn names_and_figure() {
        assert_eq!(
            file_name(&comparison("stand", None)),
            "stand-slope_19_0.svg"
        );
        assert_eq!(
            file_name(&comparison("walk", Some(1))),
            "walk-slope_19_0-seed1.svg"
        );
        let c = comparison("stand", None);
        let svg = svg(&c).expect("svg");
        assert!(svg.starts_with("<svg"), "{}", &svg[..40.min(svg.len())]);
        assert!(svg.trim_end().ends_with("</svg>"));
        // Both columns' captions with their notes, the legend, the axes' names.
        assert!(
            svg.contains("open loop: copper loss (mean 30.000 W)"),
            "caption"
        );
        assert!(svg.contains("reactive: copper loss (mean 3.000 W)"));
        assert!((tail_mean_w(&c.open_loop) - 30.0).abs() < 1e-9);
        for k in 0..LEG_COUNT {
            assert!(svg.contains(&format!("\nleg{k}\n")), "legend leg{k}");
        }
        assert!(svg.contains("leg angle, °"));
        // Leg 0's colour: its legend swatch, its copper-loss line in each column, its angle
        // cut at each wrap where it turns (see wrapped_angle_pieces: 5 pieces), one piece
        // where it stands still.
        let n = svg
            .split("<polyline")
            .skip(1)
            .filter(|rest| {
                rest.split("/>")
                    .next()
                    .is_some_and(|p| p.contains("stroke=\"#1F77B4\""))
            })
            .count();
        assert_eq!(n, 1 + 2 + 5 + 1);
    }

    #[test]
    fn wrapped_angle_pieces() {
        let t = trace("x", 1.0, true);
        // One turn per second for 4 s from 0°: wraps at 0.5, 1.5, 2.5 and 3.5 s.
        let pieces = angle_pieces(&t, 0);
        assert_eq!(pieces.len(), 5);
        for p in &pieces {
            assert!(p.iter().all(|(_, d)| (-180.0..180.0).contains(d)));
        }
        assert_eq!(pieces.iter().map(Vec::len).sum::<usize>(), 200);
        assert_eq!(angle_pieces(&trace("y", 1.0, false), 0).len(), 1);
    }

    #[test]
    fn an_empty_trace_is_an_error() {
        let mut c = comparison("pause", None);
        c.reactive = Trace::default();
        assert!(matches!(svg(&c), Err(PlotError::Empty(_))));
    }
}
