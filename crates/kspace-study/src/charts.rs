//! Charts as charts (plotters, drawn into an RGB buffer; the caller
//! encodes it): Fig. 5's edge joint displacement per roadmap
//! ([`fig5`]), a run's error over time ([`run_error`]), roadmap build
//! and query times against the node count ([`scaling`]) and the
//! ablation's differences ([`ablation`]). No OpenCV here.
//!
//! Text uses DejaVu Sans Mono, embedded (`assets/`, its licence beside it).

use std::sync::OnceLock;

use crate::error::{Result, StudyError};
use plotters::prelude::*;

use servo_adaptive::RunLog;

/// An RGB chart, row-major, 3 bytes a pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Chart {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// The pixels.
    pub rgb: Vec<u8>,
}

const FONT: &str = "kspace-sans";

fn font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            include_bytes!("../assets/DejaVuSansMono.ttf"),
        )
        .is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(StudyError::Chart("the embedded font did not load".into()))
    }
}

/// One line of a chart; `label: None` leaves it out of the legend.
struct Line {
    label: Option<String>,
    colour: RGBColor,
    width: u32,
    points: Vec<(f64, f64)>,
}

/// Axes' ranges (from 0) and descriptions.
struct Axes<'a> {
    x_max: f64,
    y_max: f64,
    x_desc: &'a str,
    y_desc: &'a str,
}

fn err(e: impl std::fmt::Display) -> StudyError {
    StudyError::Chart(e.to_string())
}

/// Refuses a chart smaller than 64 or larger than 8192 pixels a side.
fn check_size(width: u32, height: u32) -> Result<()> {
    if !(64..=8192).contains(&width) || !(64..=8192).contains(&height) {
        return Err(StudyError::Input(format!(
            "a chart of {width}x{height} px: each side must lie in 64..=8192"
        )));
    }
    Ok(())
}

/// Draws `lines` and the legend of the labelled ones at `legend`.
fn draw_lines<'a, X, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<X, Y>>,
    lines: Vec<Line>,
    legend: SeriesLabelPosition,
) -> Result<()>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    for line in lines {
        let style = line.colour.stroke_width(line.width);
        let drawn = chart
            .draw_series(LineSeries::new(line.points, style))
            .map_err(err)?;
        if let Some(label) = line.label {
            drawn
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
        }
    }
    chart
        .configure_series_labels()
        .position(legend)
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    Ok(())
}

/// A line chart with a caption, a mesh and a legend of the labelled lines.
fn line_chart(size: (u32, u32), title: &str, axes: &Axes<'_>, lines: Vec<Line>) -> Result<Chart> {
    font()?;
    let (width, height) = size;
    check_size(width, height)?;
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 17))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(0.0..axes.x_max, 0.0..axes.y_max)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(axes.x_desc)
            .y_desc(axes.y_desc)
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 13))
            .draw()
            .map_err(err)?;
        draw_lines(&mut chart, lines, SeriesLabelPosition::UpperRight)?;
        root.present().map_err(err)?;
    }
    Ok(Chart { width, height, rgb })
}

/// The roadmaps' colours: joint green, learned blue, image red (as in
/// the scene figures), then grey.
const COLOURS: [RGBColor; 4] = [
    RGBColor(60, 160, 60),
    RGBColor(40, 90, 210),
    RGBColor(210, 70, 40),
    RGBColor(120, 120, 120),
];

