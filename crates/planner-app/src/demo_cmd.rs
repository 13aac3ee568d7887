//! `planner-app demo`: the whole pipeline on the simulator, reusing the
//! steps whose inputs are unchanged.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args;

use metric_learned::ModelCard;
use sampler_dataset::Dataset;

use crate::dataset_cmd::{CollectArgs, collect_cmd};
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
    #[arg(long, default_value_t = 60_000)]
    pub max_pairs: usize,
    /// Training epochs at most.
    #[arg(long, default_value_t = 60)]
    pub epochs: usize,
    /// Training batch size.
    #[arg(long, default_value_t = 128)]
    pub batch_size: usize,
    /// Also time the exact learned k-nearest (about a minute more).
    #[arg(long)]
    pub exact_learned: bool,
}

pub fn run(a: &DemoArgs) -> Result<()> {
    let t = Instant::now();
    let dataset = a.data.join("dataset");
    let model = a.data.join("model.pt");
    eprintln!("[1/3] dataset");
    let ds = match Dataset::load(&dataset) {
        Ok(ds) => {
            eprintln!(
                "reusing {} ({} frames)",
                dataset.display(),
                ds.frames().len()
            );
            ds
        }
        Err(_) => {
            collect_cmd(&CollectArgs::defaults(dataset.clone()))?;
            Dataset::load(&dataset)?
        }
    };
    eprintln!("[2/3] learned distance");
    let checksum = format!("{:016x}", ds.checksum());
    let card = ModelCard::read(&ModelCard::path_for(&model)).ok();
    if !a.retrain
        && model.exists()
        && card
            .as_ref()
            .is_some_and(|c| c.dataset_checksum == checksum)
    {
        eprintln!("reusing {} (trained on this dataset)", model.display());
    } else {
        model_cmd::train(&TrainArgs {
            dataset: dataset.clone(),
            out: model.clone(),
            epochs: a.epochs,
            batch_size: a.batch_size,
            lr: 0.005,
            patience: 10,
            seed: 42,
            max_pairs: a.max_pairs,
            chains_per_frame: 3,
            max_chain_steps: 20_000,
            threads: None,
        })?;
    }
    eprintln!("[3/3] roadmaps, planning and control experiments");
    experiment_cmd::run(&ExperimentArgs {
        which: "paper".into(),
        out: a.out.clone(),
        dataset,
        model,
        scenes: PathBuf::from("fixtures/scenes"),
        seed: 7,
        noise_px: 0.5,
        exact_learned: a.exact_learned,
        vision: false,
        detector: PathBuf::from("fixtures/detector/panda-sim.pt"),
        min_confidence: 0.5,
        workers: 2,
        jacobian_stride: servo_adaptive::ServoConfig::default().jacobian_stride,
    })?;
    println!(
        "demo finished in {:.1} s; report: {}/report.md",
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}
