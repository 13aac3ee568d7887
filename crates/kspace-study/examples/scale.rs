//! Roadmaps at scale: a simulated collection `FACTOR` times the default
//! length (40,000 frames: about 2,800 nodes), optionally resampled to
//! more keypoints; the image roadmap built, saved, loaded and queried in
//! cluttered scenes; optionally the learned roadmap (fast k-nearest).
//! Prints times and the process's peak memory, so run one size a process:
//!
//! ```text
//! cargo run --release -p kspace-study --example scale -- FACTOR [--keypoints K] [--learned] [--hnsw] [--no-image-queries] [--thin-px R] [--csv docs/data/scale.csv]
//! ```
//!
//! `--thin-px R` also builds the image roadmap over the nodes thinned to
//! no two closer than `R` px ([`metric_image::thin`]) and runs the same
//! state-endpoint queries on it: their times, and their path lengths
//! against the full roadmap's.
//!
//! `--learned` reads `data/model.pt` (9 keypoints only). `--csv` writes
//! the image roadmap's row (node count, build seconds, mean node-endpoint
//! query with a path and proving none, ms) into the table that
//! `scale_plot` draws, replacing the row of the same node count.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use collision_polygon::{CheckMode, Obstacle, PolygonChecker, Scene, Shape};
use kspace_types::{ImageState, KNearest, Metric, Sample};
use lazy_prm::{BuildConfig, Endpoint, Roadmap};
use metric_image::{HnswKnn, ImageExactKnn, ImageMetric};
use metric_learned::{LearnedFastKnn, LearnedMetric};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let factor: usize = args
        .first()
        .context("usage: scale FACTOR [--keypoints K] [--learned] [--hnsw] [--no-image-queries] [--thin-px R] [--csv FILE]")?
        .parse()
        .context("FACTOR must be a whole number")?;
    if !(1..=200).contains(&factor) {
        bail!("FACTOR {factor} must lie in 1..=200");
    }
    let keypoints: Option<usize> = flag_value(&args, "--keypoints", "a count")?;
    let learned = args.iter().any(|a| a == "--learned");
    let hnsw = args.iter().any(|a| a == "--hnsw");
    let image_queries = !args.iter().any(|a| a == "--no-image-queries");
    let thin_px: Option<f64> = flag_value(&args, "--thin-px", "a distance in pixels")?;
    let csv: Option<PathBuf> = flag_value(&args, "--csv", "a file")?;
    if csv.is_some() && (keypoints.is_some() || !image_queries || hnsw || thin_px.is_some()) {
        bail!(
            "--csv records the default image roadmap (nine keypoints, exact k-nearest, queries run): drop --keypoints, --hnsw, --thin-px and --no-image-queries"
        );
    }
    if let Some(csv) = &csv {
        // A table that cannot take the row is an error now, not after the run.
        read_rows(csv)?;
    }

    let t = Instant::now();
    let mut collect = kspace_sim::panda::SimCollect::default();
    collect.collect.n_frames *= factor;
    let ds = collect.run(|_, _| {})?.0;
    let mut nodes = ds.node_samples();
    drop(ds);
    if let Some(k) = keypoints {
        nodes = nodes
            .into_iter()
            .map(|s| resample(&s, k))
            .collect::<Result<_>>()?;
    }
    println!(
        "collected {} nodes of {} keypoints in {:.1} s",
        nodes.len(),
        nodes[0].image.n_keypoints(),
        t.elapsed().as_secs_f64()
    );

    let knn: &dyn KNearest<Sample> = if hnsw {
        &HnswKnn::default()
    } else {
        &ImageExactKnn
    };
    let t = Instant::now();
    drop(knn.k_nearest(&nodes, 25)?);
    println!(
        "image k-nearest (k = 25) alone: {:.2} s",
        t.elapsed().as_secs_f64()
    );
    let t = Instant::now();
    let rm = Roadmap::build(nodes.clone(), &ImageMetric, knn, BuildConfig::default())?;
    let build = t.elapsed().as_secs_f64();
    let mut again = rm.clone();
    let t = Instant::now();
    again.set_landmarks(lazy_prm::DEFAULT_LANDMARKS);
    let landmarks = t.elapsed().as_secs_f64();
    drop(again);
    println!(
        "image roadmap ({}): {} directed edges, built in {build:.2} s ({landmarks:.2} s of it the landmarks)",
        if hnsw { "HNSW" } else { "exact" },
        rm.n_directed_edges(),
    );
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("scale.kspr");
    let t = Instant::now();
    rm.save(&path)?;
    let save = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let back: Roadmap<Sample> = Roadmap::load(&path)?;
    println!(
        "saved {:.0} MB in {save:.2} s, loaded (and validated) in {:.2} s",
        std::fs::metadata(&path)?.len() as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    drop(back);

    if image_queries {
        let (found_ms, blocked_ms, full_costs) =
            report_queries("image", &rm, &ImageMetric, &nodes, true)?;
        if let Some(min_px) = thin_px {
            let kept = metric_image::thin(&nodes, min_px)?;
            let thinned: Vec<Sample> = kept.iter().map(|&i| nodes[i].clone()).collect();
            let t = Instant::now();
            let small = Roadmap::build(thinned, &ImageMetric, knn, BuildConfig::default())?;
            println!(
                "thinned to {} nodes (none closer than {min_px} px) in {:.2} s of thinning and building",
                small.n_nodes(),
                t.elapsed().as_secs_f64()
            );
            // The same scenes and state endpoints as above (drawn from
            // the full node set).
            let (_, _, costs) =
                report_queries("thinned image", &small, &ImageMetric, &nodes, false)?;
            let (mut ratios, mut only_full, mut only_thinned) = (Vec::new(), 0, 0);
            for (full, thinned) in full_costs.iter().zip(&costs) {
                match (full, thinned) {
                    (Some(a), Some(b)) => ratios.push(b / a),
                    (Some(_), None) => only_full += 1,
                    (None, Some(_)) => only_thinned += 1,
                    (None, None) => {}
                }
            }
            ratios.sort_by(f64::total_cmp);
            println!(
                "thinned paths against the full roadmap's: {} found by both, length ratio mean {:.3}, median {:.3}, worst {:.3}; {only_full} found only by the full roadmap, {only_thinned} only by the thinned",
                ratios.len(),
                ratios.iter().sum::<f64>() / ratios.len().max(1) as f64,
                ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN),
                ratios.last().copied().unwrap_or(f64::NAN),
            );
        }
        if let Some(csv) = &csv {
            write_row(csv, nodes.len(), build, found_ms, blocked_ms)?;
            println!(
                "wrote the row for {} nodes into {}",
                nodes.len(),
                csv.display()
            );
        }
    }
    drop(rm);

    if learned {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
        metric_learned::set_threads(2);
        let metric =
            LearnedMetric::load(&root.join("data/model.pt"), nodes[0].image.n_keypoints())?;
        let t = Instant::now();
        let mut rm = Roadmap::build(
            nodes.clone(),
            &metric,
            &LearnedFastKnn::new(&metric),
            BuildConfig::default(),
        )?;
        println!(
            "learned roadmap (fast): {} directed edges, built in {:.1} s",
            rm.n_directed_edges(),
            t.elapsed().as_secs_f64()
        );
        rm.set_insertion_candidates(Some(512));
        report_queries("learned", &rm, &metric, &nodes, true)?;
    }
    println!("peak memory {:.2} GB", peak_rss_gb());
    Ok(())
}

