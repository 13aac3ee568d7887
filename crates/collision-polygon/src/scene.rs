//! Scenes: obstacles drawn in image pixels, each inflated by a safety
//! margin, read from and written to JSON.
//!
//! ```json
//! {"image_size": [640, 480], "safety_margin_px": 40, "obstacles": [
//!    {"type": "rectangle", "center": [x, y], "size": [w, h], "angle_deg": 0},
//!    {"type": "circle", "center": [x, y], "radius": r},
//!    {"type": "triangle", "points": [[x, y], [x, y], [x, y]]},
//!    {"type": "polygon", "points": [[x, y], ...], "margin_px": 10}]}
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::CollisionError;
use crate::geometry::{self, P2};

/// An obstacle's shape, in pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    /// A rectangle, rotated by `angle_deg` about its centre.
    Rectangle {
        /// Centre, pixels.
        center: P2,
        /// Width and height, pixels.
        size: [f64; 2],
        /// Rotation, degrees (image axes, so clockwise on screen).
        #[serde(default)]
        angle_deg: f64,
    },
    /// A disc.
    Circle {
        /// Centre, pixels.
        center: P2,
        /// Radius, pixels.
        radius: f64,
    },
    /// A triangle.
    Triangle {
        /// The three corners, pixels.
        points: [P2; 3],
    },
    /// Any simple polygon, concave too.
    Polygon {
        /// Corners in order, pixels.
        points: Vec<P2>,
    },
}

impl Shape {
    /// The shape's type name, as in the JSON.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Rectangle { .. } => "rectangle",
            Self::Circle { .. } => "circle",
            Self::Triangle { .. } => "triangle",
            Self::Polygon { .. } => "polygon",
        }
    }

    /// The shape as convex polygons that cover exactly it (a disc: the
    /// regular 48-gon around it, so a little larger, never smaller; a
    /// concave polygon: its triangles), for building solid bodies.
    pub fn convex_pieces(&self) -> Vec<Vec<P2>> {
        match self {
            Self::Circle { center, radius } => {
                let n = 48;
                let r = radius / (std::f64::consts::PI / f64::from(n)).cos();
                vec![
                    (0..n)
                        .map(|k| {
                            let a = std::f64::consts::TAU * f64::from(k) / f64::from(n);
                            [center[0] + r * a.cos(), center[1] + r * a.sin()]
                        })
                        .collect(),
                ]
            }
            Self::Polygon { points } if !crate::geometry::is_convex(points) => {
                crate::geometry::triangulate(points)
                    .into_iter()
                    .map(|t| t.to_vec())
                    .collect()
            }
            _ => self.outline().into_iter().collect(),
        }
    }

    /// The outline as a polygon; `None` for a circle.
    pub fn outline(&self) -> Option<Vec<P2>> {
        match self {
            Self::Rectangle {
                center,
                size,
                angle_deg,
            } => {
                let (s, c) = angle_deg.to_radians().sin_cos();
                let (hw, hh) = (size[0] / 2.0, size[1] / 2.0);
                Some(
                    [[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]]
                        .iter()
                        .map(|p| {
                            [
                                center[0] + c * p[0] - s * p[1],
                                center[1] + s * p[0] + c * p[1],
                            ]
                        })
                        .collect(),
                )
            }
            Self::Circle { .. } => None,
            Self::Triangle { points } => Some(points.to_vec()),
            Self::Polygon { points } => Some(points.clone()),
        }
    }

    fn validate(&self) -> Result<(), String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match self {
            Self::Rectangle {
                center,
                size,
                angle_deg,
            } => {
                if !finite(center) || !finite(size) || !angle_deg.is_finite() {
                    return Err("has a non-finite value".into());
                }
                check_point(*center)?;
                if size[0] <= 0.0 || size[1] <= 0.0 {
                    return Err(format!("size {size:?} must be positive"));
                }
                check_extent("size", size[0].min(size[1]), size[0].max(size[1]))?;
                if angle_deg.abs() > 1e6 {
                    return Err(format!(
                        "angle {angle_deg} degrees: at most 10^6 either way"
                    ));
                }
            }
            Self::Circle { center, radius } => {
                if !finite(center) || !radius.is_finite() {
                    return Err("has a non-finite value".into());
                }
                check_point(*center)?;
                if *radius <= 0.0 {
                    return Err(format!("radius {radius} must be positive"));
                }
                check_extent("radius", *radius, *radius)?;
            }
            Self::Triangle { points } => check_polygon(points)?,
            Self::Polygon { points } => check_polygon(points)?,
        }
        Ok(())
    }
}

