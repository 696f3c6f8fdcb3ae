//! PNG panels of the seed's Fig. 2.5-2.9: rows (A) intents and θ_S, (B) τ_T, τ_H, τ_A,
//! (C) damping, (D) stiffness of both agents; baseline left, adaptive right; shaded 95 %
//! bands over the Monte-Carlo draws for θ_S, B_A and K_A (as the seed's figures).
//! A run that latched the safe state gets a red line at the latch and red shading from
//! then on in all four panels ("safe state: motor off"): there the motor output is zero and
//! the B_A, K_A drawn are only what the modulator still published. The other Monte-Carlo
//! draws' latches are red ticks at the panels' top edge; the title's second line gives the
//! number of draws that latched and their latch times.
//!
//! Lines and bands are drawn by plotters' bitmap backend into a buffer. Text (titles, tick
//! labels) is drawn into the same buffer with ab_glyph from a TrueType font found at run
//! time ([`FONT_CANDIDATES`], or the file named by `RIG_REPRO_FONT`): plotters' own font
//! support would need font-kit and fontconfig. Without a font the figure has no text.

use crate::{CaseReport, PolicyRun, ReproError, Sample};
use ab_glyph::{Font, FontVec, PxScale, ScaleFont, point};
use plotters::prelude::*;
use std::path::Path;

/// Where a sans-serif TrueType font is looked for (Debian/Ubuntu, Fedora, Arch).
pub const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Environment variable naming a font file to use instead.
pub const FONT_ENV: &str = "RIG_REPRO_FONT";

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1200, 1120);
const TOP: u32 = 55;
const LEFT: u32 = 60;
const GAP: u32 = 30;
const FONT_PX: f32 = 14.0;
const TITLE_PX: f32 = 18.0;

/// The first usable font.
pub fn find_font() -> Option<FontVec> {
    let env = std::env::var(FONT_ENV).ok();
    env.iter()
        .map(String::as_str)
        .chain(FONT_CANDIDATES.iter().copied())
        .find_map(|p| {
            let bytes = std::fs::read(p).ok()?;
            FontVec::try_from_vec(bytes).ok()
        })
}

/// Where a text's x position is (also used by `rig report`).
#[derive(Debug, Clone, Copy)]
pub enum Anchor {
    /// Its left end.
    Left,
    /// Its centre.
    Center,
    /// Its right end.
    Right,
}

/// An RGB buffer (as plotters' bitmap backend draws it) to draw text into with ab_glyph.
pub struct Canvas<'a> {
    /// The pixels, RGB, row by row.
    pub buf: &'a mut [u8],
    /// Width.
    pub w: u32,
    /// Height.
    pub h: u32,
    /// The font; without one no text is drawn.
    pub font: Option<&'a FontVec>,
}

