//! Charts as charts (plotters, drawn into an RGB buffer; the caller
//! encodes it): Fig. 5's edge joint displacement per roadmap
//! ([`fig5`]) and a run's error over time ([`run_error`]). No OpenCV here.
//!
//! Text uses DejaVu Sans Mono, embedded (`assets/`, its licence beside it).

use std::sync::OnceLock;

use anyhow::{Result, anyhow};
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
        Err(anyhow!("the embedded chart font did not load"))
    }
}

fn draw(
    width: u32,
    height: u32,
    f: impl FnOnce(DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<()>,
) -> Result<Chart> {
    font()?;
    if !(64..=8192).contains(&width) || !(64..=8192).contains(&height) {
        return Err(anyhow!(
            "a chart of {width}x{height} px: each side must lie in 64..=8192"
        ));
    }
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        f(root.clone())?;
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    Ok(Chart { width, height, rgb })
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("drawing the chart: {e}")
}

/// The roadmaps' colours: joint green, learned blue, image red (as in
/// the scene figures).
const COLOURS: [RGBColor; 4] = [
    RGBColor(60, 160, 60),
    RGBColor(40, 90, 210),
    RGBColor(210, 70, 40),
    RGBColor(120, 120, 120),
];

/// Fig. 5: for each roadmap, the share of its edges in each bin of true
/// joint displacement (`bins` over `[0, max_rad)`).
///
/// # Errors
/// A size out of range, or no roadmap.
pub fn fig5(hist: &[(&str, Vec<usize>)], max_rad: f64, width: u32, height: u32) -> Result<Chart> {
    let n_bins = hist.iter().map(|(_, h)| h.len()).max().unwrap_or(0);
    if n_bins == 0 || !(max_rad.is_finite() && max_rad > 0.0) {
        return Err(anyhow!(
            "Fig. 5 needs at least one roadmap with bins over a positive range"
        ));
    }
    let shares: Vec<(&str, Vec<f64>)> = hist
        .iter()
        .map(|(name, h)| {
            let total = h.iter().sum::<usize>().max(1) as f64;
            (*name, h.iter().map(|&v| 100.0 * v as f64 / total).collect())
        })
        .collect();
    let top = shares
        .iter()
        .flat_map(|(_, s)| s.iter().copied())
        .fold(1.0f64, f64::max)
        * 1.1;
    let bin = max_rad / n_bins as f64;
    draw(width, height, |root| {
        let mut chart = ChartBuilder::on(&root)
            .caption("Fig. 5: joint displacement along roadmap edges", (FONT, 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0.0..max_rad, 0.0..top)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("true joint displacement of the edge, rad")
            .y_desc("share of the roadmap's edges, %")
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 13))
            .draw()
            .map_err(err)?;
        for (k, (name, s)) in shares.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            // A step line: each bin's share across its width.
            let steps = s
                .iter()
                .enumerate()
                .flat_map(|(i, &v)| [(i as f64 * bin, v), ((i + 1) as f64 * bin, v)]);
            chart
                .draw_series(LineSeries::new(steps, colour.stroke_width(2)))
                .map_err(err)?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        Ok(())
    })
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
        return Err(anyhow!("the run logged no steps"));
    };
    let t1 = t1.max(0.1);
    let top = error.iter().chain(&ee).map(|p| p.1).fold(1.0f64, f64::max) * 1.1;
    draw(width, height, |root| {
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 16))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(0.0..t1, 0.0..top)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time, s (robot clock)")
            .y_desc("error to the current waypoint, px")
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 13))
            .draw()
            .map_err(err)?;
        for &t in &log.reached_secs {
            chart
                .draw_series(LineSeries::new([(t, 0.0), (t, top)], COLOURS[3].mix(0.5)))
                .map_err(err)?;
        }
        chart
            .draw_series(LineSeries::new(error, COLOURS[1].stroke_width(2)))
            .map_err(err)?
            .label("feature keypoints")
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], COLOURS[1].stroke_width(2))
            });
        chart
            .draw_series(LineSeries::new(ee, COLOURS[2].stroke_width(2)))
            .map_err(err)?
            .label("end effector")
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], COLOURS[2].stroke_width(2))
            });
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        Ok(())
    })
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
}
