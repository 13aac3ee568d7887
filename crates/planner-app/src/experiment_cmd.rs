//! `planner-app experiment paper`: the paper's study on the simulator
//! ([`kspace_study::paper`]); this command parses, calls and writes files.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::ProgressBar;

use collision_polygon::Scene;
use kspace_study::paper::{
    self, BodyWidth, Inputs, MetricKind, Progress, StudyConfig, VisionStudy,
};
use sampler_dataset::Dataset;
use servo_adaptive::ServoConfig;

use crate::draw::Canvas;

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Which study: `paper` (the paper's tables), `ablation` (the study
    /// once a step from the paper's conditions to ours, one change at a
    /// time, the learned and image roadmaps compared with intervals:
    /// `ablation.md`, `ablation.json`, `ablation.png`), `spread` (the
    /// study once a training seed of the learned distance, each trained as
    /// the demo trains into OUT/models/: `spread.md`, `spread.json`), or
    /// `softarm` (Tables I and II on the soft arm, from a soft-arm
    /// `--dataset` and its `--model`: `softarm.md`, `softarm.json`;
    /// docs/softarm.md).
    pub which: String,
    /// Output folder: report.md, results.json, figures, roadmaps.
    #[arg(long)]
    pub out: PathBuf,
    /// Dataset folder (or file).
    #[arg(long, default_value = "data/dataset")]
    pub dataset: PathBuf,
    /// The learned model.
    #[arg(long, default_value = "data/model.pt")]
    pub model: PathBuf,
    /// Folder of scene fixtures.
    #[arg(long, default_value = "fixtures/scenes")]
    pub scenes: PathBuf,
    /// The first seed of the trial draws and the runs' noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Seeds (`--seed`, `--seed` + 1, ...): each draws a full set of trials.
    #[arg(long, default_value_t = 10, value_parser = crate::common::count_u64(crate::common::bounds::SEEDS))]
    pub seeds: u64,
    /// Table II's obstacle-free pairs per seed.
    #[arg(long, default_value_t = 100, value_parser = crate::common::count(crate::common::bounds::TRIALS))]
    pub table2_pairs: usize,
    /// Obstacle-free trials per seed (Tables III-V).
    #[arg(long, default_value_t = 16, value_parser = crate::common::count(crate::common::bounds::TRIALS))]
    pub free_trials: usize,
    /// Single-obstacle trials per seed (Tables III-V).
    #[arg(long, default_value_t = 10, value_parser = crate::common::count(crate::common::bounds::TRIALS))]
    pub obstacle_trials: usize,
    /// Keypoint noise during control, pixels (the `paper` profile sets its own).
    #[arg(long, default_value_t = 0.5)]
    pub noise_px: f64,
    /// Also time the learned roadmap's exact (all-pairs) k-nearest, for
    /// Table I and the fast search's recall (about a minute).
    #[arg(long)]
    pub exact_learned: bool,
    /// Also servo the first seed's Table IV-V trials of the learned and
    /// image roadmaps through the rendered camera and the keypoint detector
    /// (tracked), beside the same trials with exact keypoints.
    #[arg(long)]
    pub vision: bool,
    /// The keypoint detector of `--vision`.
    #[arg(long, default_value = "fixtures/detector/panda-sim.pt")]
    pub detector: PathBuf,
    /// Detections below this confidence count as missing (`--vision`).
    #[arg(long, default_value_t = crate::devices::DEFAULT_MIN_CONFIDENCE)]
    pub min_confidence: f64,
    /// Simulated runs at once (a vision run renders and detects on one core).
    #[arg(long, default_value_t = 2, value_parser = crate::common::count(crate::common::bounds::WORKERS))]
    pub workers: usize,
    /// Control periods each Jacobian sample spans (the servo's
    /// `jacobian_stride`), for every run.
    #[arg(long, default_value_t = ServoConfig::default().jacobian_stride, value_parser = crate::common::count(crate::common::bounds::STRIDE))]
    pub jacobian_stride: usize,
    /// Straight-line targets between waypoints wherever a feature keypoint
    /// would move farther than this (the servo's `densify_px`; 0: none).
    #[arg(long, default_value_t = ServoConfig::default().densify_px)]
    pub densify_px: f64,
    /// Stop a run once its error has stayed above this many times its best
    /// on the waypoint for the servo's `runaway_secs` (1 s): the servo's
    /// `runaway_ratio`, for every run (0: no such stop, only the 15 s
    /// divergence rule).
    #[arg(long, default_value_t = ServoConfig::default().runaway_ratio)]
    pub runaway_ratio: f64,
    /// The simulator's fidelity for every run: paper (lag, latency,
    /// detection errors, drift), limits or ideal (`run --help`).
    #[arg(long, default_value_t = kspace_sim::panda::SimProfile::Paper)]
    pub sim_profile: kspace_sim::panda::SimProfile,
    /// Servo on the simulator's keypoints as the camera gives them, not
    /// through the tracker (which rejects strays and fills misses from the
    /// roadmap's nodes, as `run` does on a camera and the vision runs
    /// always do).
    #[arg(long)]
    pub no_track: bool,
    /// Plan with the arm as a chain of zero width (the paper's check), not
    /// as capsules whose radii are measured from pictures of the nodes.
    #[arg(long)]
    pub thin_arm: bool,
    /// Every obstacle's safety margin beyond the arm's width, pixels,
    /// replacing the scenes' own (default: 10 with the measured width, the
    /// scenes' margins with `--thin-arm`).
    #[arg(long)]
    pub margin_px: Option<f64>,
    /// Let the servo take the joints past the range the collection
    /// commanded (by default it keeps them within 0.1 rad of it, by dead
    /// reckoning from its own commands).
    #[arg(long)]
    pub no_envelope: bool,
    /// Leave the table out of the scenes the planner sees (by default each
    /// holds it as a user draws it: the image below the table's edge, less
    /// a notch around the base; the judge knows the table either way).
    #[arg(long)]
    pub no_table: bool,
    /// The learned roadmap's nearest nodes in image space joined to each
    /// node beside its learned k-nearest, weighted by the learned
    /// distance (default: k, so that it connects wherever the image
    /// roadmap does; 0: the paper's roadmap, the learned k-nearest alone).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=1000))]
    pub learned_image_neighbours: Option<usize>,
    /// `ours` (the default): the settings above. `authors`: the paper's
    /// conditions as near as the simulator allows, whatever the options
    /// for them say: a chain of zero width with the scenes' margins, no
    /// table drawn, no joint envelope, raw keypoints, Jacobian samples of
    /// one period, no camera-delay compensation, the learned k-nearest
    /// alone, Table VI's starts between the obstacles (docs/experiments.md).
    #[arg(long, value_enum, default_value_t = ProtocolArg::Ours)]
    pub protocol: ProtocolArg,
    /// Where Table VI's trials start: `anywhere` free (the default), or
    /// `between-obstacles` (the tool between two of the scene's
    /// obstacles, as the paper starts them; `--protocol authors` sets it).
    #[arg(long, value_enum, default_value_t = MultiStartsArg::Anywhere)]
    pub multi_starts: MultiStartsArg,
    /// `softarm`: start and goal pairs each seed draws, each tried
    /// obstacle-free and with one disc between the tips (10 pairs x 10
    /// seeds: 200 trials a roadmap).
    #[arg(long, default_value_t = 10, value_parser = crate::common::count(crate::common::bounds::TRIALS))]
    pub softarm_pairs: usize,
    /// `softarm`: the single-obstacle trials' disc radius, pixels (its
    /// margin: `--margin-px`, default 20).
    #[arg(long, default_value_t = 8.0)]
    pub softarm_disc_px: f64,
    /// `softarm`: keep pairs whose disc leaves no way round in the data
    /// (by default they are drawn again, and counted).
    #[arg(long)]
    pub softarm_any_disc: bool,
    /// `softarm`: neighbours per node in the compared roadmaps (default
    /// 100; at the paper's 25 the roadmaps seldom get round the disc).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1000))]
    pub softarm_k: Option<usize>,
    /// `spread`: the trainings, with seeds 42, 43, ... (`--model` is not
    /// used: each model is trained, or reused when its card says it is
    /// that training of this dataset).
    #[arg(long, default_value_t = 5, value_parser = crate::common::count_u64(crate::common::bounds::SEEDS))]
    pub training_seeds: u64,
}