/// The most corners a polygon obstacle may have: contours traced from
/// camera frames (`scene detect`) are simplified to a few dozen, and the
/// checks that a polygon is simple and its triangulation grow with the
/// square of the count, so this bounds what a small hostile file can cost.
pub const MAX_POLYGON_POINTS: usize = 1_024;

/// The most obstacles a scene may hold (each one is checked against every
/// edge a query uses).
pub const MAX_OBSTACLES: usize = 1_024;

/// The largest image side a scene may claim, pixels (drawing a scene
/// allocates its image: 8192 x 8192 RGB is 200 MB).
pub const MAX_IMAGE_SIDE: u32 = 8_192;

/// The farthest an obstacle's points may lie from the image origin,
/// pixels (as an image state's keypoints: [`kspace_types::MAX_ABS_PX`]).
pub const MAX_COORD_PX: f64 = kspace_types::MAX_ABS_PX;

/// The least size, radius or corner spacing of an obstacle, pixels: a
/// thousandth of a pixel is no obstacle a camera shows, and shapes below
/// it are degenerate to the geometry (their corners coincide).
pub const MIN_FEATURE_PX: f64 = 1e-3;

/// The largest margin an obstacle may grow by, pixels.
pub const MAX_MARGIN_PX: f64 = kspace_types::MAX_ABS_PX;

fn check_point(p: P2) -> Result<(), String> {
    if p[0].abs() > MAX_COORD_PX || p[1].abs() > MAX_COORD_PX {
        return Err(format!(
            "has the point ({}, {}), beyond {MAX_COORD_PX} px from the image origin",
            p[0], p[1]
        ));
    }
    Ok(())
}

fn check_extent(what: &str, least: f64, most: f64) -> Result<(), String> {
    if least < MIN_FEATURE_PX {
        return Err(format!(
            "{what} {least} px is degenerate (at least {MIN_FEATURE_PX} px)"
        ));
    }
    if most > 2.0 * MAX_COORD_PX {
        return Err(format!(
            "{what} {most} px is larger than any image (at most {} px)",
            2.0 * MAX_COORD_PX
        ));
    }
    Ok(())
}

fn check_polygon(points: &[P2]) -> Result<(), String> {
    if points.len() < 3 {
        return Err(format!("has {} points, at least 3 needed", points.len()));
    }
    if points.len() > MAX_POLYGON_POINTS {
        return Err(format!(
            "has {} points, at most {MAX_POLYGON_POINTS} allowed (simplify the contour)",
            points.len()
        ));
    }
    if points
        .iter()
        .any(|p| !p[0].is_finite() || !p[1].is_finite())
    {
        return Err("has a non-finite point".into());
    }
    for &p in points {
        check_point(p)?;
    }
    for (i, p) in points.iter().enumerate() {
        let q = points[(i + 1) % points.len()];
        if (p[0] - q[0]).hypot(p[1] - q[1]) < MIN_FEATURE_PX {
            return Err(format!(
                "is degenerate: corners {i} and {} lie closer than {MIN_FEATURE_PX} px",
                (i + 1) % points.len()
            ));
        }
    }
    let far = points.iter().copied().fold(points[0], |best, p| {
        let d = |q: P2| (q[0] - points[0][0]).hypot(q[1] - points[0][1]);
        if d(p) > d(best) { p } else { best }
    });
    if points
        .iter()
        .all(|&p| geometry::orient(points[0], far, p).abs() < 1e-9)
    {
        return Err("is degenerate (all points on one line)".into());
    }
    if !geometry::is_simple(points) {
        return Err("is self-intersecting".into());
    }
    if geometry::signed_area2(points).abs() < 1e-9 {
        return Err("is degenerate (zero area)".into());
    }
    Ok(())
}