/// Fig. 5: for each roadmap, the share of its edges in each bin of true
/// joint displacement (the bins spread over `[0, max_rad)`).
///
/// # Errors
/// A size out of range, or no roadmap.
pub fn fig5(hist: &[(&str, Vec<usize>)], max_rad: f64, width: u32, height: u32) -> Result<Chart> {
    let n_bins = hist.iter().map(|(_, h)| h.len()).max().unwrap_or(0);
    if n_bins == 0 || !(max_rad.is_finite() && max_rad > 0.0) {
        return Err(StudyError::Input(
            "Fig. 5 needs at least one roadmap with bins over a positive range".into(),
        ));
    }
    let bin = max_rad / n_bins as f64;
    let mut top = 1.0f64;
    let lines = hist
        .iter()
        .enumerate()
        .map(|(k, (name, h))| {
            let total = h.iter().sum::<usize>().max(1) as f64;
            // A step line: each bin's share across its width.
            let points: Vec<(f64, f64)> = h
                .iter()
                .enumerate()
                .flat_map(|(i, &v)| {
                    let share = 100.0 * v as f64 / total;
                    [(i as f64 * bin, share), ((i + 1) as f64 * bin, share)]
                })
                .collect();
            top = points.iter().map(|p| p.1).fold(top, f64::max);
            Line {
                label: Some((*name).to_owned()),
                colour: COLOURS[k % COLOURS.len()],
                width: 2,
                points,
            }
        })
        .collect();
    line_chart(
        (width, height),
        "Fig. 5: joint displacement along roadmap edges",
        &Axes {
            x_max: max_rad,
            y_max: top * 1.1,
            x_desc: "true joint displacement of the edge, rad",
            y_desc: "share of the roadmap's edges, %",
        },
        lines,
    )
}

/// A run's keypoint error over time (all feature keypoints and the end
/// effector's) from the first waypoint on (before it, the controller
/// estimates its Jacobian from small test motions), with a grey mark where
/// each waypoint was reached.
///
/// # Errors
/// A size out of range, or a log without steps.
pub fn run_error(log: &RunLog, title: &str, width: u32, height: u32) -> Result<Chart> {
    let pts = |f: fn(&servo_adaptive::StepLog) -> f64| -> Vec<(f64, f64)> {
        log.steps
            .iter()
            .filter(|s| s.waypoint.is_some())
            .map(|s| (s.t_secs, f(s)))
            .filter(|(_, v)| v.is_finite())
            .collect()
    };
    let error = pts(|s| s.error_px);
    let ee = pts(|s| s.ee_error_px);
    let Some(t1) = log.steps.last().map(|s| s.t_secs) else {
        return Err(StudyError::Input("the run logged no steps".into()));
    };
    let top = error.iter().chain(&ee).map(|p| p.1).fold(1.0f64, f64::max) * 1.1;
    let mut lines: Vec<Line> = log
        .reached_secs
        .iter()
        .map(|&t| Line {
            label: None,
            colour: RGBColor(190, 190, 190),
            width: 1,
            points: vec![(t, 0.0), (t, top)],
        })
        .collect();
    lines.push(Line {
        label: Some("feature keypoints".into()),
        colour: COLOURS[1],
        width: 2,
        points: error,
    });
    lines.push(Line {
        label: Some("end effector".into()),
        colour: COLOURS[2],
        width: 2,
        points: ee,
    });
    line_chart(
        (width, height),
        title,
        &Axes {
            x_max: t1.max(0.1),
            y_max: top,
            x_desc: "time, s (robot clock)",
            y_desc: "error to the current waypoint, px",
        },
        lines,
    )
}

/// One roadmap size of the scale benchmark (`examples/scale.rs`).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct ScalePoint {
    /// Nodes.
    pub nodes: f64,
    /// Building the roadmap (k-nearest and landmarks), seconds.
    pub build_s: f64,
    /// Mean query that found a path, milliseconds.
    pub query_found_ms: f64,
    /// Mean query that proved no path, milliseconds.
    pub query_blocked_ms: f64,
}

