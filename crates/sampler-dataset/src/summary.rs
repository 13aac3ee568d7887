//! [`DatasetSummary`]: the one-screen description of a dataset.

use std::fmt;

use serde::Serialize;

use crate::Dataset;

/// Side of the image cells used to measure coverage, pixels.
const CELL_PX: f64 = 20.0;

/// Where one keypoint went over the dataset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KeypointCoverage {
    /// The keypoint's name (or its index).
    pub name: String,
    /// Smallest x and y seen, pixels.
    pub min_px: [f64; 2],
    /// Largest x and y seen, pixels.
    pub max_px: [f64; 2],
    /// Fraction of the image's 20x20-pixel cells it visited.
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
}

impl DatasetSummary {
    /// Summarises a dataset. Coverage cells are laid over the camera's image
    /// when known, else over the keypoints' bounding box.
    pub fn of(ds: &Dataset) -> Self {
        let meta = ds.meta();
        let frames = ds.frames();
        let (w, h) = match &meta.camera {
            Some(c) => (
                f64::from(c.intrinsics().width),
                f64::from(c.intrinsics().height),
            ),
            None => frames
                .iter()
                .flat_map(|f| f.keypoints.points())
                .fold((1.0, 1.0), |(w, h), p| {
                    (f64::max(w, p[0] + 1.0), f64::max(h, p[1] + 1.0))
                }),
        };
        let (nx, ny) = ((w / CELL_PX).ceil() as usize, (h / CELL_PX).ceil() as usize);
        let coverage = (0..meta.n_keypoints)
            .map(|k| {
                let mut min = [f64::INFINITY; 2];
                let mut max = [f64::NEG_INFINITY; 2];
                let mut cells = vec![false; nx * ny];
                for f in frames {
                    let p = f.keypoints.point(k);
                    for a in 0..2 {
                        min[a] = min[a].min(p[a]);
                        max[a] = max[a].max(p[a]);
                    }
                    let cx = ((p[0] / CELL_PX).floor().max(0.0) as usize).min(nx - 1);
                    let cy = ((p[1] / CELL_PX).floor().max(0.0) as usize).min(ny - 1);
                    cells[cy * nx + cx] = true;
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
