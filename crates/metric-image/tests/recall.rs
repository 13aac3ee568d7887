//! The HNSW search's recall against exact search on a dataset of the
//! authors' size (about 2,800 nodes, k = 25).

use kspace_types::KNearest;
use metric_image::{HnswKnn, ImageExactKnn};

#[test]
fn hnsw_recall_at_25_on_authors_size_dataset() {
    let (ds, _) = kspace_sim::panda::SimCollect::default()
        .run(|_, _| {})
        .expect("collects");
    let nodes = ds.node_samples();
    assert!(nodes.len() > 2_500, "{} nodes", nodes.len());
    let k = 25;
    let exact = ImageExactKnn.k_nearest(&nodes, k).expect("exact");
    let approx = HnswKnn::default().k_nearest(&nodes, k).expect("hnsw");
    let mut hits = 0usize;
    let mut total = 0usize;
    for (e, a) in exact.iter().zip(&approx) {
        let ids: std::collections::HashSet<usize> = a.iter().map(|p| p.0).collect();
        hits += e.iter().filter(|p| ids.contains(&p.0)).count();
        total += e.len();
    }
    let recall = hits as f64 / total as f64;
    println!("HNSW recall@{k} on {} nodes: {recall:.4}", nodes.len());
    assert!(recall >= 0.99, "recall@{k} = {recall:.4}");
}
