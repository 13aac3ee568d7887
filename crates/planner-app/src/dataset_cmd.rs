//! `planner-app dataset ...`: collect, info, export, import.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use hal_panda::SimCollect;
use sampler_dataset::{Dataset, DatasetSummary, PairConfig, json, kpdg, training_pairs};

use crate::common::bar;

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Collect a dataset on the simulated Panda (the paper's eq. 1 sweep of joints 2, 4, 6).
    Collect(CollectArgs),
    /// Print a dataset's one-screen summary.
    Info {
        /// Dataset folder (or its dataset.kspd).
        data: PathBuf,
    },
    /// Export a dataset as JSON (camera, keypoint links and offsets, frames).
    Export {
        /// Dataset folder (or file).
        data: PathBuf,
        /// The JSON file to write.
        #[arg(long)]
        json: PathBuf,
    },
    /// Import a dataset from our JSON export or a KPDataGenerator folder.
    Import(ImportArgs),
}

#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Output folder (gets dataset.kspd and summary.txt).
    #[arg(long, default_value = "data/dataset")]
    out: PathBuf,
    /// A small dataset (about 3,000 frames) for quick looks and tests.
    #[arg(long)]
    small: bool,
    /// Frames to record (default: 40,000, about 2,800 roadmap nodes).
    #[arg(long)]
    frames: Option<usize>,
    /// Every K-th kept frame becomes a roadmap node.
    #[arg(long)]
    subsample: Option<usize>,
    /// Gaussian keypoint noise, pixels (standard deviation).
    #[arg(long, default_value_t = 0.0)]
    noise_px: f64,
    /// Seed of the keypoint noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write a JSON export next to the dataset.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// Our JSON export to import.
    #[arg(long, conflicts_with = "kpdg")]
    json: Option<PathBuf>,
    /// A KPDataGenerator folder of per-image keypoint JSON files.
    #[arg(long)]
    kpdg: Option<PathBuf>,
    /// Time between consecutive KPDataGenerator ids, seconds.
    #[arg(long, default_value_t = 1.0 / 15.0)]
    frame_period_secs: f64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

impl CollectArgs {
    /// The defaults, writing to `out`.
    pub fn defaults(out: PathBuf) -> Self {
        Self {
            out,
            small: false,
            frames: None,
            subsample: None,
            noise_px: 0.0,
            seed: 0,
            json: false,
        }
    }
}

pub fn run(cmd: DatasetCommand) -> Result<()> {
    match cmd {
        DatasetCommand::Collect(a) => collect_cmd(&a),
        DatasetCommand::Info { data } => {
            let ds = Dataset::load(&data)?;
            print_summary(&ds);
            Ok(())
        }
        DatasetCommand::Export { data, json: out } => {
            let ds = Dataset::load(&data)?;
            json::export(&ds, &out)?;
            println!("wrote {} ({} frames)", out.display(), ds.frames().len());
            Ok(())
        }
        DatasetCommand::Import(a) => {
            let ds = match (&a.json, &a.kpdg) {
                (Some(j), None) => json::import(j)?,
                (None, Some(dir)) => {
                    let (ds, report) = kpdg::import(dir, a.frame_period_secs, &[1, 3, 5])?;
                    println!(
                        "read {} keypoint files: {} skipped for invisible keypoints, {} with velocities",
                        report.files, report.skipped_invisible, report.with_velocities
                    );
                    ds
                }
                _ => bail!("give exactly one of --json FILE or --kpdg DIR"),
            };
            let file = ds.save(&a.out)?;
            println!("wrote {}", file.display());
            print_summary(&ds);
            Ok(())
        }
    }
}

pub fn collect_cmd(a: &CollectArgs) -> Result<()> {
    let mut sim = if a.small {
        SimCollect::small()
    } else {
        SimCollect::default()
    };
    sim.sim.noise_px = a.noise_px;
    sim.sim.seed = a.seed;
    if let Some(f) = a.frames {
        sim.collect.n_frames = f;
    }
    if let Some(s) = a.subsample {
        sim.collect.subsample = s;
    }
    let cfg = &sim.collect;
    let pb = bar(cfg.n_frames as u64, "collecting");
    let t = std::time::Instant::now();
    let (ds, drops) = sim.run(|done, _| pb.set_position(done as u64))?;
    pb.finish_and_clear();
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let file = ds.save(&a.out)?;
    let summary = DatasetSummary::of(&ds);
    let n_pairs = training_pairs(&ds, &PairConfig::default()).map_or(0, |p| p.len());
    let text = format!(
        "collected {} frames in {:.2} s: kept {}, dropped {} (out of view {}, below the table line {})\n\
         training pairs (consecutive + chained, both directions): {n_pairs}\n{summary}",
        cfg.n_frames,
        t.elapsed().as_secs_f64(),
        ds.frames().len(),
        drops.out_of_view + drops.below_table,
        drops.out_of_view,
        drops.below_table,
    );
    std::fs::write(a.out.join("summary.txt"), &text)
        .with_context(|| format!("cannot write {}/summary.txt", a.out.display()))?;
    print!("{text}");
    println!("wrote {}", file.display());
    if a.json {
        let path = a.out.join("dataset.json");
        json::export(&ds, &path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn print_summary(ds: &Dataset) {
    print!("{}", DatasetSummary::of(ds));
    let n_pairs = training_pairs(ds, &PairConfig::default()).map_or(0, |p| p.len());
    println!("training pairs (default config): {n_pairs}");
    match &ds.meta().camera {
        Some(c) => {
            let i = c.intrinsics();
            println!(
                "camera {}x{} fx {:.1} fy {:.1} cx {:.1} cy {:.1}",
                i.width, i.height, i.fx, i.fy, i.cx, i.cy
            );
        }
        None => println!("camera: unknown"),
    }
}
