//! `planner-app detector ...`: auto-labelled images from the rendered
//! simulator, training the keypoint detector, running it on images.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use hal_panda::default_keypoints;
use kspace_sim::panda::render::{LabelConfig, Labelled, RenderConfig, labelled_frames};
use kspace_sim::panda::{SimConfig, label_ranges};
use kspace_types::KeypointDetector;
use kspace_vision::{
    DetectedImage, DetectorNet, DetectorTrainConfig, KeypointChain, LrSchedule, Recipe,
    train_detector,
};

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
    /// Render labelled images and train on them in one go, writing
    /// MODEL.recipe.json; reuses MODEL.pt while its recipe (the renderer's
    /// fingerprint and every setting) is unchanged.
    Make(MakeArgs),
    /// Convert KPDataGenerator's labelled images (per-image keypoint JSON
    /// beside the images) into the layout `detector train` reads.
    ImportKpdg(ImportArgs),
    /// Fit the keypoint chain (consecutive keypoints' distances) of a
    /// model to labelled images and write MODEL.chain.json beside it
    /// (training writes one; this is for models trained elsewhere).
    Chain(ChainArgs),
    /// Measure a detector on labelled images (a folder, or freshly
    /// rendered ones): keypoints found within a radius of their labels,
    /// misplaced, hidden ones reported, errors, time.
    Measure(MeasureArgs),
}

#[derive(Debug, Args)]
pub struct MeasureArgs {
    /// The TorchScript detector.
    #[arg(long)]
    pub model: PathBuf,
    /// A labelled folder; without it, images are rendered (not the
    /// training images: pick a --data-seed training did not use).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Images to render (without --data).
    #[arg(long, default_value_t = 300, value_parser = crate::common::count(crate::common::bounds::IMAGES))]
    pub frames: usize,
    /// Chance that a rendered image gets occluding boxes.
    #[arg(long, default_value_t = 0.3)]
    pub occluders: f64,
    /// Seed of the rendered images.
    #[arg(long, default_value_t = 99)]
    pub data_seed: u64,
    /// Detections below this confidence count as not reported.
    #[arg(long, default_value_t = crate::devices::DEFAULT_MIN_CONFIDENCE)]
    pub min_confidence: f64,
    /// A reported keypoint further than this from its label is misplaced,
    /// pixels.
    #[arg(long, default_value_t = 10.0)]
    pub within_px: f64,
    /// Report each heatmap's highest peak, ignoring the keypoint chain
    /// beside the model.
    #[arg(long)]
    pub no_chain: bool,
    /// Measure only the images that training with this --seed held out
    /// (the shipped model: --frames 2000 --data-seed 3 --held-out-of 1).
    #[arg(long)]
    pub held_out_of: Option<u64>,
}

#[derive(Debug, Args)]
pub struct ChainArgs {
    /// The TorchScript detector the chain is for.
    #[arg(long)]
    pub model: PathBuf,
    /// A labelled folder (from `detector data` or `import-kpdg`); without
    /// it, images are rendered as `detector make` renders them.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Images to render (without --data).
    #[arg(long, default_value_t = 2000, value_parser = crate::common::count(crate::common::bounds::IMAGES))]
    pub frames: usize,
    /// Chance that a rendered image gets occluding boxes.
    #[arg(long, default_value_t = 0.3)]
    pub occluders: f64,
    /// Seed of the rendered images.
    #[arg(long, default_value_t = 3)]
    pub data_seed: u64,
    /// Slack beyond the labels' range of each distance, pixels.
    #[arg(long, default_value_t = kspace_vision::chain::DEFAULT_MARGIN_PX)]
    pub margin_px: f64,
}

