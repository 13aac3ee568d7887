//! Times the planner on the study's own queries and on cluttered scenes:
//! mean, 95th percentile and worst per roadmap, node and state endpoints.
//!
//! `cargo run --release -p kspace-study --example query_times [-- SEEDS]`
//! (reads `data/dataset` and `data/model.pt`, made by `cargo xtask demo`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use kspace_study::paper::{Group, Inputs, MetricKind, Quiet, StudyConfig};
use kspace_study::queries::{Endpoints, Query, StudyQueries};
use kspace_study::stats::quantile;

fn main() -> Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let seeds: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()
        .context("SEEDS must be a count")?
        .unwrap_or(10);
    metric_learned::set_threads(2);
    let inputs = Inputs {
        dataset: sampler_dataset::Dataset::load(&root.join("data/dataset"))?,
        model: root.join("data/model.pt"),
        scenes: root.join("fixtures/scenes"),
    };
    let cfg = StudyConfig {
        seeds: (7..7 + seeds).collect(),
        ..StudyConfig::default()
    };
    let t = Instant::now();
    let q = StudyQueries::new(&cfg, &inputs, &Quiet)?;
    println!("set-up {:.1} s", t.elapsed().as_secs_f64());
    for kind in MetricKind::ALL {
        let rm = q.roadmap(kind);
        println!(
            "{}: {} nodes, {} edges, {} landmarks",
            kind.name(),
            rm.n_nodes(),
            rm.n_directed_edges(),
            rm.n_landmarks()
        );
    }
    let trials = q.trials();
    let among: Vec<Query> = trials
        .iter()
        .filter(|t| t.group != Some(Group::ObstacleFree))
        .cloned()
        .collect();
    let (clutter, cluttered) = q.cluttered(20, 5, 10, 1)?;
    for (what, set) in [
        ("study, obstacle scenes", &among),
        ("study, every trial", &trials),
        ("cluttered (20 scenes x 5 obstacles)", &cluttered),
    ] {
        for endpoints in [Endpoints::Nodes, Endpoints::States] {
            println!("{what}, {endpoints:?}, {} queries:", set.len());
            for kind in MetricKind::ALL {
                let (mut secs, mut searches, mut failed) = (Vec::new(), Vec::new(), 0);
                let mut failed_secs = 0.0;
                let (mut node_checks, mut edge_checks) = (0, 0);
                for query in set {
                    let t = Instant::now();
                    let r = q.plan(query, kind, endpoints, &clutter);
                    secs.push(t.elapsed().as_secs_f64() * 1e3);
                    match r {
                        Ok(p) => {
                            searches.push(p.searches as f64);
                            node_checks += p.nodes_checked;
                            edge_checks += p.edges_checked;
                        }
                        Err(_) => {
                            failed += 1;
                            failed_secs += secs.last().copied().unwrap_or(0.0);
                        }
                    }
                }
                let mean = secs.iter().sum::<f64>() / secs.len() as f64;
                let worst = secs.iter().copied().fold(0.0, f64::max);
                println!(
                    "  {:8} mean {mean:7.3} ms  p95 {:7.3} ms  worst {worst:8.3} ms  searches mean {:6.1} max {:5}  no path {failed} (mean {:.3} ms)  checks a path: nodes {:.0} edges {:.0}",
                    kind.name(),
                    quantile(&sorted(&secs), 0.95),
                    searches.iter().sum::<f64>() / searches.len().max(1) as f64,
                    searches.iter().copied().fold(0.0, f64::max),
                    failed_secs / f64::from(failed.max(1)),
                    node_checks as f64 / searches.len().max(1) as f64,
                    edge_checks as f64 / searches.len().max(1) as f64,
                );
            }
        }
    }
    Ok(())
}

fn sorted(v: &[f64]) -> Vec<f64> {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v
}
