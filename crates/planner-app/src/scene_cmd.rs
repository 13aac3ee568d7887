//! `planner-app scene detect`: obstacles from a camera frame, as a scene.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use collision_polygon::{DetectConfig, Scene, obstacles_from_difference};
use kspace_types::KeypointDetector;

#[derive(Debug, Subcommand)]
pub enum SceneCommand {
    /// Compare a frame with obstacles against a frame of the empty scene
    /// and write what appeared as a scene (convex polygons, pixels).
    Detect(DetectArgs),
}

#[derive(Debug, Args)]
pub struct DetectArgs {
    /// The frame with the obstacles.
    #[arg(long)]
    pub frame: PathBuf,
    /// A frame of the same view without them.
    #[arg(long)]
    pub empty: PathBuf,
    /// The scene JSON to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Safety margin of the scene, pixels.
    #[arg(long, default_value_t = 10.0)]
    pub margin: f64,
    /// A pixel changed when its R + G + B differences exceed this.
    #[arg(long, default_value_t = 60)]
    pub threshold: u32,
    /// Smallest obstacle, pixels.
    #[arg(long, default_value_t = 150)]
    pub min_area: usize,
    /// Find the arm in the frame with this keypoint detector and ignore a
    /// band around it (when the arm moved between the two frames).
    #[arg(long)]
    pub detector: Option<PathBuf>,
    /// Keypoints the detector reports.
    #[arg(long, default_value_t = 9, value_parser = crate::common::parse_keypoints)]
    pub keypoints: usize,
    /// Draw what was found over the frame.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

pub fn run(c: SceneCommand) -> Result<()> {
    match c {
        SceneCommand::Detect(a) => detect(&a),
    }
}

fn detect(a: &DetectArgs) -> Result<()> {
    crate::common::refuse_overwriting_inputs(
        &[Some(&a.frame), Some(&a.empty), a.detector.as_deref()],
        &[Some(&a.out), a.png.as_deref()],
    )?;
    if !(a.margin.is_finite() && (0.0..=1000.0).contains(&a.margin)) {
        bail!("--margin {} must lie in 0..=1000", a.margin);
    }
    let frame = hal_panda::load_image(&a.frame)?;
    let empty = hal_panda::load_image(&a.empty)?;
    if [frame.width(), frame.height()] != [empty.width(), empty.height()] {
        bail!(
            "{} is {}x{}, {} is {}x{}",
            a.frame.display(),
            frame.width(),
            frame.height(),
            a.empty.display(),
            empty.width(),
            empty.height()
        );
    }
    let chain: Option<Vec<[f64; 2]>> = match &a.detector {
        Some(m) => {
            let mut d =
                crate::devices::open_detector(m, a.keypoints, [frame.width(), frame.height()])?;
            let found = d
                .detect(&frame)
                .map_err(|e| anyhow::anyhow!("keypoint detector: {e}"))?;
            Some(
                found
                    .into_iter()
                    .flatten()
                    .filter(|d| d.confidence >= 0.5)
                    .map(|d| d.px)
                    .collect(),
            )
        }
        None => None,
    };
    let cfg = DetectConfig {
        threshold: a.threshold,
        min_area_px: a.min_area,
        ..DetectConfig::default()
    };
    let obstacles = obstacles_from_difference(
        frame.rgb(),
        empty.rgb(),
        frame.width(),
        frame.height(),
        chain.as_deref(),
        &cfg,
    )?;
    let scene = Scene {
        image_size: [frame.width(), frame.height()],
        safety_margin_px: a.margin,
        obstacles,
    };
    scene.validate()?;
    kspace_types::container::write_atomic(&a.out, serde_json::to_string_pretty(&scene)?.as_bytes())
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    outln!(
        "found {} obstacles; wrote {}",
        scene.obstacles.len(),
        a.out.display()
    );
    if let Some(p) = &a.png {
        let mut c = crate::draw::Canvas::from_frame(&frame)?;
        c.scene(&scene)?;
        c.label(&format!("{} obstacles detected", scene.obstacles.len()), 0)?;
        c.save(p)?;
        outln!("wrote {}", p.display());
    }
    Ok(())
}
