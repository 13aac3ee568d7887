//! Obstacles from images: what changed between a frame of the empty scene
//! and a frame with the obstacles in it, as convex polygons.
//!
//! [`obstacles_from_difference`]: pixels whose colour moved by more than
//! a threshold (the sum over R, G, B), minus a band around the arm's
//! keypoint chain (the arm may have moved between the two frames), grouped
//! into 8-connected regions; each region larger than a minimum area
//! becomes the convex hull of its pixels (conservative for planning: a
//! hull never leaves out a pixel of the object it saw).

use crate::geometry::{self, P2};
use crate::{Obstacle, Shape};

/// Tuning of [`obstacles_from_difference`].
#[derive(Debug, Clone, PartialEq)]
pub struct DetectConfig {
    /// A pixel changed when |R| + |G| + |B| differences exceed this.
    pub threshold: u32,
    /// Regions smaller than this many pixels are noise.
    pub min_area_px: usize,
    /// Pixels closer than this to the arm's keypoint chain are ignored.
    pub arm_band_px: f64,
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            threshold: 60,
            min_area_px: 150,
            arm_band_px: 30.0,
        }
    }
}

/// Why images could not be compared.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("obstacle detection: {0}")]
pub struct DetectError(String);

/// The median of frame / empty brightness over pixels bright enough to
/// tell (1 when none are).
fn median_ratio(frame: &[u8], empty: &[u8]) -> f64 {
    const BINS: usize = 1000;
    let mut hist = [0usize; BINS];
    let mut n = 0;
    for (a, b) in frame.chunks_exact(3).zip(empty.chunks_exact(3)) {
        let sa: u32 = a.iter().map(|&v| u32::from(v)).sum();
        let sb: u32 = b.iter().map(|&v| u32::from(v)).sum();
        if sb < 60 {
            continue;
        }
        let r = f64::from(sa) / f64::from(sb);
        // Ratios 0.5 .. 1.5 in BINS bins; the rest clamp to the ends.
        let bin = (((r - 0.5) * BINS as f64) as i64).clamp(0, BINS as i64 - 1) as usize;
        hist[bin] += 1;
        n += 1;
    }
    if n == 0 {
        return 1.0;
    }
    let mut acc = 0;
    for (i, c) in hist.iter().enumerate() {
        acc += c;
        if acc * 2 >= n {
            return 0.5 + (i as f64 + 0.5) / BINS as f64;
        }
    }
    1.0
}

