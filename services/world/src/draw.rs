//! Draws a course as a PNG picture (seed Fig. 3.3): the road (grey) with its dashed white
//! centreline, the shoulders (dark green), the obstacles (red discs) and any number of
//! polylines on top (the automation's reference path, a driven trajectory), north up.
//!
//! The encoding uses the `png` crate: it is already in the workspace's lock (through
//! `image`, which `rig report` uses), and its deflate keeps a course picture at tens of
//! kilobytes, where a hand-written encoder with stored (uncompressed) blocks would commit
//! megabytes to docs/figures for every picture.

use crate::course::Course;
use crate::geometry::Vec2;
use std::path::Path;

/// Largest picture [`render`] makes, in pixels.
pub const MAX_PIXELS: u64 = 40_000_000;

/// A line drawn over the course.
#[derive(Debug, Clone, PartialEq)]
pub struct Overlay {
    /// The points, in course coordinates.
    pub points: Vec<Vec2>,
    /// RGB colour.
    pub colour: [u8; 3],
    /// Dashed (4 px on, 4 px off) or solid.
    pub dashed: bool,
    /// Line width in pixels (at least 1).
    pub width_px: u32,
}

/// How to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct DrawOptions {
    /// Scale: pixels per metre.
    pub px_per_m: f64,
    /// Border around the course's band, metres.
    pub margin_m: f64,
    /// Lines drawn over the course, in order.
    pub overlays: Vec<Overlay>,
}

impl Default for DrawOptions {
    fn default() -> Self {
        Self {
            px_per_m: 2.0,
            margin_m: 10.0,
            overlays: Vec::new(),
        }
    }
}

/// Why a picture could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DrawError {
    /// An option out of its range.
    #[error("draw option {key} = {value}: {allowed}")]
    Option {
        key: &'static str,
        value: String,
        allowed: &'static str,
    },
    /// The picture would be too large.
    #[error(
        "the picture would be {width} × {height} px, more than {MAX_PIXELS} pixels: lower px_per_m"
    )]
    TooLarge { width: u64, height: u64 },
    /// The PNG encoder failed.
    #[error("PNG encoding: {0}")]
    Encode(#[source] png::EncodingError),
    /// The file could not be written.
    #[error("PNG file {file}: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
}

/// An RGB picture, 8 bits per channel, rows from the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major RGB bytes.
    pub rgb: Vec<u8>,
}

const BACKGROUND: [u8; 3] = [236, 236, 224];
const ROAD: [u8; 3] = [128, 128, 128];
const SHOULDER: [u8; 3] = [34, 96, 34];
const CENTRELINE: [u8; 3] = [255, 255, 255];
const OBSTACLE: [u8; 3] = [220, 30, 30];
/// Dash and gap of the centreline, metres.
const DASH_M: f64 = 3.0;

struct Canvas {
    img: Image,
    x0: f64,
    y1: f64,
    ppm: f64,
}

impl Canvas {
    fn put(&mut self, p: Vec2, c: [u8; 3]) {
        let col = ((p.x - self.x0) * self.ppm).floor();
        let row = ((self.y1 - p.y) * self.ppm).floor();
        if col < 0.0
            || row < 0.0
            || col >= f64::from(self.img.width)
            || row >= f64::from(self.img.height)
        {
            return;
        }
        let i = (row as usize * self.img.width as usize + col as usize) * 3;
        if let Some(px) = self.img.rgb.get_mut(i..i + 3) {
            px.copy_from_slice(&c);
        }
    }

    fn dot(&mut self, p: Vec2, c: [u8; 3], width_px: u32) {
        let w = width_px.max(1);
        let half = f64::from(w - 1) / 2.0 / self.ppm;
        for i in 0..w {
            for j in 0..w {
                let dx = f64::from(i) / self.ppm - half;
                let dy = f64::from(j) / self.ppm - half;
                self.put(Vec2::new(p.x + dx, p.y + dy), c);
            }
        }
    }
}