/// `--multi-starts`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MultiStartsArg {
    /// Anywhere free.
    Anywhere,
    /// The tool between two obstacles.
    BetweenObstacles,
}

/// The experiments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Which {
    Paper,
    Ablation,
    Spread,
}

/// `--protocol`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ProtocolArg {
    /// The study's defaults, changed by the options.
    Ours,
    /// The paper's conditions.
    Authors,
}

/// Progress bars, one a stage.
struct Bars(Mutex<Option<ProgressBar>>);

impl Progress for Bars {
    fn stage(&self, what: &str, total: usize) {
        if let Ok(mut b) = self.0.lock() {
            if let Some(old) = b.take() {
                old.finish_and_clear();
            }
            eprintln!("{what}");
            *b = Some(crate::common::bar(total as u64, "steps"));
        }
    }

    fn step(&self) {
        if let Ok(b) = self.0.lock()
            && let Some(b) = b.as_ref()
        {
            b.inc(1);
        }
    }
}

impl Bars {
    fn done(&self) {
        if let Ok(mut b) = self.0.lock()
            && let Some(old) = b.take()
        {
            old.finish_and_clear();
        }
    }
}

pub fn run(a: &ExperimentArgs) -> Result<()> {
    let which = match a.which.as_str() {
        "paper" => Which::Paper,
        "ablation" => Which::Ablation,
        "spread" => Which::Spread,
        "softarm" => return run_softarm(a),
        other => {
            bail!(
                "unknown experiment {other:?}; the ones available are `paper`, `ablation`, `spread` and `softarm`"
            )
        }
    };
    let ablation = which == Which::Ablation;
    if a.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    if ablation && a.protocol == ProtocolArg::Authors {
        bail!(
            "--protocol does not apply to the ablation: it starts from the authors' conditions and ends at ours"
        );
    }
    if which != Which::Paper && a.vision {
        bail!(
            "--vision does not apply to the {}: it compares the roadmaps on exact keypoints",
            if ablation { "ablation" } else { "spread" }
        );
    }
    let folder = if which != Which::Paper {
        a.out.clone()
    } else {
        a.out.join("figures")
    };
    std::fs::create_dir_all(&folder)
        .with_context(|| format!("cannot create {}", folder.display()))?;
    let cfg = study_config(a);
    let inputs = Inputs {
        dataset: Dataset::load(&a.dataset)?,
        model: a.model.clone(),
        scenes: a.scenes.clone(),
    };
    match which {
        Which::Ablation => return run_ablation(a, &cfg, &inputs),
        Which::Spread => return run_spread(a, &cfg, inputs),
        Which::Paper => {}
    }
    let bars = Bars(Mutex::new(None));
    let study = paper::run(&cfg, &inputs, &bars);
    bars.done();
    let study = study?;
    write_study(a, &study)
}