/// `k` points at equal arc length along the state's keypoint chain.
fn resample(s: &Sample, k: usize) -> Result<Sample> {
    let pts: Vec<[f64; 2]> = s.image.points().collect();
    let lens: Vec<f64> = pts
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .collect();
    let total: f64 = lens.iter().sum();
    let mut out = Vec::with_capacity(k);
    for i in 0..k {
        let mut at = total * i as f64 / (k - 1).max(1) as f64;
        let mut seg = 0;
        while seg + 1 < lens.len() && at > lens[seg] {
            at -= lens[seg];
            seg += 1;
        }
        let t = if lens[seg] > 0.0 {
            (at / lens[seg]).min(1.0)
        } else {
            0.0
        };
        let (a, b) = (pts[seg], pts[seg + 1]);
        out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
    }
    Ok(Sample {
        image: ImageState::new(&out)?,
        joints_rad: s.joints_rad.clone(),
    })
}

const HEADER: &str = "nodes,build_s,query_found_ms,query_blocked_ms";

/// The rows of the scale table at `path` (none when it does not exist yet),
/// with their node counts.
fn read_rows(path: &std::path::Path) -> Result<Vec<(usize, String)>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let mut lines = text.lines();
    if let Some(h) = lines.next()
        && h.trim() != HEADER
    {
        bail!(
            "{} starts {h:?}, not the scale table's header {HEADER:?}",
            path.display()
        );
    }
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|line| {
            let n: usize = line
                .split(',')
                .next()
                .and_then(|v| v.trim().parse().ok())
                .with_context(|| {
                    format!("{}: the row {line:?} has no node count", path.display())
                })?;
            Ok((n, line.to_owned()))
        })
        .collect()
}

/// Puts the row `nodes,build_s,query_found_ms,query_blocked_ms` into the
/// table at `path` (made with its header when missing), replacing a row of
/// the same node count, rows in node order.
fn write_row(
    path: &std::path::Path,
    nodes: usize,
    build_s: f64,
    found_ms: f64,
    blocked_ms: f64,
) -> Result<()> {
    let mut rows = read_rows(path)?;
    rows.retain(|(n, _)| *n != nodes);
    rows.push((
        nodes,
        format!("{nodes},{build_s:.2},{found_ms:.2},{blocked_ms:.2}"),
    ));
    rows.sort_by_key(|(n, _)| *n);
    let mut out = format!("{HEADER}\n");
    for (_, r) in rows {
        out.push_str(&r);
        out.push('\n');
    }
    std::fs::write(path, out).with_context(|| format!("cannot write {}", path.display()))
}

