//! `planner-app demo`: the whole pipeline on the simulator, reusing the
//! steps whose inputs are unchanged.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

use sampler_dataset::Dataset;

use crate::dataset_cmd::{CollectArgs, collect_cmd};
use crate::detector_cmd::{self, MakeArgs};
use crate::experiment_cmd::{self, ExperimentArgs};
use crate::model_cmd::{self, TrainArgs};

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Output folder of the report.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Folder of the dataset and model (kept between runs).
    #[arg(long, default_value = "data")]
    pub data: PathBuf,
    /// Retrain even when the model matches the dataset.
    #[arg(long)]
    pub retrain: bool,
    /// Training pairs used (evenly spread over all of them).
    #[arg(long, default_value_t = 60_000, value_parser = crate::common::count(crate::common::bounds::PAIRS))]
    pub max_pairs: usize,
    /// Training epochs at most.
    #[arg(long, default_value_t = 60, value_parser = crate::common::count(crate::common::bounds::EPOCHS))]
    pub epochs: usize,
    /// Training batch size.
    #[arg(long, default_value_t = 128, value_parser = crate::common::count(crate::common::bounds::BATCH))]
    pub batch_size: usize,
    /// Also time the exact learned k-nearest (about a minute more).
    #[arg(long)]
    pub exact_learned: bool,
    /// Leave out the vision runs (the rendered camera and the detector).
    #[arg(long)]
    pub no_vision: bool,
    /// Leave out the soft arm's section (its collection, learned distance
    /// and a short study: about 3 minutes).
    #[arg(long)]
    pub no_softarm: bool,
    /// Run the soft arm's section alone.
    #[arg(long, conflicts_with = "no_softarm")]
    pub softarm_only: bool,
    /// The keypoint detector for the vision runs (default: the shipped
    /// one while its recipe matches the renderer, else one trained into
    /// DATA/detector.pt, once).
    #[arg(long)]
    pub detector: Option<PathBuf>,
}

/// The shipped detector of the rendered camera.
pub const SHIPPED_DETECTOR: &str = "fixtures/detector/panda-sim.pt";

/// The detector the demo sees with: `explicit`, else the first of
/// `DATA/detector.pt` and the shipped one whose recipe matches the
/// renderer and the shipped settings, else one made into `DATA/detector.pt`.
fn detector_for(data: &std::path::Path, explicit: Option<&PathBuf>) -> Result<PathBuf> {
    if let Some(p) = explicit {
        return Ok(p.clone());
    }
    let trained = data.join("detector.pt");
    let make = MakeArgs::shipped(trained.clone());
    let wanted = detector_cmd::wanted(&make)?;
    for candidate in [trained.clone(), PathBuf::from(SHIPPED_DETECTOR)] {
        if wanted.matches(&candidate) {
            eprintln!(
                "reusing {} (made by the current renderer with these settings)",
                candidate.display()
            );
            return Ok(candidate);
        }
    }
    eprintln!(
        "no detector matches the renderer: rendering {} images and training one into {} (about {:.0} minutes on 2 cores)",
        make.frames,
        trained.display(),
        make.expected_minutes()
    );
    detector_cmd::make(&make)
}

/// Whether `ds` was collected on the simulator with the sweep `wanted`.
fn collected_with(ds: &Dataset, wanted: &sampler_dataset::CollectConfig) -> bool {
    matches!(
        &ds.meta().source,
        sampler_dataset::DatasetSource::Collected { config, .. } if config == wanted
    )
}

/// The dataset at `dataset` when it was collected with `wanted`; else a
/// fresh collection with `collect` (a dataset of another sweep, an older
/// default or the user's, is first moved to `<dataset>.previous`).
fn dataset_for(
    dataset: &std::path::Path,
    wanted: &sampler_dataset::CollectConfig,
    collect: &CollectArgs,
) -> Result<Dataset> {
    match Dataset::load(dataset) {
        Ok(ds) if collected_with(&ds, wanted) => {
            eprintln!(
                "reusing {} ({} frames)",
                dataset.display(),
                ds.frames().len()
            );
            return Ok(ds);
        }
        Ok(_) => {
            let mut aside = dataset.as_os_str().to_owned();
            aside.push(".previous");
            let aside = PathBuf::from(aside);
            if aside.exists() {
                std::fs::remove_dir_all(&aside)
                    .with_context(|| format!("cannot remove {}", aside.display()))?;
            }
            std::fs::rename(dataset, &aside)
                .with_context(|| format!("cannot move {} aside", dataset.display()))?;
            eprintln!(
                "{} was collected with other settings than the demo's: moved to {}; collecting anew",
                dataset.display(),
                aside.display()
            );
        }
        Err(_) => {}
    }
    collect_cmd(collect)?;
    Ok(Dataset::load(dataset)?)
}

/// Trains the demo's learned distance of `ds` into `model`, unless
/// `model` was trained on this dataset with these settings (and no
/// `--retrain`).
fn model_for(
    a: &DemoArgs,
    ds: &Dataset,
    dataset: &std::path::Path,
    model: &std::path::Path,
) -> Result<()> {
    let checksum = format!("{:016x}", ds.checksum());
    let training = TrainArgs {
        epochs: a.epochs,
        batch_size: a.batch_size,
        max_pairs: a.max_pairs,
        ..TrainArgs::demo(dataset.to_path_buf(), model.to_path_buf(), 42)
    };
    if !a.retrain && model_cmd::trained(&training, &checksum, ds.meta().n_keypoints).is_some() {
        eprintln!("reusing {} (trained on this dataset)", model.display());
        Ok(())
    } else {
        model_cmd::train(&training).map(drop)
    }
}