/// Renders `course` with `opts`.
pub fn render(course: &Course, opts: &DrawOptions) -> Result<Image, DrawError> {
    let ppm = opts.px_per_m;
    if !(ppm.is_finite() && (0.01..=100.0).contains(&ppm)) {
        return Err(DrawError::Option {
            key: "px_per_m",
            value: rig_config::fmt_num(ppm),
            allowed: "in [0.01, 100]",
        });
    }
    if !(opts.margin_m.is_finite() && (0.0..=1000.0).contains(&opts.margin_m)) {
        return Err(DrawError::Option {
            key: "margin_m",
            value: rig_config::fmt_num(opts.margin_m),
            allowed: "in [0, 1000]",
        });
    }
    let band = course.band_half_width_m();
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for (s, _) in course.samples(1.0) {
        for lat in [-band, band] {
            let p = course.offset_point(s, lat);
            x0 = x0.min(p.x);
            y0 = y0.min(p.y);
            x1 = x1.max(p.x);
            y1 = y1.max(p.y);
        }
    }
    let m = opts.margin_m;
    let (x0, y0, x1, y1) = (x0 - m, y0 - m, x1 + m, y1 + m);
    let width = ((x1 - x0) * ppm).ceil().max(1.0) as u64;
    let height = ((y1 - y0) * ppm).ceil().max(1.0) as u64;
    if width.saturating_mul(height) > MAX_PIXELS {
        return Err(DrawError::TooLarge { width, height });
    }
    let mut cv = Canvas {
        img: Image {
            width: width as u32,
            height: height as u32,
            rgb: BACKGROUND
                .iter()
                .copied()
                .cycle()
                .take((width * height * 3) as usize)
                .collect(),
        },
        x0,
        y1,
        ppm,
    };
    let step = 0.4 / ppm;
    let road = course.road_half_width_m();
    let line = (0.15f64).max(0.5 / ppm);
    let n_s = (course.length_m() / step).ceil() as usize;
    let n_l = (2.0 * band / step).ceil() as usize;
    for i in 0..=n_s {
        let s = (i as f64 * step).min(course.length_m());
        let pose = course.pose_at(s);
        let dashed_on = (s / DASH_M).floor() as i64 % 2 == 0;
        for j in 0..=n_l {
            let lat = -band + (j as f64 * step).min(2.0 * band);
            let c = if lat.abs() <= line && dashed_on {
                CENTRELINE
            } else if lat.abs() <= road {
                ROAD
            } else {
                SHOULDER
            };
            cv.put(pose.position() + pose.left() * lat, c);
        }
    }
    let r = course.obstacle_radius_m();
    for o in course.obstacles() {
        let c = course.point_at(o.station_m);
        let n = (2.0 * r / step).ceil() as i64;
        for i in -n..=n {
            for j in -n..=n {
                let d = Vec2::new(i as f64 * step, j as f64 * step);
                if d.norm() <= r {
                    cv.put(c + d, OBSTACLE);
                }
            }
        }
    }
    for ov in &opts.overlays {
        let mut run_px = 0.0;
        for w in ov.points.windows(2) {
            let (a, b) = (w[0], w[1]);
            let len = (b - a).norm();
            let n = (len * ppm * 2.0).ceil().max(1.0) as usize;
            for k in 0..n {
                let t = k as f64 / n as f64;
                let here = run_px + t * len * ppm;
                if !ov.dashed || (here / 4.0).floor() as i64 % 2 == 0 {
                    cv.dot(a + (b - a) * t, ov.colour, ov.width_px);
                }
            }
            run_px += len * ppm;
        }
    }
    Ok(cv.img)
}

impl Image {
    /// The picture as PNG bytes (8-bit RGB).
    pub fn encode_png(&self) -> Result<Vec<u8>, DrawError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::Best);
            let mut w = enc.write_header().map_err(DrawError::Encode)?;
            w.write_image_data(&self.rgb).map_err(DrawError::Encode)?;
            w.finish().map_err(DrawError::Encode)?;
        }
        Ok(out)
    }

    /// Writes the picture as a PNG file.
    pub fn save_png(&self, path: &Path) -> Result<(), DrawError> {
        let bytes = self.encode_png()?;
        std::fs::write(path, bytes).map_err(|source| DrawError::Io {
            file: path.display().to_string(),
            source,
        })
    }
}

/// Renders `course` with `opts` and writes it to `path` as PNG.
pub fn draw_png(course: &Course, opts: &DrawOptions, path: &Path) -> Result<(), DrawError> {
    render(course, opts)?.save_png(path)
}