#[derive(Debug, Clone, Args)]
pub struct MakeArgs {
    /// The TorchScript file to write.
    #[arg(long, default_value = "data/detector.pt")]
    pub out: PathBuf,
    /// Images to render.
    #[arg(long, default_value_t = Recipe::SHIPPED.frames, value_parser = crate::common::count(crate::common::bounds::IMAGES))]
    pub frames: usize,
    /// Chance that an image gets occluding boxes.
    #[arg(long, default_value_t = Recipe::SHIPPED.occluders)]
    pub occluders: f64,
    /// Seed of the rendered poses, occluders, light and noise.
    #[arg(long, default_value_t = Recipe::SHIPPED.data_seed)]
    pub data_seed: u64,
    /// Passes over the images.
    #[arg(long, default_value_t = Recipe::SHIPPED.epochs, value_parser = crate::common::count(crate::common::bounds::EPOCHS))]
    pub epochs: usize,
    /// Images per step.
    #[arg(long, default_value_t = Recipe::SHIPPED.batch_size, value_parser = crate::common::count(crate::common::bounds::BATCH))]
    pub batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = Recipe::SHIPPED.lr)]
    pub lr: f64,
    /// How the learning rate moves: constant, or cosine (down to a
    /// hundredth of --lr at the last step).
    #[arg(long, default_value_t = Recipe::SHIPPED.lr_schedule)]
    pub lr_schedule: LrSchedule,
    /// The network: dilated (about 240 px of context) or pyramid (a coarser
    /// level on top, about 460 px; docs/detector.md).
    #[arg(long, default_value_t = Recipe::SHIPPED.net)]
    pub net: DetectorNet,
    /// Seed of the split, order and initial weights.
    #[arg(long, default_value_t = Recipe::SHIPPED.train_seed)]
    pub seed: u64,
    /// Train even when MODEL.pt matches its recipe.
    #[arg(long)]
    pub force: bool,
    /// libtorch threads (default: all cores).
    #[arg(long, value_parser = crate::common::threads)]
    pub threads: Option<usize>,
}

impl MakeArgs {
    /// The shipped detector's settings ([`Recipe::SHIPPED`]), writing `out`.
    pub fn shipped(out: PathBuf) -> Self {
        let r = Recipe::SHIPPED;
        Self {
            out,
            frames: r.frames,
            occluders: r.occluders,
            data_seed: r.data_seed,
            epochs: r.epochs,
            batch_size: r.batch_size,
            lr: r.lr,
            lr_schedule: r.lr_schedule,
            net: r.net,
            seed: r.train_seed,
            force: false,
            threads: None,
        }
    }

    /// Training minutes to expect on 2 cores (the shipped model: 2,551 s
    /// for 2,000 images x 30 epochs).
    pub fn expected_minutes(&self) -> f64 {
        (self.frames * self.epochs) as f64 * 2551.0 / (2000.0 * 30.0) / 60.0
    }
}

/// The recipe `a` asks for, with the current renderer's fingerprint.
///
/// # Errors
/// The renderer cannot draw the default simulator.
pub fn wanted(a: &MakeArgs) -> Result<Recipe> {
    let fp =
        kspace_sim::panda::render::fingerprint(&SimConfig::default(), &RenderConfig::default())?;
    Ok(Recipe {
        renderer_fingerprint: format!("{fp:016x}"),
        frames: a.frames,
        occluders: a.occluders,
        data_seed: a.data_seed,
        epochs: a.epochs,
        batch_size: a.batch_size,
        lr: a.lr,
        lr_schedule: a.lr_schedule,
        net: a.net,
        train_seed: a.seed,
    })
}

/// `detector make`: the model at `a.out`, reused when its recipe matches,
/// otherwise rendered and trained. Returns the model's path.
pub fn make(a: &MakeArgs) -> Result<PathBuf> {
    let recipe = wanted(a)?;
    if !a.force && recipe.matches(&a.out) {
        eprintln!(
            "reusing {} (its recipe matches the renderer and these settings)",
            a.out.display()
        );
        if !KeypointChain::path_for(&a.out).exists() {
            eprintln!(
                "it has no keypoint chain (made before there was one): fitting one to its images"
            );
            let items = render_labelled(a.frames, a.occluders, a.data_seed)?;
            write_chain(
                &a.out,
                &items,
                &keypoint_names(),
                kspace_vision::chain::DEFAULT_MARGIN_PX,
            )?;
        }
        return Ok(a.out.clone());
    }
    if let Some(t) = a.threads {
        metric_learned::set_threads(t);
    }
    let items = render_labelled(a.frames, a.occluders, a.data_seed)?;
    let images: Vec<(kspace_types::Frame, Vec<Option<[f64; 2]>>)> = items
        .into_iter()
        .map(|Labelled { frame, keypoints }| (frame, keypoints))
        .collect();
    let names = keypoint_names();
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    // A stale recipe must not vouch for a half-written model.
    let recipe_path = Recipe::path_for(&a.out);
    if recipe_path.exists() {
        std::fs::remove_file(&recipe_path)
            .with_context(|| format!("cannot remove {}", recipe_path.display()))?;
    }
    let cfg = train_config(a.epochs, a.batch_size, a.lr, a.lr_schedule, a.net, a.seed);
    train_and_report(&images, &names, &cfg, &a.out)?;
    kspace_types::container::write_atomic(
        &recipe_path,
        serde_json::to_string_pretty(&recipe)?.as_bytes(),
    )
    .with_context(|| format!("cannot write {}", recipe_path.display()))?;
    outln!("wrote {}", recipe_path.display());
    Ok(a.out.clone())
}