impl Canvas<'_> {
    /// The width of a text in pixels (0 without a font).
    pub fn text_width(&self, s: &str, px: f32) -> f32 {
        let Some(font) = self.font else { return 0.0 };
        let f = font.as_scaled(PxScale::from(px));
        s.chars().map(|c| f.h_advance(f.glyph_id(c))).sum()
    }

    /// Text as [`Canvas::text`] on a white box (85 % opaque), readable over the lines.
    pub fn boxed_text(&mut self, s: &str, x: f32, y: f32, px: f32, anchor: Anchor, rgb: [u8; 3]) {
        let width = self.text_width(s, px);
        if width <= 0.0 {
            return;
        }
        let x0 = match anchor {
            Anchor::Left => x,
            Anchor::Center => x - width / 2.0,
            Anchor::Right => x - width,
        } - 3.0;
        let (w, h) = (self.w as i64, self.h as i64);
        let (xa, xb) = (x0.floor() as i64, (x0 + width + 6.0).ceil() as i64);
        let (ya, yb) = (
            (y - 0.65 * px).floor() as i64,
            (y + 0.65 * px).ceil() as i64,
        );
        for py in ya.max(0)..yb.min(h) {
            for px_ in xa.max(0)..xb.min(w) {
                let i = ((py * w + px_) * 3) as usize;
                for k in 0..3 {
                    let old = f32::from(self.buf[i + k]);
                    self.buf[i + k] = (old + (255.0 - old) * 0.85).round() as u8;
                }
            }
        }
        self.text(s, x, y, px, anchor, rgb);
    }

    /// Text with its vertical centre at `y`.
    pub fn text(&mut self, s: &str, x: f32, y: f32, px: f32, anchor: Anchor, rgb: [u8; 3]) {
        let Some(font) = self.font else { return };
        let f = font.as_scaled(PxScale::from(px));
        let width = self.text_width(s, px);
        let mut caret = match anchor {
            Anchor::Left => x,
            Anchor::Center => x - width / 2.0,
            Anchor::Right => x - width,
        };
        let base = y + (f.ascent() + f.descent()) / 2.0;
        for c in s.chars() {
            let id = f.glyph_id(c);
            let g = id.with_scale_and_position(PxScale::from(px), point(caret, base));
            caret += f.h_advance(id);
            let Some(o) = font.outline_glyph(g) else {
                continue;
            };
            let b = o.px_bounds();
            let (w, h) = (self.w as i64, self.h as i64);
            let buf = &mut *self.buf;
            o.draw(|gx, gy, cov| {
                let px = b.min.x as i64 + i64::from(gx);
                let py = b.min.y as i64 + i64::from(gy);
                if px < 0 || py < 0 || px >= w || py >= h {
                    return;
                }
                let i = ((py * w + px) * 3) as usize;
                for (k, col) in rgb.iter().enumerate() {
                    let old = f32::from(buf[i + k]);
                    let v = old + (f32::from(*col) - old) * cov.clamp(0.0, 1.0);
                    buf[i + k] = v.round() as u8;
                }
            });
        }
    }
}

/// About `n` round tick values covering `[lo, hi]`.
pub fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).abs().max(1e-12);
    let raw = span / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut v = Vec::new();
    let mut t = (lo / step).ceil() * step;
    while t <= hi + 1e-9 * span {
        v.push(if t.abs() < 1e-12 * span { 0.0 } else { t });
        t += step;
    }
    v
}