/// `experiment softarm`: the study on the simulated soft arm
/// ([`kspace_study::softarm_study`]) on `--dataset` (a soft-arm
/// collection) with `--model` as its learned distance; writes
/// `softarm.md` and `softarm.json`.
#[cfg(feature = "softarm")]
fn run_softarm(a: &ExperimentArgs) -> Result<()> {
    use kspace_study::softarm_study::{self, SoftArmStudyConfig};
    if a.vision || a.protocol != ProtocolArg::Ours {
        bail!(
            "--vision and --protocol are the Panda study's: the soft arm's study servos on its exact markers"
        );
    }
    if a.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let ds = Dataset::load(&a.dataset)?;
    let learned = metric_learned::LearnedMetric::load(&a.model, ds.meta().n_keypoints)
        .with_context(|| format!("the learned distance {}", a.model.display()))?;
    let cfg = SoftArmStudyConfig {
        seeds: (a.seed..a.seed.saturating_add(a.seeds)).collect(),
        pairs_per_seed: a.softarm_pairs,
        noise_px: a.noise_px,
        obstacle_radius_px: a.softarm_disc_px,
        margin_px: a
            .margin_px
            .unwrap_or(SoftArmStudyConfig::default().margin_px),
        way_round_only: !a.softarm_any_disc,
        roadmap_k: a
            .softarm_k
            .unwrap_or(SoftArmStudyConfig::default().roadmap_k),
        ..SoftArmStudyConfig::default()
    };
    let bars = Bars(Mutex::new(None));
    let study = softarm_study::run_on_dataset(
        &ds,
        Some(&learned),
        &kspace_sim::softarm::SoftArmSimConfig::default(),
        &cfg,
        &bars,
        Some(crate::common::interrupt()),
    );
    bars.done();
    let study = study?;
    write_results(
        &a.out,
        "softarm.json",
        &study,
        "softarm.md",
        &study.markdown(),
    )
}