fn train_config(
    epochs: usize,
    batch_size: usize,
    lr: f64,
    lr_schedule: LrSchedule,
    net: DetectorNet,
    seed: u64,
) -> DetectorTrainConfig {
    DetectorTrainConfig {
        epochs,
        batch_size,
        learning_rate: lr,
        lr_schedule,
        net,
        seed,
        ..DetectorTrainConfig::default()
    }
}

fn keypoint_names() -> Vec<String> {
    default_keypoints().iter().map(|k| k.name.clone()).collect()
}

/// Renders `frames` labelled images of the default simulator.
fn render_labelled(frames: usize, occluders: f64, seed: u64) -> Result<Vec<Labelled>> {
    if frames == 0 || frames > 1_000_000 {
        bail!("--frames {frames} must lie in 1..=1000000");
    }
    if !(0.0..=1.0).contains(&occluders) {
        bail!("--occluders {occluders} must lie in 0..1");
    }
    let sim = SimConfig::default();
    let cfg = LabelConfig {
        n_frames: frames,
        ranges_rad: label_ranges(&sim.moving_joints),
        occluder_prob: occluders,
        visibility_tolerance_m: 0.2,
        seed,
    };
    let pb = bar(frames as u64, "rendering");
    let t = std::time::Instant::now();
    let items = labelled_frames(&sim, &RenderConfig::default(), &cfg, |d, _| {
        pb.set_position(d as u64);
    })?;
    pb.finish_and_clear();
    let hidden: usize = items
        .iter()
        .map(|i| i.keypoints.iter().filter(|k| k.is_none()).count())
        .sum();
    outln!(
        "rendered {} labelled images in {:.1} s ({hidden} of {} keypoints hidden)",
        items.len(),
        t.elapsed().as_secs_f64(),
        items.len() * keypoint_names().len()
    );
    Ok(items)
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
    #[arg(long, default_value_t = 1200, value_parser = crate::common::count(crate::common::bounds::IMAGES))]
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
    #[arg(long, default_value_t = 12, value_parser = crate::common::count(crate::common::bounds::EPOCHS))]
    pub epochs: usize,
    /// Images per step.
    #[arg(long, default_value_t = 8, value_parser = crate::common::count(crate::common::bounds::BATCH))]
    pub batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f64,
    /// How the learning rate moves: constant, or cosine (down to a
    /// hundredth of --lr at the last step).
    #[arg(long, default_value_t = LrSchedule::Constant)]
    pub lr_schedule: LrSchedule,
    /// The network: dilated or pyramid (docs/detector.md).
    #[arg(long, default_value_t = DetectorNet::Dilated)]
    pub net: DetectorNet,
    /// Seed of the split, order and initial weights.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// libtorch threads (default: all cores).
    #[arg(long, value_parser = crate::common::threads)]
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
    #[arg(long, default_value_t = 9, value_parser = crate::common::parse_keypoints)]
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
        DetectorCommand::Make(a) => make(&a).map(|_| ()),
        DetectorCommand::ImportKpdg(a) => import_kpdg(&a),
        DetectorCommand::Chain(a) => chain(&a),
        DetectorCommand::Measure(a) => measure(&a),
    }
}

