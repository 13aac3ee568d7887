//! `planner-app detector ...`: auto-labelled images from the rendered
//! simulator, training the keypoint detector, running it on images.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use hal_panda::render::{LabelConfig, Labelled, RenderConfig, labelled_frames};
use hal_panda::{SimConfig, default_keypoints, sweep_ranges};
use kspace_types::KeypointDetector;
use metric_learned::{DetectorTrainConfig, train_detector};

use crate::common::bar;

#[derive(Debug, Subcommand)]
pub enum DetectorCommand {
    /// Render the simulated arm at random poses (with occluding boxes) and
    /// write the images with their keypoint labels from the kinematics.
    Data(DataArgs),
    /// Train the heatmap detector on labelled images; writes MODEL.pt
    /// (TorchScript, docs/detector.md) and MODEL.report.json.
    Train(TrainArgs),
    /// Run a detector on images and print (or write) what it finds.
    Detect(DetectArgs),
    /// Convert KPDataGenerator's labelled images (per-image keypoint JSON
    /// beside the images) into the layout `detector train` reads.
    ImportKpdg(ImportArgs),
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The KPDataGenerator folder.
    pub src: PathBuf,
    /// Output folder (labels.json and images/).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct DataArgs {
    /// Output folder (labels.json and images/).
    #[arg(long)]
    pub out: PathBuf,
    /// Images to render.
    #[arg(long, default_value_t = 1200)]
    pub frames: usize,
    /// Chance that an image gets occluding boxes.
    #[arg(long, default_value_t = 0.3)]
    pub occluders: f64,
    /// Seed of poses, occluders, light and noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// A labelled folder (from `detector data`, or the same layout).
    #[arg(long)]
    pub data: PathBuf,
    /// The TorchScript file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Passes over the images.
    #[arg(long, default_value_t = 12)]
    pub epochs: usize,
    /// Images per step.
    #[arg(long, default_value_t = 8)]
    pub batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f64,
    /// Seed of the split, order and initial weights.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// libtorch threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Args)]
pub struct DetectArgs {
    /// The TorchScript detector.
    #[arg(long)]
    pub model: PathBuf,
    /// Images (PNG, JPEG...).
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Keypoints the model reports.
    #[arg(long, default_value_t = 9)]
    pub keypoints: usize,
    /// Write the detections as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(c: DetectorCommand) -> Result<()> {
    match c {
        DetectorCommand::Data(a) => data(&a),
        DetectorCommand::Train(a) => train(&a),
        DetectorCommand::Detect(a) => detect(&a),
        DetectorCommand::ImportKpdg(a) => import_kpdg(&a),
    }
}

fn import_kpdg(a: &ImportArgs) -> Result<()> {
    let r = hal_panda::labels::import_kpdg(&a.src, &a.out)?;
    println!(
        "wrote {}: {} images, {} keypoints each, {} labels hidden (visibility 0)",
        r.index.display(),
        r.images,
        r.keypoints,
        r.hidden
    );
    Ok(())
}

fn data(a: &DataArgs) -> Result<()> {
    if a.frames == 0 || a.frames > 1_000_000 {
        bail!("--frames {} must lie in 1..=1000000", a.frames);
    }
    if !(0.0..=1.0).contains(&a.occluders) {
        bail!("--occluders {} must lie in 0..1", a.occluders);
    }
    let sim = SimConfig::default();
    let cfg = LabelConfig {
        n_frames: a.frames,
        ranges_rad: sweep_ranges(&sim.moving_joints),
        occluder_prob: a.occluders,
        visibility_tolerance_m: 0.2,
        seed: a.seed,
    };
    let pb = bar(a.frames as u64, "rendering");
    let t = std::time::Instant::now();
    let items = labelled_frames(&sim, &RenderConfig::default(), &cfg, |d, _| {
        pb.set_position(d as u64);
    })?;
    pb.finish_and_clear();
    let names: Vec<String> = default_keypoints().iter().map(|k| k.name.clone()).collect();
    let index = hal_panda::labels::write_labelled(&a.out, &items, &names)?;
    let hidden: usize = items
        .iter()
        .map(|i| i.keypoints.iter().filter(|k| k.is_none()).count())
        .sum();
    println!(
        "rendered {} labelled images in {:.1} s ({hidden} of {} keypoints hidden)",
        items.len(),
        t.elapsed().as_secs_f64(),
        items.len() * names.len()
    );
    println!("wrote {}", index.display());
    Ok(())
}

fn train(a: &TrainArgs) -> Result<()> {
    if let Some(t) = a.threads {
        metric_learned::set_threads(t);
    }
    let (items, names) = hal_panda::labels::read_labelled(&a.data)?;
    let images: Vec<(kspace_types::Frame, Vec<Option<[f64; 2]>>)> = items
        .into_iter()
        .map(|Labelled { frame, keypoints }| (frame, keypoints))
        .collect();
    println!(
        "training a {}-keypoint detector on {} images from {}",
        names.len(),
        images.len(),
        a.data.display()
    );
    let cfg = DetectorTrainConfig {
        epochs: a.epochs,
        batch_size: a.batch_size,
        learning_rate: a.lr,
        seed: a.seed,
        ..DetectorTrainConfig::default()
    };
    let pb = bar(a.epochs as u64, "training");
    let report = train_detector(&images, names.len(), &cfg, &a.out, |e, loss| {
        pb.set_position(e as u64);
        pb.set_message(format!("loss {loss:.4}"));
    })?;
    pb.finish_and_clear();
    println!(
        "trained in {:.0} s; held-out ({} images): median error {:.2} px, 95th percentile {:.2} px, {:.1} % of visible keypoints found, {:.1} % of hidden ones reported; {:.1} ms a frame",
        report.train_secs,
        report.n_val,
        report.median_px,
        report.p95_px,
        report.found_pct,
        report.false_found_pct,
        report.ms_per_frame
    );
    let fmt = |v: &[f64], unit: &str| {
        v.iter()
            .zip(&names)
            .map(|(x, n)| format!("{n} {x:.1}{unit}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "found per keypoint: {}",
        fmt(&report.found_pct_per_keypoint, " %")
    );
    println!(
        "median error per keypoint: {}",
        fmt(&report.median_px_per_keypoint, " px")
    );
    let card = a.out.with_extension("report.json");
    kspace_types::container::write_atomic(&card, serde_json::to_string_pretty(&report)?.as_bytes())
        .with_context(|| format!("cannot write {}", card.display()))?;
    println!("wrote {} and {}", a.out.display(), card.display());
    Ok(())
}

fn detect(a: &DetectArgs) -> Result<()> {
    let mut out = Vec::new();
    let mut detector = None;
    for path in &a.images {
        let frame = hal_panda::load_image(path)?;
        let d = match &mut detector {
            Some(d) => d,
            None => detector.insert(crate::devices::load_detector(
                &a.model,
                a.keypoints,
                [frame.width(), frame.height()],
            )?),
        };
        let found = d
            .detect(&frame)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        println!("{}:", path.display());
        for (k, det) in found.iter().enumerate() {
            match det {
                Some(det) => println!(
                    "  keypoint {k}: ({:.1}, {:.1}) confidence {:.2}",
                    det.px[0], det.px[1], det.confidence
                ),
                None => println!("  keypoint {k}: not found"),
            }
        }
        out.push(serde_json::json!({
            "image": path.display().to_string(),
            "keypoints": found.iter().map(|d| d.map(|d| serde_json::json!({
                "px": d.px, "confidence": d.confidence
            }))).collect::<Vec<_>>(),
        }));
    }
    if let Some(p) = &a.json {
        kspace_types::container::write_atomic(p, serde_json::to_string_pretty(&out)?.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