/// 100 queries between random free nodes in 10 cluttered scenes (4
/// obstacles on the links of random poses) drawn from `nodes`, with node
/// endpoints (when `node_endpoints`: `nodes` must then be `rm`'s) and
/// with state endpoints. Returns the node-endpoint means (ms, with a path
/// and proving none) and each state-endpoint query's path cost.
fn report_queries(
    name: &str,
    rm: &Roadmap<Sample>,
    metric: &dyn Metric<Sample>,
    nodes: &[Sample],
    node_endpoints: bool,
) -> Result<(f64, f64, Vec<Option<f64>>)> {
    let mut node_means = (f64::NAN, f64::NAN);
    let mut costs = Vec::new();
    for states in [false, true] {
        // The same scenes and endpoints for both kinds of endpoint.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        if !states && !node_endpoints {
            continue;
        }
        let mut secs = Vec::new();
        let mut cache = rm.edge_cache();
        let (mut failed, mut failed_ms) = (0, 0.0);
        let mut scenes = 0;
        while scenes < 10 {
            let obstacles = (0..4)
                .map(|_| {
                    let pose = &nodes[rng.random_range(0..nodes.len())].image;
                    // Past the links every pose shares at the base.
                    let i = rng.random_range(pose.n_keypoints() / 3..pose.n_keypoints());
                    let (a, b) = (pose.point(i - 1), pose.point(i));
                    Obstacle {
                        shape: Shape::Circle {
                            center: [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
                            radius: rng.random_range(10.0..30.0),
                        },
                        margin_px: None,
                        name: None,
                    }
                })
                .collect();
            let scene = Scene {
                image_size: [640, 480],
                safety_margin_px: 10.0,
                obstacles,
            };
            let checker = PolygonChecker::new(&scene, CheckMode::Swept)?;
            let free: Vec<usize> = (0..nodes.len())
                .filter(|&i| !checker.state_hits(&nodes[i].image, 0.0))
                .collect();
            if free.len() < nodes.len() / 20 {
                continue; // too cluttered: draw again
            }
            scenes += 1;
            let mut found = 0;
            while found < 10 {
                let (s, g) = (
                    free[rng.random_range(0..free.len())],
                    free[rng.random_range(0..free.len())],
                );
                if s == g {
                    continue;
                }
                found += 1;
                let (a, b) = if states {
                    (
                        Endpoint::State(nodes[s].clone()),
                        Endpoint::State(nodes[g].clone()),
                    )
                } else {
                    (Endpoint::Node(s), Endpoint::Node(g))
                };
                // Nothing known a query, as the study plans: one cache,
                // cleared (its cost in the time).
                let t = Instant::now();
                cache.clear();
                let r = rm.query(&a, &b, metric, &checker, &mut cache);
                let ms = t.elapsed().as_secs_f64() * 1e3;
                secs.push(ms);
                if states {
                    costs.push(r.as_ref().ok().map(|p| p.cost));
                }
                if r.is_err() {
                    failed += 1;
                    failed_ms += ms;
                }
            }
        }
        let mean = secs.iter().sum::<f64>() / secs.len() as f64;
        let worst = secs.iter().copied().fold(0.0, f64::max);
        let found = secs.len() - failed;
        let found_ms = (secs.iter().sum::<f64>() - failed_ms) / found.max(1) as f64;
        let blocked_ms = failed_ms / failed.max(1) as f64;
        if !states {
            node_means = (found_ms, blocked_ms);
        }
        println!(
            "{name} queries, {} endpoints: mean {mean:.2} ms, worst {worst:.2} ms; {found} paths found, mean {:.2} ms; {failed} proved blocked, mean {:.2} ms",
            if states { "state" } else { "node" },
            found_ms,
            blocked_ms,
        );
    }
    Ok((node_means.0, node_means.1, costs))
}

/// The value after `flag` in `args`, parsed; `None` without the flag.
fn flag_value<T: std::str::FromStr>(args: &[String], flag: &str, what: &str) -> Result<Option<T>> {
    args.iter()
        .position(|a| a == flag)
        .map(|i| -> Result<T> {
            args.get(i + 1)
                .with_context(|| format!("{flag} needs {what}"))?
                .parse()
                .map_err(|_| anyhow::anyhow!("{flag} must be {what}"))
        })
        .transpose()
}

/// The process's peak resident memory, GB (Linux; 0 elsewhere).
fn peak_rss_gb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1e6)
}