/// Build and query times against the node count, both axes logarithmic,
/// all in milliseconds, with a line of slope one (time in proportion to
/// the nodes) through the first build for comparison.
///
/// # Errors
/// A size out of range, fewer than two points, or a value that is not
/// positive and finite.
pub fn scaling(points: &[ScalePoint], title: &str, width: u32, height: u32) -> Result<Chart> {
    font()?;
    if points.len() < 2 {
        return Err(StudyError::Input(
            "a scaling chart needs two sizes or more".into(),
        ));
    }
    let values = points.iter().flat_map(|p| {
        [
            p.nodes,
            p.build_s * 1e3,
            p.query_found_ms,
            p.query_blocked_ms,
        ]
    });
    if values.clone().any(|v| !(v.is_finite() && v > 0.0)) {
        return Err(StudyError::Input(
            "every node count and time must be positive".into(),
        ));
    }
    check_size(width, height)?;
    let (x_lo, x_hi) = bounds(points.iter().map(|p| p.nodes));
    let (y_lo, y_hi) = bounds(
        points
            .iter()
            .flat_map(|p| [p.build_s * 1e3, p.query_found_ms, p.query_blocked_ms]),
    );
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 17))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .margin_right(36)
            .build_cartesian_2d((x_lo..x_hi).log_scale(), (y_lo..y_hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("roadmap nodes")
            .y_desc("milliseconds")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| {
                if *v >= 1.0 {
                    format!("{v:.0}")
                } else {
                    format!("{v}")
                }
            })
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 13))
            .draw()
            .map_err(err)?;
        let first = &points[0];
        let proportional: Vec<(f64, f64)> = [x_lo, x_hi]
            .iter()
            .map(|&n| (n, first.build_s * 1e3 * n / first.nodes))
            .collect();
        let line = |label: &str, colour: RGBColor, points: Vec<(f64, f64)>| Line {
            label: Some(label.to_owned()),
            colour,
            width: 2,
            points,
        };
        let measured = [
            line(
                "build (k-nearest, landmarks)",
                COLOURS[1],
                points.iter().map(|p| (p.nodes, p.build_s * 1e3)).collect(),
            ),
            line(
                "query, path found (mean)",
                COLOURS[0],
                points.iter().map(|p| (p.nodes, p.query_found_ms)).collect(),
            ),
            line(
                "query, no path (mean)",
                COLOURS[2],
                points
                    .iter()
                    .map(|p| (p.nodes, p.query_blocked_ms))
                    .collect(),
            ),
        ];
        let reference = line("in proportion to the nodes", COLOURS[3], proportional);
        for l in &measured {
            let colour = l.colour;
            chart
                .draw_series(l.points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(err)?;
        }
        let lines = measured.into_iter().chain([reference]).collect();
        draw_lines(&mut chart, lines, SeriesLabelPosition::UpperLeft)?;
        root.present().map_err(err)?;
    }
    Ok(Chart { width, height, rgb })
}

/// The ablation ([`crate::ablation`]): for each step (x, by index, named
/// below the axis) the learned roadmap's success minus the image
/// roadmap's, percentage points, a line a group and one over all trials,
/// each point with its 95 % interval as a bar.
///
/// # Errors
/// A size out of range, or no steps.
pub fn ablation(ab: &crate::ablation::Ablation, width: u32, height: u32) -> Result<Chart> {
    font()?;
    check_size(width, height)?;
    if ab.rows.is_empty() {
        return Err(StudyError::Input("an ablation chart needs a step".into()));
    }
    let n_groups = ab.rows[0].groups.len();
    // (label, per step: (value, low, high) in pp)
    type Series = (String, Vec<(f64, f64, f64)>);
    let mut series: Vec<Series> = (0..n_groups)
        .map(|g| {
            let name = crate::ablation::group_name(ab.rows[0].groups[g].group);
            (name.to_owned(), Vec::new())
        })
        .collect();
    series.push(("all trials".into(), Vec::new()));
    for r in &ab.rows {
        let all = r
            .groups
            .iter()
            .map(|g| &g.rates)
            .chain(std::iter::once(&r.all));
        for (c, s) in all.zip(&mut series) {
            let d = c.shown_difference();
            s.1.push((100.0 * d.value, 100.0 * d.low, 100.0 * d.high));
        }
    }
    let reach = series
        .iter()
        .flat_map(|s| s.1.iter().flat_map(|p| [p.1.abs(), p.2.abs()]))
        .filter(|v| v.is_finite())
        .fold(5.0f64, f64::max)
        * 1.1;
    let names: Vec<String> = ab.rows.iter().map(|r| r.name.clone()).collect();
    let n = names.len();
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Learned minus image-space success, per step of the ablation",
                (FONT, 17),
            )
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(52)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), -reach..reach)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_labels(n)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    names.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc("learned - image success, percentage points")
            .label_style((FONT, 11))
            .axis_desc_style((FONT, 13))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                [(-0.5, 0.0), (n as f64 - 0.5, 0.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(err)?;
        let mut lines = Vec::new();
        for (k, (label, points)) in series.iter().enumerate() {
            // The pooled line in black, the groups in the roadmaps' colours.
            let colour = if k + 1 == series.len() {
                BLACK
            } else {
                COLOURS[k % COLOURS.len()]
            };
            // Side by side within a step, so the bars do not hide each other.
            let shift = (k as f64 - (series.len() - 1) as f64 / 2.0) * 0.08;
            // (x, (value, low, high)) of the steps with a difference.
            let drawn: Vec<(f64, (f64, f64, f64))> = points
                .iter()
                .enumerate()
                .filter(|(_, p)| p.0.is_finite())
                .map(|(i, &p)| (i as f64 + shift, p))
                .collect();
            chart
                .draw_series(
                    drawn
                        .iter()
                        .map(|&(x, p)| PathElement::new(vec![(x, p.1), (x, p.2)], colour)),
                )
                .map_err(err)?;
            chart
                .draw_series(
                    drawn
                        .iter()
                        .map(|&(x, p)| Circle::new((x, p.0), 3, colour.filled())),
                )
                .map_err(err)?;
            lines.push(Line {
                label: Some(label.clone()),
                colour,
                width: if label == "all trials" { 2 } else { 1 },
                points: drawn.iter().map(|&(x, p)| (x, p.0)).collect(),
            });
        }
        draw_lines(&mut chart, lines, SeriesLabelPosition::LowerLeft)?;
        root.present().map_err(err)?;
    }
    Ok(Chart { width, height, rgb })
}

