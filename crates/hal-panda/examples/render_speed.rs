//! Times the rendered camera: `cargo run --release -p hal-panda --example render_speed`.

use hal_panda::render::{RenderConfig, Renderer};
use hal_panda::{SimConfig, SimPanda, default_camera};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let sim = SimPanda::new(SimConfig::default())?;
    let q = sim.ground_truth().q_rad;
    for (name, cfg) in [
        ("default (noise, light, table)", RenderConfig::default()),
        (
            "no noise",
            RenderConfig {
                noise_levels: 0.0,
                ..RenderConfig::default()
            },
        ),
        (
            "blur x3",
            RenderConfig {
                blur_samples: 3,
                ..RenderConfig::default()
            },
        ),
    ] {
        let r = Renderer::new(default_camera(), cfg)?;
        let n = 30;
        let t = std::time::Instant::now();
        for i in 0..n {
            std::hint::black_box(r.render(i, 0.0, &q, &[0.0; 7]));
        }
        println!(
            "{name}: {:.1} ms a frame ({} triangles)",
            t.elapsed().as_secs_f64() * 1e3 / n as f64,
            r.n_triangles()
        );
    }
    Ok(())
}