fn measure(a: &MeasureArgs) -> Result<()> {
    crate::devices::check_min_confidence(a.min_confidence)?;
    if a.within_px.is_nan() || a.within_px <= 0.0 {
        bail!("--within-px {} must be positive", a.within_px);
    }
    let (items, names) = read_or_render(a.data.as_deref(), a.frames, a.occluders, a.data_seed)?;
    let items: Vec<Labelled> = match a.held_out_of {
        Some(seed) => {
            let val_fraction = DetectorTrainConfig::default().val_fraction;
            let (val, _) = kspace_vision::detector_split(items.len(), seed, val_fraction);
            let mut items: Vec<Option<Labelled>> = items.into_iter().map(Some).collect();
            val.iter().filter_map(|&i| items[i].take()).collect()
        }
        None => items,
    };
    let Some(first) = items.first() else {
        bail!("no labelled images to measure on");
    };
    let size = [first.frame.width(), first.frame.height()];
    let mut detector = crate::devices::load_detector(&a.model, names.len(), size)?;
    if a.no_chain {
        detector.set_chain(None)?;
    }
    let m = kspace_vision::measure_detector(
        &mut detector,
        items.iter().map(|i| (&i.frame, i.keypoints.as_slice())),
        a.min_confidence,
        a.within_px,
    )
    .with_context(|| format!("measuring {}", a.model.display()))?;
    outln!(
        "{}: {} images{}, peaks {}; confidence >= {}",
        a.model.display(),
        m.images,
        a.held_out_of
            .map(|s| format!(" (held out by training seed {s})"))
            .unwrap_or_default(),
        if detector.chain().is_some() {
            "chosen along the keypoint chain"
        } else {
            "highest"
        },
        a.min_confidence
    );
    outln!(
        "visible keypoints found within {} px: {} of {} ({:.2} %); misplaced: {}; hidden ones reported: {} of {}",
        a.within_px,
        m.found_within,
        m.visible,
        m.found_within_pct(),
        m.reported - m.found_within,
        m.hidden_reported,
        m.hidden
    );
    outln!(
        "error of the reported: median {:.2} px, 95th percentile {:.2} px; {:.1} ms a frame",
        m.median_px,
        m.p95_px,
        m.ms_per_frame
    );
    let per = m
        .found_pct_per_keypoint()
        .iter()
        .zip(&names)
        .map(|(p, n)| format!("{n} {p:.1} %"))
        .collect::<Vec<_>>()
        .join(", ");
    outln!("reported per keypoint: {per}");
    Ok(())
}

/// The labelled images in `data`, or `frames` rendered ones, with the
/// keypoints' names.
fn read_or_render(
    data: Option<&std::path::Path>,
    frames: usize,
    occluders: f64,
    seed: u64,
) -> Result<(Vec<Labelled>, Vec<String>)> {
    match data {
        Some(dir) => Ok(hal_panda::labels::read_labelled(dir)?),
        None => Ok((render_labelled(frames, occluders, seed)?, keypoint_names())),
    }
}

fn chain(a: &ChainArgs) -> Result<()> {
    let (items, names) = read_or_render(a.data.as_deref(), a.frames, a.occluders, a.data_seed)?;
    write_chain(&a.model, &items, &names, a.margin_px)
}