/// A log axis's range: the values' decades, widened to whole ones.
fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    (
        10f64.powf(lo.log10().floor()),
        10f64.powf(hi.log10().ceil()),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// How many pixels of `chart` are close to `c`.
    fn count(chart: &Chart, c: RGBColor) -> usize {
        chart
            .rgb
            .chunks_exact(3)
            .filter(|p| {
                (i32::from(p[0]) - i32::from(c.0)).abs()
                    + (i32::from(p[1]) - i32::from(c.1)).abs()
                    + (i32::from(p[2]) - i32::from(c.2)).abs()
                    < 30
            })
            .count()
    }

    #[test]
    fn fig5_draws_one_line_per_roadmap() {
        let hist = vec![("joint", vec![5, 20, 3]), ("learned", vec![1, 2, 30])];
        let c = fig5(&hist, 1.5, 480, 320).expect("draws");
        assert_eq!(c.rgb.len(), 480 * 320 * 3);
        assert!(count(&c, COLOURS[0]) > 100, "the joint roadmap's line");
        assert!(count(&c, COLOURS[1]) > 100, "the learned roadmap's line");
        assert_eq!(count(&c, COLOURS[2]), 0, "no third roadmap");
        assert!(fig5(&[], 1.5, 480, 320).is_err());
        assert!(fig5(&hist, 1.5, 10, 320).is_err());
    }

    #[test]
    fn run_error_needs_steps() {
        assert!(run_error(&RunLog::default(), "t", 480, 320).is_err());
    }

    #[test]
    fn scaling_draws_each_series_and_refuses_nonsense() {
        let p = |n: f64, b: f64, f: f64, q: f64| ScalePoint {
            nodes: n,
            build_s: b,
            query_found_ms: f,
            query_blocked_ms: q,
        };
        let pts = [
            p(3e3, 0.05, 0.45, 2.5),
            p(3e4, 0.5, 3.1, 38.0),
            p(3e5, 7.0, 128.0, 510.0),
        ];
        let chart = scaling(&pts, "scale", 720, 420).expect("draws");
        assert_eq!((chart.width, chart.height), (720, 420));
        for c in [COLOURS[0], COLOURS[1], COLOURS[2]] {
            assert!(count(&chart, c) > 100, "{c:?} is missing");
        }
        assert!(scaling(&pts[..1], "one", 720, 420).is_err());
        assert!(scaling(&[pts[0].clone(), p(0.0, 1.0, 1.0, 1.0)], "zero", 720, 420).is_err());
        assert!(
            scaling(
                &[pts[0].clone(), p(1e4, f64::NAN, 1.0, 1.0)],
                "nan",
                720,
                420
            )
            .is_err()
        );
    }
}
