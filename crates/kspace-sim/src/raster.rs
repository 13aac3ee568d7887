//! The software rasteriser the simulated cameras draw with: flat-shaded,
//! two-sided triangles into an RGB image and a z-buffer, the backdrop
//! (a grey-blue gradient), the table, boxes, and sensor noise. One thread,
//! deterministic.

use nalgebra::{Matrix4, Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A picture being drawn: the image, its z-buffer, the pinhole that maps
/// camera-frame points onto it, the light and the frame's brightness.
pub(crate) struct Raster<'a> {
    pub img: &'a mut [u8],
    pub zbuf: &'a mut [f64],
    pub w: usize,
    pub h: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// The light's direction in the camera frame (unit).
    pub light: Vector3<f64>,
    pub gain: f64,
}

/// Fills `img` (`w` x `h`, RGB) with the backdrop: a vertical grey-blue
/// gradient.
pub(crate) fn backdrop(img: &mut [u8], w: usize, h: usize) {
    for (y, row) in img.chunks_mut(w * 3).enumerate() {
        let f = y as f64 / h as f64;
        let c = [150.0 - 40.0 * f, 160.0 - 40.0 * f, 175.0 - 30.0 * f].map(|v| v.round() as u8);
        for px in row.chunks_mut(3) {
            px.copy_from_slice(&c);
        }
    }
}

/// The frame's brightness gain (within `1 +- jitter`) and the direction
/// its light travels in the world: `base` moved by up to 0.2 along world
/// x and z, drawn from `rng`.
pub(crate) fn lighting(rng: &mut ChaCha8Rng, jitter: f64, base: [f64; 3]) -> (f64, Vector3<f64>) {
    let gain = 1.0 + jitter * (2.0 * rng.random::<f64>() - 1.0);
    let light = Vector3::new(
        base[0] + 0.2 * rng.random::<f64>(),
        base[1],
        base[2] + 0.2 * rng.random::<f64>(),
    )
    .normalize();
    (gain, light)
}

/// Adds near-Gaussian noise of standard deviation `sigma` levels to every
/// channel value: the sum of four uniform bytes (sd 147.8), two channel
/// values per 64-bit SplitMix64 draw, seeded from `rng`.
pub(crate) fn add_noise(rgb: &mut [u8], sigma: f64, rng: &mut ChaCha8Rng) {
    if sigma <= 0.0 {
        return;
    }
    let mut state = rng.random::<u64>();
    let scale = sigma / 147.8;
    for pair in rgb.chunks_mut(2) {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        let b = z.to_le_bytes();
        for (k, v) in pair.iter_mut().enumerate() {
            let sum: i32 = b[4 * k..4 * k + 4].iter().map(|&x| i32::from(x)).sum();
            let noise = f64::from(sum - 510) * scale;
            *v = (f64::from(*v) + noise).round().clamp(0.0, 255.0) as u8;
        }
    }
}

impl Raster<'_> {
    /// The table: the plane z = 0 in front of the robot, wood brown.
    pub fn table(&mut self, cam: &Matrix4<f64>) {
        let table = [
            Point3::new(-0.7, -0.9, 0.0),
            Point3::new(1.5, -0.9, 0.0),
            Point3::new(1.5, 0.9, 0.0),
            Point3::new(-0.7, 0.9, 0.0),
        ];
        let colour = [0.55, 0.42, 0.30];
        self.tri(cam, &[table[0], table[1], table[2]], colour);
        self.tri(cam, &[table[0], table[2], table[3]], colour);
    }

    /// A box centred at `center_m` with half sides `half_extents_m` (world
    /// axes), in colour `rgb`.
    pub fn world_box(
        &mut self,
        cam: &Matrix4<f64>,
        center_m: [f64; 3],
        half_extents_m: [f64; 3],
        rgb: [u8; 3],
    ) {
        let c = Vector3::from(center_m);
        let e = Vector3::from(half_extents_m);
        let corner = |i: usize| {
            Point3::from(
                c + Vector3::new(
                    if i & 1 == 0 { -e.x } else { e.x },
                    if i & 2 == 0 { -e.y } else { e.y },
                    if i & 4 == 0 { -e.z } else { e.z },
                ),
            )
        };
        let colour = rgb.map(|v| f64::from(v) / 255.0);
        for face in [
            [0, 1, 3, 2],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 3, 7, 5],
        ] {
            let p = face.map(corner);
            self.tri(cam, &[p[0], p[1], p[2]], colour);
            self.tri(cam, &[p[0], p[2], p[3]], colour);
        }
    }

    /// Draws world triangle `p` through `cam` (world to camera frame).
    pub fn tri(&mut self, cam: &Matrix4<f64>, p: &[Point3<f64>; 3], colour: [f64; 3]) {
        self.tri_in(cam, p, colour);
    }

    /// Draws triangle `p` (in a frame `t` maps into the camera frame).
    pub fn tri_in(&mut self, t: &Matrix4<f64>, p: &[Point3<f64>; 3], colour: [f64; 3]) {
        let c = p.map(|v| t.transform_point(&v));
        if c.iter().any(|v| v.z < 0.05) {
            return; // behind or at the camera: the scene never needs clipping
        }
        let n = (c[1] - c[0]).cross(&(c[2] - c[0]));
        let norm = n.norm();
        if norm == 0.0 {
            return;
        }
        let mut n = n / norm;
        let centroid = (c[0].coords + c[1].coords + c[2].coords) / 3.0;
        if n.dot(&centroid) > 0.0 {
            n = -n; // two-sided: face the camera
        }
        let shade = self.gain * (0.35 + 0.65 * (-n.dot(&self.light)).max(0.0));
        let rgb = colour.map(|v| (v * shade * 255.0).round().clamp(0.0, 255.0) as u8);
        let s: [[f64; 3]; 3] = c.map(|v| {
            [
                self.fx * v.x / v.z + self.cx,
                self.fy * v.y / v.z + self.cy,
                v.z,
            ]
        });
        let (min_x, max_x) = pixel_span(s.iter().map(|v| v[0]), self.w);
        let (min_y, max_y) = pixel_span(s.iter().map(|v| v[1]), self.h);
        if min_x > max_x || min_y > max_y {
            return;
        }
        let edge = |a: [f64; 3], b: [f64; 3], x: f64, y: f64| {
            (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
        };
        let area = edge(s[0], s[1], s[2][0], s[2][1]);
        if area.abs() < 1e-12 {
            return;
        }
        // Perspective-correct depth: interpolate 1/z.
        let iz = s.map(|v| 1.0 / v[2]);
        for y in min_y as usize..=max_y as usize {
            let py = y as f64 + 0.5;
            for x in min_x as usize..=max_x as usize {
                let px = x as f64 + 0.5;
                let w0 = edge(s[1], s[2], px, py) / area;
                let w1 = edge(s[2], s[0], px, py) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = 1.0 / (w0 * iz[0] + w1 * iz[1] + w2 * iz[2]);
                let i = y * self.w + x;
                if z < self.zbuf[i] {
                    self.zbuf[i] = z;
                    self.img[i * 3..i * 3 + 3].copy_from_slice(&rgb);
                }
            }
        }
    }
}

/// The whole pixels `coords` span, clipped to `0..size`.
fn pixel_span(coords: impl Iterator<Item = f64> + Clone, size: usize) -> (f64, f64) {
    let min = coords
        .clone()
        .fold(f64::INFINITY, f64::min)
        .floor()
        .max(0.0);
    let max = coords
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil()
        .min(size as f64 - 1.0);
    (min, max)
}
