//! Times the rendered camera: `cargo run --release -p kspace-sim --example render_speed`.

use kspace_sim::panda::render::{RenderConfig, Renderer};
use kspace_sim::panda::{SimConfig, SimPanda, default_camera};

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
        time(name, &r, &q);
    }
    // A lens (drawn undistorted on a wider canvas, then resampled).
    let lens = kspace_types::LensDistortion {
        k1: -0.12,
        k2: 0.05,
        p1: 0.001,
        p2: -0.0015,
        k3: -0.01,
    };
    let r = Renderer::new(
        default_camera().with_distortion(lens)?,
        RenderConfig::default(),
    )?;
    time("default, lens distortion", &r, &q);
    Ok(())
}

fn time(name: &str, r: &Renderer, q: &[f64; 7]) {
    {
        let n = 30;
        let t = std::time::Instant::now();
        for i in 0..n {
            std::hint::black_box(r.render(i, 0.0, q, &[0.0; 7]));
        }
        println!(
            "{name}: {:.1} ms a frame ({} triangles)",
            t.elapsed().as_secs_f64() * 1e3 / n as f64,
            r.n_triangles()
        );
    }
}