#[cfg(not(feature = "softarm"))]
fn run_softarm(_: &ExperimentArgs) -> Result<()> {
    bail!("this planner-app was built without the soft arm; rebuild with `--features softarm`")
}

/// `experiment ablation`: the study once a step from the paper's
/// conditions to `ours` ([`kspace_study::ablation`]); writes
/// `ablation.md`, `ablation.json` and `ablation.png`.
fn run_ablation(a: &ExperimentArgs, ours: &StudyConfig, inputs: &Inputs) -> Result<()> {
    let steps = kspace_study::ablation::steps(ours);
    let bars = Bars(Mutex::new(None));
    let mut rows = Vec::with_capacity(steps.len());
    for (i, step) in steps.iter().enumerate() {
        eprintln!(
            "ablation step {}/{}: {} ({})",
            i + 1,
            steps.len(),
            step.name,
            step.change
        );
        let ab = kspace_study::ablation::run(std::slice::from_ref(step), inputs, &bars);
        bars.done();
        rows.extend(ab?.rows);
    }
    let ab = kspace_study::ablation::Ablation {
        seeds: ours.seeds.clone(),
        rows,
    };
    let chart = kspace_study::charts::ablation(&ab, 1280, 560)?;
    crate::draw::save_chart(&a.out.join("ablation.png"), &chart)?;
    let report = kspace_study::ablation::report(&ab);
    write_results(&a.out, "ablation.json", &ab, "ablation.md", &report)?;
    outln!(
        "wrote {}/ablation.md, ablation.json and ablation.png ({} steps)",
        a.out.display(),
        ab.rows.len()
    );
    Ok(())
}

/// `experiment spread`: the study once a training seed
/// ([`kspace_study::spread`]); writes `spread.md` and `spread.json`.
fn run_spread(a: &ExperimentArgs, cfg: &StudyConfig, mut inputs: Inputs) -> Result<()> {
    let checksum = format!("{:016x}", inputs.dataset.checksum());
    let n_keypoints = inputs.dataset.meta().n_keypoints;
    let bars = Bars(Mutex::new(None));
    let mut rows = Vec::new();
    for (i, seed) in (42..42 + a.training_seeds).enumerate() {
        let training = crate::model_cmd::TrainArgs::demo(
            a.dataset.clone(),
            a.out.join(format!("models/seed-{seed}.pt")),
            seed,
        );
        eprintln!(
            "training {}/{}: seed {seed} into {}",
            i + 1,
            a.training_seeds,
            training.out.display()
        );
        let card = if let Some(card) = crate::model_cmd::trained(&training, &checksum, n_keypoints)
        {
            eprintln!(
                "reusing {} (this training of this dataset)",
                training.out.display()
            );
            card
        } else {
            crate::model_cmd::train(&training)?
        };
        inputs.model.clone_from(&training.out);
        let study = paper::run(cfg, &inputs, &bars);
        bars.done();
        rows.push(kspace_study::spread::SpreadRow::of(
            seed,
            &card.model_checksum,
            card.report.best_val_loss,
            &study?,
        ));
    }
    let spread = kspace_study::spread::Spread::new(cfg.seeds.clone(), rows);
    let report = kspace_study::spread::report(&spread);
    write_results(&a.out, "spread.json", &spread, "spread.md", &report)?;
    outln!(
        "wrote {}/spread.md and spread.json ({} trainings)",
        a.out.display(),
        spread.rows.len()
    );
    Ok(())
}

/// Writes `value` as `dir/json` and `report` as `dir/markdown`, and prints
/// the report.
fn write_results(
    dir: &Path,
    json: &str,
    value: &impl serde::Serialize,
    markdown: &str,
    report: &str,
) -> Result<()> {
    kspace_types::container::write_atomic(
        &dir.join(json),
        serde_json::to_string_pretty(value)?.as_bytes(),
    )?;
    kspace_types::container::write_atomic(&dir.join(markdown), report.as_bytes())?;
    outln!("{report}");
    Ok(())
}

/// The study's settings from the command line.
fn study_config(a: &ExperimentArgs) -> StudyConfig {
    let cfg = options_config(a);
    match a.protocol {
        ProtocolArg::Ours => cfg,
        ProtocolArg::Authors => kspace_study::ablation::authors(&cfg),
    }
}

