//! Pictures of scenes, roadmaps and paths, drawn with OpenCV.

use std::path::Path;

use anyhow::{Context, Result};
use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::imgproc;

use collision_polygon::{Scene, Shape};
use kspace_types::ImageState;

/// A colour as (blue, green, red).
pub type Bgr = (u8, u8, u8);

fn color((b, g, r): Bgr) -> Scalar {
    Scalar::new(f64::from(b), f64::from(g), f64::from(r), 0.0)
}

fn pt(p: [f64; 2]) -> Point {
    Point::new(p[0].round() as i32, p[1].round() as i32)
}

/// An image to draw on.
pub struct Canvas {
    img: Mat,
}

impl Canvas {
    /// A white canvas of `width` x `height` pixels.
    pub fn new(width: u32, height: u32) -> Result<Self> {
        let img = Mat::new_rows_cols_with_default(
            height as i32,
            width as i32,
            opencv::core::CV_8UC3,
            Scalar::all(255.0),
        )?;
        Ok(Self { img })
    }

    /// A canvas holding a camera frame.
    pub fn from_frame(frame: &kspace_types::Frame) -> Result<Self> {
        Ok(Self {
            img: hal_panda::frame_to_bgr(frame)?,
        })
    }

    /// Obstacles filled in yellow, their safety margins in light purple.
    pub fn scene(&mut self, scene: &Scene) -> Result<()> {
        for (i, o) in scene.obstacles.iter().enumerate() {
            let margin = scene.margin_of(i);
            let m = (margin.round() as i32).max(0);
            match &o.shape {
                Shape::Circle { center, radius } => {
                    imgproc::circle(
                        &mut self.img,
                        pt(*center),
                        (radius + margin).round() as i32,
                        color((230, 190, 230)),
                        -1,
                        imgproc::LINE_AA,
                        0,
                    )?;
                    imgproc::circle(
                        &mut self.img,
                        pt(*center),
                        radius.round() as i32,
                        color((0, 215, 255)),
                        -1,
                        imgproc::LINE_AA,
                        0,
                    )?;
                }
                other => {
                    let outline = other
                        .outline()
                        .expect("every non-circle shape has an outline");
                    let pts: Vector<Point> = outline.iter().map(|p| pt(*p)).collect();
                    let mut polys = Vector::<Vector<Point>>::new();
                    polys.push(pts);
                    if m > 0 {
                        // A thick round-capped outline plus the fill is the
                        // disc-offset (Minkowski) margin.
                        imgproc::polylines(
                            &mut self.img,
                            &polys,
                            true,
                            color((230, 190, 230)),
                            2 * m,
                            imgproc::LINE_AA,
                            0,
                        )?;
                        imgproc::fill_poly_def(&mut self.img, &polys, color((230, 190, 230)))?;
                    }
                    imgproc::fill_poly_def(&mut self.img, &polys, color((0, 215, 255)))?;
                }
            }
        }
        Ok(())
    }

    /// Small dots at the given points (e.g. every roadmap node's tool tip).
    pub fn dots(&mut self, points: impl IntoIterator<Item = [f64; 2]>, c: Bgr) -> Result<()> {
        for p in points {
            imgproc::circle(&mut self.img, pt(p), 1, color(c), -1, imgproc::LINE_8, 0)?;
        }
        Ok(())
    }

    /// The robot body at `state`: segments and keypoints.
    pub fn chain(&mut self, state: &ImageState, c: Bgr, thickness: i32) -> Result<()> {
        let pts: Vec<[f64; 2]> = state.points().collect();
        self.polyline(&pts, c, thickness)?;
        for p in &pts {
            imgproc::circle(
                &mut self.img,
                pt(*p),
                thickness + 2,
                color(c),
                -1,
                imgproc::LINE_AA,
                0,
            )?;
        }
        Ok(())
    }

    /// A polyline through `points`.
    pub fn polyline(&mut self, points: &[[f64; 2]], c: Bgr, thickness: i32) -> Result<()> {
        for w in points.windows(2) {
            imgproc::line(
                &mut self.img,
                pt(w[0]),
                pt(w[1]),
                color(c),
                thickness,
                imgproc::LINE_AA,
                0,
            )?;
        }
        Ok(())
    }

    /// A line of text at the top-left corner, `row` lines down.
    pub fn label(&mut self, text: &str, row: i32) -> Result<()> {
        imgproc::put_text(
            &mut self.img,
            text,
            Point::new(8, 18 + 18 * row),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.5,
            color((40, 40, 40)),
            1,
            imgproc::LINE_AA,
            false,
        )?;
        Ok(())
    }

    /// Writes a PNG.
    pub fn save(&self, path: &Path) -> Result<()> {
        write_image(path, &self.img)
    }
}

/// A colour from blue (t = 0) to red (t = 1).
pub fn ramp(t: f64) -> Bgr {
    let t = t.clamp(0.0, 1.0);
    (((1.0 - t) * 220.0) as u8, 60, (t * 220.0) as u8)
}

/// The picture of a plan: scene, roadmap tips, waypoint states, tip path.
pub fn plan_png(
    path: &Path,
    scene: &Scene,
    roadmap_tips: &[[f64; 2]],
    waypoints: &[ImageState],
    title: &str,
) -> Result<()> {
    let mut c = Canvas::new(scene.image_size[0], scene.image_size[1])?;
    c.scene(scene)?;
    c.dots(roadmap_tips.iter().copied(), (200, 200, 200))?;
    let n = waypoints.len().max(2) - 1;
    for (i, s) in waypoints.iter().enumerate() {
        c.chain(s, ramp(i as f64 / n as f64), 1)?;
    }
    let tips: Vec<[f64; 2]> = waypoints.iter().filter_map(|s| s.points().last()).collect();
    c.polyline(&tips, (30, 150, 30), 2)?;
    c.label(title, 0)?;
    c.save(path)
}

/// Writes a chart ([`kspace_study::charts`]) as an image (PNG unless the
/// extension says otherwise).
pub fn save_chart(path: &Path, chart: &kspace_study::charts::Chart) -> Result<()> {
    let frame = kspace_types::Frame::new(0, 0.0, chart.width, chart.height, chart.rgb.clone())?;
    let bgr = hal_panda::frame_to_bgr(&frame)?;
    write_image(path, &bgr)
}

/// [`hal_panda::write_image`], naming the path in its errors.
pub fn write_image(path: &Path, img: &Mat) -> Result<()> {
    hal_panda::write_image(path, img).with_context(|| format!("cannot write {}", path.display()))
}