/// A tick value as short text.
pub fn fmt_tick(v: f64) -> String {
    if v == v.round() {
        format!("{v:.0}")
    } else if (v * 10.0) == (v * 10.0).round() {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

type Getter = fn(&Sample) -> f64;

struct Panel {
    title: &'static str,
    lines: &'static [(Getter, RGBColor)],
    band: Option<fn(&crate::Bands, usize) -> [f64; 3]>,
    stroke: u32,
}

/// The safe-state latch's line (a run's own latch: full height; other draws': ticks).
pub const LATCH_RED: RGBColor = RGBColor(200, 0, 0);

const PANELS: [Panel; 4] = [
    Panel {
        title: "(A) θ_H red, θ_A blue, θ_S black [rad]",
        lines: &[
            (|s| s.theta_h, RED),
            (|s| s.theta_a, BLUE),
            (|s| s.theta_s, BLACK),
        ],
        band: Some(|b, k| b.theta_s[k]),
        stroke: 2,
    },
    Panel {
        title: "(B) τ_T black, τ_H red, τ_A blue [N·m]",
        lines: &[
            (|s| s.tau_h, RED),
            (|s| s.tau_a, BLUE),
            (|s| s.tau_t, BLACK),
        ],
        band: None,
        stroke: 1,
    },
    Panel {
        title: "(C) B_H red, B_A blue [N·m·s/rad]",
        lines: &[(|s| s.b_h, RED), (|s| s.b_a, BLUE)],
        band: Some(|b, k| b.b_a[k]),
        stroke: 2,
    },
    Panel {
        title: "(D) K_H red, K_A blue [N·m/rad]",
        lines: &[(|s| s.k_h, RED), (|s| s.k_a, BLUE)],
        band: Some(|b, k| b.k_a[k]),
        stroke: 2,
    },
];

fn range(runs: &[&PolicyRun], p: &Panel) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for r in runs {
        for s in &r.trace.samples {
            for (g, _) in p.lines {
                let v = g(s);
                if v.is_finite() {
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
        }
        if let Some(b) = p.band {
            for k in 0..r.bands.t_s.len() {
                let v = b(&r.bands, k);
                lo = lo.min(v[0]);
                hi = hi.max(v[2]);
            }
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-3);
    (lo - pad, hi + pad)
}

type Coords = plotters::coord::types::RangedCoordf64;

/// Draws the case's figure into `path`.
pub fn figure(r: &CaseReport, path: &Path) -> Result<(), ReproError> {
    let err = |m: String| ReproError::Plot {
        path: path.to_path_buf(),
        message: m,
    };
    let (w, h) = SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let font = find_font();
    if font.is_none() {
        tracing::warn!(
            "no TrueType font found ({FONT_ENV} or {FONT_CANDIDATES:?}): figure without text"
        );
    }
    let t_end = r
        .adaptive
        .trace
        .samples
        .last()
        .map_or(1.0, |s| s.t_s)
        .max(1e-3);
    // Texts to draw once plotters has released the buffer: (text, x, y, px, anchor, colour).
    let mut texts: Vec<(String, f32, f32, f32, Anchor, [u8; 3])> = Vec::new();
    let black = [0, 0, 0];
    let red = [190, 0, 0];
    // The safe-state notes, drawn on a white box.
    let mut notes: Vec<(String, f32, f32, Anchor)> = Vec::new();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let body = root.margin(TOP, 20, LEFT, 20);
        let rows = body.split_evenly((4, 2));
        let runs = [&r.baseline, &r.adaptive];
        for (i, p) in PANELS.iter().enumerate() {
            let (lo, hi) = range(&runs, p);
            let yt = ticks(lo, hi, 5);
            let xt = ticks(0.0, t_end, if t_end > 30.0 { 6 } else { 5 });
            for (j, run) in runs.iter().enumerate() {
                let area = &rows[i * 2 + j];
                let mut chart = ChartBuilder::on(area)
                    .margin_top(28)
                    .margin_bottom(22)
                    .margin_left(6)
                    .margin_right(GAP)
                    .build_cartesian_2d(0.0..t_end, lo..hi)
                    .map_err(|e| err(e.to_string()))?;
                let grid = RGBColor(225, 225, 225);
                for &t in &xt {
                    chart
                        .draw_series(LineSeries::new([(t, lo), (t, hi)], grid))
                        .map_err(|e| err(e.to_string()))?;
                }
                for &v in &yt {
                    chart
                        .draw_series(LineSeries::new([(0.0, v), (t_end, v)], grid))
                        .map_err(|e| err(e.to_string()))?;
                }
                for seg in r.segments.iter().skip(1) {
                    chart
                        .draw_series(LineSeries::new(
                            [(seg.start_s, lo), (seg.start_s, hi)],
                            RGBColor(150, 150, 150).stroke_width(2),
                        ))
                        .map_err(|e| err(e.to_string()))?;
                }
                if let Some(l) = &run.trace.latch {
                    let t0 = l.t_s.min(t_end);
                    chart
                        .draw_series(std::iter::once(Rectangle::new(
                            [(t0, lo), (t_end, hi)],
                            RGBColor(230, 60, 60).mix(0.12).filled(),
                        )))
                        .map_err(|e| err(e.to_string()))?;
                }
                if let Some(b) = p.band.filter(|_| run.bands.draws > 1) {
                    let bd = &run.bands;
                    let upper: Vec<(f64, f64)> = (0..bd.t_s.len())
                        .map(|k| (bd.t_s[k], b(bd, k)[2]))
                        .collect();
                    let lower: Vec<(f64, f64)> = (0..bd.t_s.len())
                        .rev()
                        .map(|k| (bd.t_s[k], b(bd, k)[0]))
                        .collect();
                    let poly: Vec<(f64, f64)> = upper.into_iter().chain(lower).collect();
                    chart
                        .draw_series(std::iter::once(Polygon::new(
                            poly,
                            RGBColor(120, 120, 120).mix(0.3).filled(),
                        )))
                        .map_err(|e| err(e.to_string()))?;
                }
                for (g, color) in p.lines {
                    // plotters joins wide polylines with mitres, which spike far past the
                    // data at a ringing torque's reversals: the torque panel uses 1 px.
                    chart
                        .draw_series(LineSeries::new(
                            run.trace.samples.iter().map(|s| (s.t_s, g(s))),
                            color.stroke_width(p.stroke),
                        ))
                        .map_err(|e| err(e.to_string()))?;
                }
                if let Some(l) = &run.trace.latch {
                    chart
                        .draw_series(LineSeries::new(
                            [(l.t_s, lo), (l.t_s, hi)],
                            LATCH_RED.stroke_width(2),
                        ))
                        .map_err(|e| err(e.to_string()))?;
                }
                // The other draws' latches: short red ticks down from the top edge.
                for l in run.mc_latch.iter().skip(1).flatten() {
                    let t = l.t_s.min(t_end);
                    chart
                        .draw_series(LineSeries::new(
                            [(t, hi), (t, hi - 0.06 * (hi - lo))],
                            LATCH_RED.stroke_width(2),
                        ))
                        .map_err(|e| err(e.to_string()))?;
                }
                let frame: &ChartContext<'_, _, Cartesian2d<Coords, Coords>> = &chart;
                chart
                    .plotting_area()
                    .draw(&Rectangle::new([(0.0, lo), (t_end, hi)], BLACK))
                    .map_err(|e| err(e.to_string()))?;
                let at = |x: f64, y: f64| {
                    let (px, py) = frame.backend_coord(&(x, y));
                    (px as f32, py as f32)
                };
                for &v in &yt {
                    let (x, y) = at(0.0, v);
                    texts.push((fmt_tick(v), x - 6.0, y, FONT_PX, Anchor::Right, black));
                }
                for &t in &xt {
                    let (x, y) = at(t, lo);
                    texts.push((fmt_tick(t), x, y + 12.0, FONT_PX, Anchor::Center, black));
                }
                if let Some(l) = &run.trace.latch {
                    let (x, y) = at(l.t_s.min(t_end), hi);
                    let note = if i == 0 {
                        format!("safe state at {:.2} s ({}): motor off", l.t_s, l.cause)
                    } else {
                        "safe state: motor off".to_string()
                    };
                    let right_half = l.t_s > 0.6 * t_end;
                    let (x, a) = if right_half {
                        (x - 5.0, Anchor::Right)
                    } else {
                        (x + 5.0, Anchor::Left)
                    };
                    notes.push((note, x, y + 12.0, a));
                }
                let (x0, y0) = at(0.0, hi);
                let title = if j == 0 {
                    format!("{}  — non-adaptive (Z_A = Z̄_H)", p.title)
                } else {
                    format!("{}  — adaptive NMPC", p.title)
                };
                texts.push((title, x0, y0 - 14.0, FONT_PX, Anchor::Left, black));
                if i == 3 {
                    let (x, y) = at(t_end / 2.0, lo);
                    texts.push(("t [s]".into(), x, y + 34.0, FONT_PX, Anchor::Center, black));
                }
            }
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let draws = r.adaptive.bands.draws;
    let head = format!(
        "{} — {} (seed §2.4), in-process lock-step; bands: 2.5–97.5 % over {} draw{} of Z̄_H",
        r.case.figure(),
        r.case.name(),
        draws,
        if draws == 1 { "" } else { "s" }
    );
    let mut canvas = Canvas {
        buf: &mut buf,
        w,
        h,
        font: font.as_ref(),
    };
    canvas.text(
        &head,
        w as f32 / 2.0,
        28.0,
        TITLE_PX,
        Anchor::Center,
        [0, 0, 0],
    );
    let latches: Vec<String> = [&r.baseline, &r.adaptive]
        .iter()
        .filter_map(|run| {
            let (n, lo, hi) = run.latch_range();
            (n > 0).then(|| {
                format!(
                    "{}: safe state latched in {n}/{} draw{} at {lo:.1}–{hi:.1} s",
                    run.trace.policy.name(),
                    run.mc_latch.len(),
                    if run.mc_latch.len() == 1 { "" } else { "s" }
                )
            })
        })
        .collect();
    if !latches.is_empty() {
        canvas.text(
            &format!(
                "{}; red line and shading: this run's safe state (motor off), red ticks: the other draws' latches",
                latches.join("; ")
            ),
            w as f32 / 2.0,
            47.0,
            FONT_PX,
            Anchor::Center,
            red,
        );
    }
    for (s, x, y, px, a, rgb) in &texts {
        canvas.text(s, *x, *y, *px, *a, *rgb);
    }
    for (s, x, y, a) in &notes {
        canvas.boxed_text(s, *x, *y, FONT_PX, *a, red);
    }
    image::save_buffer(path, &buf, w, h, image::ColorType::Rgb8).map_err(|e| err(e.to_string()))
}