/// The study's settings as the options give them.
fn options_config(a: &ExperimentArgs) -> StudyConfig {
    StudyConfig {
        seeds: (a.seed..a.seed.saturating_add(a.seeds)).collect(),
        table2_pairs: a.table2_pairs,
        free_trials: a.free_trials,
        obstacle_trials: a.obstacle_trials,
        noise_px: a.noise_px,
        profile: a.sim_profile,
        tracked: !a.no_track,
        servo: ServoConfig {
            jacobian_stride: a.jacobian_stride,
            densify_px: a.densify_px,
            runaway_ratio: a.runaway_ratio,
            ..ServoConfig::default()
        },
        workers: a.workers,
        exact_learned: a.exact_learned,
        vision: a.vision.then(|| VisionStudy {
            detector: a.detector.clone(),
            min_confidence: a.min_confidence,
        }),
        body: if a.thin_arm {
            BodyWidth::Thin
        } else {
            StudyConfig::default().body
        },
        margin_px: match (a.margin_px, a.thin_arm) {
            (Some(m), _) => Some(m),
            (None, true) => None,
            (None, false) => StudyConfig::default().margin_px,
        },
        table_in_scenes: !a.no_table,
        learned_image_neighbours: a.learned_image_neighbours,
        multi_starts: match a.multi_starts {
            MultiStartsArg::Anywhere => paper::MultiStarts::Anywhere,
            MultiStartsArg::BetweenObstacles => paper::MultiStarts::BetweenObstacles,
        },
        envelope_slack_rad: if a.no_envelope {
            None
        } else {
            StudyConfig::default().envelope_slack_rad
        },
        ..StudyConfig::default()
    }
}

/// Writes the study's roadmaps, figures, `results.json` and `report.md`.
fn write_study(a: &ExperimentArgs, study: &paper::Study) -> Result<()> {
    for (_, rm) in &study.roadmaps {
        rm.save(&a.out.join(format!("roadmaps/{}.kspr", rm.metric_name())))?;
    }
    histogram_png(
        &a.out.join("figures/fig5_edge_joint_displacement.png"),
        &MetricKind::ALL
            .iter()
            .map(|k| (k.name(), study.fig5_edge_joint_displacement[k].clone()))
            .collect::<Vec<_>>(),
    )?;
    for f in &study.figures {
        let paths: Vec<(&str, Vec<kspace_types::ImageState>)> = f
            .paths
            .iter()
            .filter(|(k, _)| *k != MetricKind::Joint)
            .map(|(k, p)| (k.name(), p.clone()))
            .collect();
        scene_png(
            &a.out.join(format!("figures/{}.png", f.name)),
            &f.scene,
            &paths,
            &f.name,
        )?;
    }
    let report = kspace_study::report::markdown(study);
    write_results(&a.out, "results.json", study, "report.md", &report)?;
    outln!(
        "wrote {}/report.md and results.json ({} trial records) in {:.1} s",
        a.out.display(),
        study.trials.len(),
        study.meta.secs
    );
    Ok(())
}

/// Fig. 5 (30 bins over [0, 1.5) rad), drawn with plotters.
fn histogram_png(path: &Path, hist: &[(&str, Vec<usize>)]) -> Result<()> {
    let chart = kspace_study::charts::fig5(hist, 1.5, 720, 480)?;
    crate::draw::save_chart(path, &chart)
}

fn scene_png(
    path: &Path,
    scene: &Scene,
    paths: &[(&str, Vec<kspace_types::ImageState>)],
    name: &str,
) -> Result<()> {
    let mut c = Canvas::new(scene.image_size[0], scene.image_size[1])?;
    c.scene(scene)?;
    let colours = [(200, 80, 40), (40, 60, 210)];
    for ((_, p), col) in paths.iter().zip(colours) {
        for s in p {
            c.chain(s, col, 1)?;
        }
        let tips: Vec<[f64; 2]> = p.iter().filter_map(|s| s.points().last()).collect();
        c.polyline(&tips, col, 2)?;
    }
    c.label(
        &format!(
            "{name}: {}",
            paths
                .iter()
                .map(|(n, p)| format!("{n} {} waypoints", p.len()))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        0,
    )?;
    c.label("blue: learned roadmap   red: image-space roadmap", 1)?;
    c.save(path)
}
