//! The scale benchmark's plot: build and query times of the image roadmap
//! against its node count, from the figures `examples/scale.rs` printed
//! (a CSV of `nodes,build_s,query_found_ms,query_blocked_ms`), drawn with
//! [`kspace_study::charts::scaling`] into a PNG.
//!
//! ```text
//! cargo run -p kspace-study --example scale_plot -- docs/data/scale.csv docs/img/scale.png
//! ```

use std::io::BufWriter;

use anyhow::{Context, Result, bail};

use kspace_study::charts::{ScalePoint, scaling};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [csv, png] = args.as_slice() else {
        bail!("usage: scale_plot SCALE.csv OUT.png");
    };
    let mut points = Vec::new();
    let mut reader = csv::Reader::from_path(csv).with_context(|| format!("cannot read {csv}"))?;
    for row in reader.deserialize() {
        let p: ScalePoint = row.with_context(|| format!("{csv}: a malformed row"))?;
        points.push(p);
    }
    let chart = scaling(
        &points,
        "Image roadmap at scale (k = 25, 2 cores)",
        720,
        420,
    )?;
    let file = std::fs::File::create(png).with_context(|| format!("cannot write {png}"))?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), chart.width, chart.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder
        .write_header()
        .and_then(|mut w| w.write_image_data(&chart.rgb))
        .with_context(|| format!("cannot write {png}"))?;
    println!("wrote {png} ({} sizes)", points.len());
    Ok(())
}
