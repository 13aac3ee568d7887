//! [`DatasetSummary`]: the one-screen description of a dataset.

use std::fmt;

use serde::Serialize;

use crate::Dataset;

/// Side of the image cells used to measure coverage, pixels.
const CELL_PX: f64 = 20.0;

/// The most cells along either side of the coverage grid: a camera-less
/// dataset whose keypoints spread over a million pixels gets larger cells,
/// not a grid of 10^10.
const MAX_CELLS_PER_SIDE: usize = 1024;

/// Square cells laid over a rectangle of the image plane.
struct Grid {
    origin: [f64; 2],
    cell_px: f64,
    n: [usize; 2],
}

impl Grid {
    /// Cells of [`CELL_PX`] over `lo..hi`, larger where that would exceed
    /// [`MAX_CELLS_PER_SIDE`]. `lo` and `hi` are finite (image states are).
    fn over(lo: [f64; 2], hi: [f64; 2]) -> Self {
        let extent = f64::max(hi[0] - lo[0], hi[1] - lo[1]).max(1.0);
        let cell_px = CELL_PX.max(extent / MAX_CELLS_PER_SIDE as f64);
        let side =
            |a: usize| (((hi[a] - lo[a]) / cell_px).ceil() as usize).clamp(1, MAX_CELLS_PER_SIDE);
        Self {
            origin: lo,
            cell_px,
            n: [side(0), side(1)],
        }
    }

    /// The cell holding `p`; points outside fall in the nearest edge cell.
    fn cell(&self, p: [f64; 2]) -> usize {
        let index = |a: usize| {
            (((p[a] - self.origin[a]) / self.cell_px).floor().max(0.0) as usize).min(self.n[a] - 1)
        };
        index(1) * self.n[0] + index(0)
    }
}

/// Where one keypoint went over the dataset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KeypointCoverage {
    /// The keypoint's name (or its index).
    pub name: String,
    /// Smallest x and y seen, pixels.
    pub min_px: [f64; 2],
    /// Largest x and y seen, pixels.
    pub max_px: [f64; 2],
    /// Fraction of the coverage grid's cells it visited (20x20-pixel cells
    /// over the image; over the keypoints' bounding box when the camera is
    /// unknown, larger cells where that box is wider than 1024 of them).
    pub cells_visited: f64,
}

/// Counts and coverage of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetSummary {
    /// Frames kept.
    pub n_frames: usize,
    /// Contiguous runs.
    pub n_runs: usize,
    /// Roadmap nodes.
    pub n_nodes: usize,
    /// Keypoints per state.
    pub n_keypoints: usize,
    /// Whether velocities (and so training pairs) exist.
    pub has_velocities: bool,
    /// Whether ground-truth joint angles exist (benchmarks).
    pub has_joints: bool,
    /// Content checksum.
    pub checksum: u64,
    /// Per-keypoint coverage.
    pub coverage: Vec<KeypointCoverage>,
    /// The training labels' error, where the joint angles were recorded
    /// too ([`LabelNoise::of`]).
    pub label_noise: Option<LabelNoise>,
}

/// How far the commanded motion between consecutive frames (what training
/// labels use) is from the executed one (what the recorded joint angles
/// show), per moving joint: the label noise a lagging, rate-limited,
/// drifting arm puts into a dataset. The authors record both too.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelNoise {
    /// Consecutive pairs measured.
    pub pairs: usize,
    /// RMS of commanded minus executed displacement per frame period, rad.
    pub rms_rad: Vec<f64>,
    /// RMS of the executed displacement per frame period, rad.
    pub executed_rms_rad: Vec<f64>,
}

impl LabelNoise {
    /// Over every pair of consecutive frames of one run that has the
    /// commanded velocities and both frames' joint angles; `None` when no
    /// pair has.
    pub fn of(ds: &Dataset) -> Option<Self> {
        let meta = ds.meta();
        let frames = ds.frames();
        let n = meta.moving_joints.len();
        let (mut err, mut exec, mut pairs) = (vec![0.0; n], vec![0.0; n], 0_usize);
        for w in frames.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            if a.run != b.run || b.step != a.step + 1 {
                continue;
            }
            let (Some(v), Some(_), Some(_)) = (&a.velocities_rad_s, &a.joints_rad, &b.joints_rad)
            else {
                continue;
            };
            // Joint angles without one of the moving joints: none to compare.
            let moved = crate::pairs::executed_displacement(a, b, &meta.moving_joints)?;
            for (k, executed) in moved.into_iter().enumerate() {
                let commanded = v.as_slice()[k] * meta.frame_period_secs;
                err[k] += (commanded - executed).powi(2);
                exec[k] += executed.powi(2);
            }
            pairs += 1;
        }
        (pairs > 0).then(|| {
            let rms = |v: Vec<f64>| v.into_iter().map(|s| (s / pairs as f64).sqrt()).collect();
            Self {
                pairs,
                rms_rad: rms(err),
                executed_rms_rad: rms(exec),
            }
        })
    }
}