fn dist_to_segment(p: P2, a: P2, b: P2) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// Obstacles in `frame` that are not in `empty` (both packed RGB of
/// `width` x `height`), ignoring the band around `arm_chain` (the arm's
/// keypoints in order, when known).
///
/// # Errors
/// Buffers that do not match the size.
pub fn obstacles_from_difference(
    frame: &[u8],
    empty: &[u8],
    width: u32,
    height: u32,
    arm_chain: Option<&[P2]>,
    cfg: &DetectConfig,
) -> Result<Vec<Obstacle>, DetectError> {
    let (w, h) = (width as usize, height as usize);
    let n = w * h;
    if w == 0 || h == 0 || frame.len() != n * 3 || empty.len() != n * 3 {
        return Err(DetectError(format!(
            "{width}x{height} RGB needs {} bytes; got {} and {}",
            n * 3,
            frame.len(),
            empty.len()
        )));
    }
    // The two frames' exposure may differ: scale the empty frame by the
    // median brightness ratio (robust to the obstacles themselves).
    let gain = median_ratio(frame, empty);
    let mut mask: Vec<bool> = frame
        .chunks_exact(3)
        .zip(empty.chunks_exact(3))
        .map(|(a, b)| {
            let d: f64 = a
                .iter()
                .zip(b)
                .map(|(x, y)| (f64::from(*x) - gain * f64::from(*y)).abs())
                .sum();
            d > f64::from(cfg.threshold)
        })
        .collect();
    if let Some(chain) = arm_chain.filter(|c| !c.is_empty()) {
        let r = cfg.arm_band_px;
        for (i, m) in mask.iter_mut().enumerate() {
            if !*m {
                continue;
            }
            let p = [(i % w) as f64 + 0.5, (i / w) as f64 + 0.5];
            let near = if chain.len() == 1 {
                (p[0] - chain[0][0]).hypot(p[1] - chain[0][1]) < r
            } else {
                chain.windows(2).any(|s| dist_to_segment(p, s[0], s[1]) < r)
            };
            if near {
                *m = false;
            }
        }
    }
    // 8-connected regions, each as per-row extents.
    let mut seen = vec![false; n];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..n {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut area = 0usize;
        let mut rows: std::collections::BTreeMap<usize, (usize, usize)> = Default::default();
        while let Some(i) = stack.pop() {
            area += 1;
            let (x, y) = (i % w, i / w);
            let e = rows.entry(y).or_insert((x, x));
            e.0 = e.0.min(x);
            e.1 = e.1.max(x);
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if mask[j] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        if area < cfg.min_area_px {
            continue;
        }
        let mut corners = Vec::with_capacity(rows.len() * 4);
        for (&y, &(x0, x1)) in &rows {
            let (y0, y1) = (y as f64, y as f64 + 1.0);
            corners.extend([
                [x0 as f64, y0],
                [x0 as f64, y1],
                [x1 as f64 + 1.0, y0],
                [x1 as f64 + 1.0, y1],
            ]);
        }
        let hull = geometry::convex_hull(&corners);
        if hull.len() >= 3 {
            out.push(Obstacle {
                shape: Shape::Polygon { points: hull },
                margin_px: None,
                name: Some(format!("detected {}", out.len())),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blank(w: usize, h: usize) -> Vec<u8> {
        vec![100; w * h * 3]
    }

    fn paint(img: &mut [u8], w: usize, x0: usize, y0: usize, x1: usize, y1: usize) {
        for y in y0..y1 {
            for x in x0..x1 {
                img[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&[220, 30, 30]);
            }
        }
    }

    #[test]
    fn a_painted_rectangle_becomes_its_polygon() {
        let (w, h) = (80, 60);
        let empty = blank(w, h);
        let mut frame = empty.clone();
        paint(&mut frame, w, 10, 20, 40, 45);
        paint(&mut frame, w, 60, 5, 62, 7); // 4 px: noise
        let obs = obstacles_from_difference(&frame, &empty, 80, 60, None, &DetectConfig::default())
            .unwrap();
        assert_eq!(obs.len(), 1);
        let Shape::Polygon { points } = &obs[0].shape else {
            panic!("a polygon")
        };
        let xs: Vec<f64> = points.iter().map(|p| p[0]).collect();
        let ys: Vec<f64> = points.iter().map(|p| p[1]).collect();
        assert_eq!(xs.iter().copied().fold(f64::MAX, f64::min), 10.0);
        assert_eq!(xs.iter().copied().fold(f64::MIN, f64::max), 40.0);
        assert_eq!(ys.iter().copied().fold(f64::MAX, f64::min), 20.0);
        assert_eq!(ys.iter().copied().fold(f64::MIN, f64::max), 45.0);
    }

    #[test]
    fn the_arm_band_is_ignored_and_bad_sizes_refused() {
        let (w, h) = (80, 60);
        let empty = blank(w, h);
        let mut frame = empty.clone();
        paint(&mut frame, w, 10, 20, 40, 45);
        let chain = [[0.0, 30.0], [80.0, 30.0]];
        let cfg = DetectConfig {
            arm_band_px: 40.0,
            ..DetectConfig::default()
        };
        let obs = obstacles_from_difference(&frame, &empty, 80, 60, Some(&chain), &cfg).unwrap();
        assert!(obs.is_empty());
        assert!(obstacles_from_difference(&frame, &empty[1..], 80, 60, None, &cfg).is_err());
    }
}