/// One obstacle: a shape and, optionally, its own margin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Obstacle {
    /// The shape (its `type` tag sits at this level in the JSON).
    #[serde(flatten)]
    pub shape: Shape,
    /// Overrides the scene's safety margin, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub margin_px: Option<f64>,
    /// A label for messages and drawings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

/// A scene: obstacles in one camera's image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Width and height of the image the obstacles are drawn in, pixels.
    pub image_size: [u32; 2],
    /// Margin every obstacle grows by (a round offset), pixels.
    pub safety_margin_px: f64,
    /// The obstacles.
    pub obstacles: Vec<Obstacle>,
}

impl Scene {
    /// A scene without obstacles.
    pub fn empty(image_size: [u32; 2]) -> Self {
        Self {
            image_size,
            safety_margin_px: 0.0,
            obstacles: Vec::new(),
        }
    }

    /// Checks every value.
    ///
    /// # Errors
    /// [`CollisionError::InvalidScene`] naming the obstacle (index, type)
    /// and the problem.
    pub fn validate(&self) -> Result<(), CollisionError> {
        if !(self.safety_margin_px.is_finite()
            && (0.0..=MAX_MARGIN_PX).contains(&self.safety_margin_px))
        {
            return Err(CollisionError::InvalidScene(format!(
                "safety_margin_px {} must lie in 0..={MAX_MARGIN_PX}",
                self.safety_margin_px
            )));
        }
        if self.image_size[0] == 0 || self.image_size[1] == 0 {
            return Err(CollisionError::InvalidScene(format!(
                "image_size {:?} is empty",
                self.image_size
            )));
        }
        if self.image_size.iter().any(|&side| side > MAX_IMAGE_SIDE) {
            return Err(CollisionError::InvalidScene(format!(
                "image_size {:?} exceeds {MAX_IMAGE_SIDE} px a side",
                self.image_size
            )));
        }
        if self.obstacles.len() > MAX_OBSTACLES {
            return Err(CollisionError::InvalidScene(format!(
                "{} obstacles, at most {MAX_OBSTACLES} allowed",
                self.obstacles.len()
            )));
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let label = match &o.name {
                Some(n) => format!("obstacle {i} ({}, {n:?})", o.shape.kind()),
                None => format!("obstacle {i} ({})", o.shape.kind()),
            };
            if let Some(m) = o.margin_px
                && !(m.is_finite() && (0.0..=MAX_MARGIN_PX).contains(&m))
            {
                return Err(CollisionError::InvalidScene(format!(
                    "{label}: margin_px {m} must lie in 0..={MAX_MARGIN_PX}"
                )));
            }
            o.shape
                .validate()
                .map_err(|reason| CollisionError::InvalidScene(format!("{label} {reason}")))?;
        }
        Ok(())
    }

    /// Parses and validates a scene from JSON text.
    ///
    /// # Errors
    /// [`CollisionError::Parse`] for malformed JSON or unknown types,
    /// [`CollisionError::InvalidScene`] for bad values.
    pub fn from_json(text: &str) -> Result<Self, CollisionError> {
        let scene: Scene =
            serde_json::from_str(text).map_err(|e| CollisionError::Parse(e.to_string()))?;
        scene.validate()?;
        Ok(scene)
    }

    /// Reads and validates a scene file.
    ///
    /// # Errors
    /// As [`Scene::from_json`], with the file named; or an I/O error.
    pub fn load(path: &Path) -> Result<Self, CollisionError> {
        let text =
            kspace_types::input::read_text_bounded(path, kspace_types::input::limits::SCENE_BYTES)
                .map_err(|e| CollisionError::Io(format!("{}: {e}", path.display())))?;
        Self::from_json(&text).map_err(|e| e.in_file(path))
    }

    /// The scene as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a scene always serialises")
    }

    /// The margin that applies to obstacle `idx`.
    ///
    /// # Panics
    /// When `idx` is out of range.
    pub fn margin_of(&self, idx: usize) -> f64 {
        self.obstacles[idx]
            .margin_px
            .unwrap_or(self.safety_margin_px)
    }
}