impl DatasetSummary {
    /// Summarises a dataset. Coverage cells are laid over the camera's image
    /// when known, else over the keypoints' bounding box.
    pub fn of(ds: &Dataset) -> Self {
        let meta = ds.meta();
        let frames = ds.frames();
        let grid = match &meta.camera {
            Some(c) => Grid::over(
                [0.0, 0.0],
                [
                    f64::from(c.intrinsics().width),
                    f64::from(c.intrinsics().height),
                ],
            ),
            None => {
                let mut lo = [f64::INFINITY; 2];
                let mut hi = [f64::NEG_INFINITY; 2];
                for p in frames.iter().flat_map(|f| f.keypoints.points()) {
                    for a in 0..2 {
                        lo[a] = lo[a].min(p[a]);
                        hi[a] = hi[a].max(p[a]);
                    }
                }
                if lo[0].is_finite() {
                    Grid::over(lo, [hi[0] + 1.0, hi[1] + 1.0])
                } else {
                    Grid::over([0.0, 0.0], [1.0, 1.0])
                }
            }
        };
        let coverage = (0..meta.n_keypoints)
            .map(|k| {
                let mut min = [f64::INFINITY; 2];
                let mut max = [f64::NEG_INFINITY; 2];
                let mut cells = vec![false; grid.n[0] * grid.n[1]];
                for f in frames {
                    let p = f.keypoints.point(k);
                    for a in 0..2 {
                        min[a] = min[a].min(p[a]);
                        max[a] = max[a].max(p[a]);
                    }
                    cells[grid.cell(p)] = true;
                }
                KeypointCoverage {
                    name: meta
                        .keypoints
                        .get(k)
                        .map_or_else(|| format!("kp{k}"), |s| s.name.clone()),
                    min_px: min,
                    max_px: max,
                    cells_visited: cells.iter().filter(|c| **c).count() as f64 / cells.len() as f64,
                }
            })
            .collect();
        let mut runs: Vec<u32> = frames.iter().map(|f| f.run).collect();
        runs.dedup();
        Self {
            n_frames: frames.len(),
            n_runs: runs.len(),
            n_nodes: ds.node_frames().len(),
            n_keypoints: meta.n_keypoints,
            has_velocities: frames.iter().any(|f| f.velocities_rad_s.is_some()),
            has_joints: frames.iter().any(|f| f.joints_rad.is_some()),
            checksum: ds.checksum(),
            coverage,
            label_noise: LabelNoise::of(ds),
        }
    }
}

impl fmt::Display for DatasetSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "frames {}  runs {}  roadmap nodes {}  keypoints {}  checksum {:016x}",
            self.n_frames, self.n_runs, self.n_nodes, self.n_keypoints, self.checksum
        )?;
        writeln!(
            f,
            "velocities: {}  joint angles (benchmark only): {}",
            if self.has_velocities { "yes" } else { "no" },
            if self.has_joints { "yes" } else { "no" }
        )?;
        if let Some(n) = &self.label_noise {
            let list = |v: &[f64]| {
                v.iter()
                    .map(|x| format!("{:.2}", 1e3 * x))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            writeln!(
                f,
                "label noise, commanded - executed per frame (RMS over {} pairs): {} mrad (executed steps: {} mrad)",
                n.pairs,
                list(&n.rms_rad),
                list(&n.executed_rms_rad)
            )?;
        }
        writeln!(
            f,
            "{:<12} {:>17} {:>17} {:>8}",
            "keypoint", "x range (px)", "y range (px)", "cells"
        )?;
        for c in &self.coverage {
            writeln!(
                f,
                "{:<12} {:>7.1} .. {:>6.1} {:>7.1} .. {:>6.1} {:>7.1}%",
                c.name,
                c.min_px[0],
                c.max_px[0],
                c.min_px[1],
                c.max_px[1],
                100.0 * c.cells_visited
            )?;
        }
        Ok(())
    }
}
