//! The planner on the study's own queries (issue 11's query targets):
//! the obstacle-scene trials of `experiment paper` (seeds 7-16, the arm's
//! measured width, the margins and the table, as the study plans them)
//! and cluttered scenes (20 scenes of 5 obstacles on the arm's links, 10
//! pairs each), node and state endpoints, every roadmap.
//!
//! Each iteration plans the next query in turn, so the mean is the mean
//! over the queries. Needs `data/dataset` and `data/model.pt` (`cargo xtask
//! demo`); without them it says so and measures nothing.
//! `cargo run --release -p kspace-study --example query_times` prints the
//! 95th percentile and the worst query too.

#![allow(missing_docs)] // criterion's macros generate undocumented items

use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use kspace_study::paper::{Group, Inputs, MetricKind, Quiet, StudyConfig};
use kspace_study::queries::{Endpoints, Query, StudyQueries};

fn bench(c: &mut Criterion) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let (dataset, model) = (root.join("data/dataset"), root.join("data/model.pt"));
    if !dataset.exists() || !model.exists() {
        eprintln!("no data/dataset or data/model.pt: run `cargo xtask demo` first");
        return;
    }
    metric_learned::set_threads(2);
    let inputs = Inputs {
        dataset: sampler_dataset::Dataset::load(&dataset).expect("dataset loads"),
        model,
        scenes: root.join("fixtures/scenes"),
    };
    let q = StudyQueries::new(&StudyConfig::default(), &inputs, &Quiet).expect("study set-up");
    let among: Vec<Query> = q
        .trials()
        .into_iter()
        .filter(|t| t.group != Some(Group::ObstacleFree))
        .collect();
    let (clutter, cluttered) = q.cluttered(20, 5, 10, 1).expect("cluttered scenes");
    for (name, set) in [("study_obstacles", &among), ("cluttered", &cluttered)] {
        let mut g = c.benchmark_group(format!("query_{name}"));
        for kind in MetricKind::ALL {
            for (ends, label) in [(Endpoints::Nodes, "nodes"), (Endpoints::States, "states")] {
                let mut i = 0;
                g.bench_function(format!("{}_{label}", kind.name()), |b| {
                    b.iter(|| {
                        let r = q.plan(&set[i % set.len()], kind, ends, &clutter);
                        i += 1;
                        r.is_ok()
                    })
                });
            }
        }
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