/// Fits the chain of `model` to `items`' labels, writes it beside the
/// model and prints it.
fn write_chain(
    model: &std::path::Path,
    items: &[Labelled],
    names: &[String],
    margin_px: f64,
) -> Result<()> {
    let bytes = kspace_types::input::read_bounded(model, kspace_types::input::limits::MODEL_BYTES)
        .with_context(|| format!("cannot read {}", model.display()))?;
    let chain = KeypointChain::fit(
        items.iter().map(|i| i.keypoints.as_slice()),
        names.len(),
        margin_px,
        kspace_types::fnv1a64(&bytes),
    )
    .map_err(|e| anyhow::anyhow!("cannot fit a keypoint chain: {e}"))?;
    let path = KeypointChain::path_for(model);
    chain
        .save(&path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    for (k, r) in chain.lengths_px.iter().enumerate() {
        let pair = format!("{} - {}", names[k], names[k + 1]);
        match r {
            Some([lo, hi]) => outln!("  {pair}: {lo:.1} .. {hi:.1} px"),
            None => outln!("  {pair}: never both seen (unconstrained)"),
        }
    }
    outln!("wrote {} ({} images)", path.display(), chain.n_images);
    Ok(())
}

fn import_kpdg(a: &ImportArgs) -> Result<()> {
    if a.src
        .canonicalize()
        .ok()
        .is_some_and(|s| a.out.canonicalize().ok() == Some(s))
    {
        bail!(
            "the output folder {} is the KPDataGenerator folder itself; write the labelled layout elsewhere",
            a.out.display()
        );
    }
    let r = hal_panda::labels::import_kpdg(&a.src, &a.out)?;
    outln!(
        "wrote {}: {} images, {} keypoints each, {} labels hidden (visibility 0)",
        r.index.display(),
        r.images,
        r.keypoints,
        r.hidden
    );
    Ok(())
}

fn data(a: &DataArgs) -> Result<()> {
    let items = render_labelled(a.frames, a.occluders, a.seed)?;
    let index = hal_panda::labels::write_labelled(&a.out, &items, &keypoint_names())?;
    outln!("wrote {}", index.display());
    Ok(())
}

fn train(a: &TrainArgs) -> Result<()> {
    refuse_overwriting_labels(&a.data, &a.out)?;
    if let Some(t) = a.threads {
        metric_learned::set_threads(t);
    }
    let (items, names) = hal_panda::labels::read_labelled(&a.data)?;
    let images: Vec<(kspace_types::Frame, Vec<Option<[f64; 2]>>)> = items
        .into_iter()
        .map(|Labelled { frame, keypoints }| (frame, keypoints))
        .collect();
    outln!(
        "training a {}-keypoint detector on {} images from {}",
        names.len(),
        images.len(),
        a.data.display()
    );
    let cfg = train_config(a.epochs, a.batch_size, a.lr, a.lr_schedule, a.net, a.seed);
    train_and_report(&images, &names, &cfg, &a.out)
}

/// Refuses a detector's outputs (the model, its chain and report) that
/// would replace the labelled folder's index.
fn refuse_overwriting_labels(data: &std::path::Path, out: &std::path::Path) -> Result<()> {
    let labels = data.join(hal_panda::labels::LABELS_FILE);
    let chain = KeypointChain::path_for(out);
    let report = out.with_extension("report.json");
    crate::common::refuse_overwriting_inputs(
        &[Some(&labels)],
        &[Some(out), Some(&chain), Some(&report)],
    )
}

/// Trains, prints the held-out figures, writes MODEL.report.json.
fn train_and_report(
    images: &[(kspace_types::Frame, Vec<Option<[f64; 2]>>)],
    names: &[String],
    cfg: &DetectorTrainConfig,
    out: &std::path::Path,
) -> Result<()> {
    let pb = bar(cfg.epochs as u64, "training");
    let report = train_detector(images, names.len(), cfg, out, |e, loss| {
        pb.set_position(e as u64);
        pb.set_message(format!("loss {loss:.4}"));
    })?;
    pb.finish_and_clear();
    outln!(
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
            .zip(names)
            .map(|(x, n)| format!("{n} {x:.1}{unit}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    outln!(
        "found per keypoint: {}",
        fmt(&report.found_pct_per_keypoint, " %")
    );
    outln!(
        "median error per keypoint: {}",
        fmt(&report.median_px_per_keypoint, " px")
    );
    let card = out.with_extension("report.json");
    kspace_types::container::write_atomic(&card, serde_json::to_string_pretty(&report)?.as_bytes())
        .with_context(|| format!("cannot write {}", card.display()))?;
    outln!(
        "wrote {}, {} and {}",
        out.display(),
        KeypointChain::path_for(out).display(),
        card.display()
    );
    Ok(())
}

fn detect(a: &DetectArgs) -> Result<()> {
    let inputs: Vec<Option<&std::path::Path>> = a
        .images
        .iter()
        .map(|p| Some(p.as_path()))
        .chain([Some(a.model.as_path())])
        .collect();
    crate::common::refuse_overwriting_inputs(&inputs, &[a.json.as_deref()])?;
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
        outln!("{}:", path.display());
        for (k, det) in found.iter().enumerate() {
            match det {
                Some(det) => outln!(
                    "  keypoint {k}: ({:.1}, {:.1}) confidence {:.2}",
                    det.px[0],
                    det.px[1],
                    det.confidence
                ),
                None => outln!("  keypoint {k}: not found"),
            }
        }
        out.push(DetectedImage {
            image: path.display().to_string(),
            keypoints: found,
        });
    }
    if let Some(p) = &a.json {
        kspace_types::container::write_atomic(p, serde_json::to_string_pretty(&out)?.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
        outln!("wrote {}", p.display());
    }
    Ok(())
}