pub fn run(a: &DemoArgs) -> Result<()> {
    let t = Instant::now();
    if a.softarm_only {
        if !cfg!(feature = "softarm") {
            anyhow::bail!(
                "this planner-app was built without the soft arm; rebuild with `--features softarm`"
            );
        }
        eprintln!("[1/1] the soft arm: collection, learned distance, study");
        soft_arm_section(a)?;
        outln!(
            "the soft arm's section finished in {:.1} s; report: {}/softarm/softarm.md",
            t.elapsed().as_secs_f64(),
            a.out.display()
        );
        return Ok(());
    }
    let dataset = a.data.join("dataset");
    let model = a.data.join("model.pt");
    let soft_arm = cfg!(feature = "softarm") && !a.no_softarm;
    let steps = 3 + usize::from(!a.no_vision) + usize::from(soft_arm);
    eprintln!("[1/{steps}] dataset");
    let ds = dataset_for(
        &dataset,
        &kspace_sim::panda::SimCollect::default().collect,
        &CollectArgs::defaults(dataset.clone()),
    )?;
    eprintln!("[2/{steps}] learned distance");
    model_for(a, &ds, &dataset, &model)?;
    let detector = if a.no_vision {
        PathBuf::from(SHIPPED_DETECTOR)
    } else {
        eprintln!("[3/{steps}] keypoint detector");
        detector_for(&a.data, a.detector.as_ref())?
    };
    let paper_step = if soft_arm { steps - 1 } else { steps };
    eprintln!("[{paper_step}/{steps}] roadmaps, planning and control experiments");
    experiment_cmd::run(&ExperimentArgs {
        dataset,
        model,
        detector,
        ..demo_experiment(a)
    })?;
    if soft_arm {
        eprintln!("[{steps}/{steps}] the soft arm: collection, learned distance, study");
        soft_arm_section(a)?;
    }
    outln!(
        "demo finished in {:.1} s; report: {}/report.md{}",
        t.elapsed().as_secs_f64(),
        a.out.display(),
        if soft_arm {
            format!(", the soft arm's: {}/softarm/softarm.md", a.out.display())
        } else {
            String::new()
        }
    );
    Ok(())
}

/// The paper's study as the demo runs it.
fn demo_experiment(a: &DemoArgs) -> ExperimentArgs {
    ExperimentArgs {
        which: "paper".into(),
        out: a.out.clone(),
        dataset: a.data.join("dataset"),
        model: a.data.join("model.pt"),
        scenes: PathBuf::from("fixtures/scenes"),
        seed: 7,
        seeds: 10,
        table2_pairs: 100,
        free_trials: 16,
        obstacle_trials: 10,
        noise_px: 0.5,
        exact_learned: a.exact_learned,
        vision: !a.no_vision,
        detector: PathBuf::from(SHIPPED_DETECTOR),
        min_confidence: crate::devices::DEFAULT_MIN_CONFIDENCE,
        workers: 2,
        jacobian_stride: servo_adaptive::ServoConfig::default().jacobian_stride,
        densify_px: servo_adaptive::ServoConfig::default().densify_px,
        runaway_ratio: servo_adaptive::ServoConfig::default().runaway_ratio,
        sim_profile: kspace_sim::panda::SimProfile::Paper,
        no_track: false,
        thin_arm: false,
        margin_px: None,
        no_envelope: false,
        no_table: false,
        learned_image_neighbours: None,
        protocol: experiment_cmd::ProtocolArg::Ours,
        multi_starts: experiment_cmd::MultiStartsArg::Anywhere,
        training_seeds: 5,
        softarm_pairs: 10,
        softarm_disc_px: 8.0,
        softarm_any_disc: false,
        softarm_k: None,
    }
}

/// The soft arm's section: its default sweep into DATA/softarm/dataset
/// and its learned distance into DATA/softarm/model.pt (each reused when
/// its inputs are unchanged), then its study at one pair a seed (20
/// trials a roadmap; `experiment softarm` runs 10 pairs) into OUT/softarm.
#[cfg(feature = "softarm")]
fn soft_arm_section(a: &DemoArgs) -> Result<()> {
    let dir = a.data.join("softarm");
    let dataset = dir.join("dataset");
    let model = dir.join("model.pt");
    let ds = dataset_for(
        &dataset,
        &kspace_sim::softarm::SoftArmCollect::default().collect,
        &CollectArgs::soft_arm(dataset.clone()),
    )?;
    model_for(a, &ds, &dataset, &model)?;
    experiment_cmd::run(&ExperimentArgs {
        which: "softarm".into(),
        out: a.out.join("softarm"),
        dataset,
        model,
        seeds: 10,
        softarm_pairs: 1,
        vision: false,
        ..demo_experiment(a)
    })
}

#[cfg(not(feature = "softarm"))]
fn soft_arm_section(_: &DemoArgs) -> Result<()> {
    Ok(())
}
