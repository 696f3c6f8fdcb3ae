//! The study's figures (docs/study.md, "Figures"): `rig study plot DIR --out FIGDIR` draws
//! from `DIR/profiles.csv`
//!
//! * `fig3-5-lateral.png`, Fig. 3.5's analogue: the lateral offset against the offset from
//!   the obstacle's centre station, the mean over the obstacle passes and the 90 % band
//!   (their 5-95 % quantiles at each offset), in 4 rows (cooperative-high,
//!   cooperative-low, uncooperative-high, uncooperative-low grip requests) × 3 columns
//!   (assistive, adaptive, active-safety: the seed's order), a 4th column the measured grip
//!   force (each scheme's mean and band), the obstacle at the origin (a red dot);
//! * `fig3-9-torque.png`, Fig. 3.9's analogue: the same with τ_T, the obstacle a thick red
//!   line at offset 0;
//!
//!
//! and from `DIR/metrics.csv`, with [`bar_chart`] (grouped bars with error bars, Fig.
//! 3.6-3.8's kind), the bar charts of the tables `rig study analyze` writes
//! ([`table_charts`]): `table3-3-rms-lateral-m.png`, `table3-4-peak-differential-torque-nm.png`,
//! `table3-5-hits.png`, `table3-6-safe-approach-m.png`, `table3-7-peak-excursion-m.png`.
//!
//! Drawn as `rig sim chapter2` and `rig report` draw ([`rig_repro::plot`]): plotters' bitmap
//! backend into a buffer, text with ab_glyph from a TrueType font found at run time;
//! without one the figures have no text and a warning says so.

use crate::SupervisorError;
use ab_glyph::FontVec;
use plotters::prelude::*;
use rig_repro::plot::{Anchor, Canvas, FONT_CANDIDATES, FONT_ENV, find_font, fmt_tick, ticks};
use rig_study::PROFILE_CSV_HEADER;
use rig_study::analysis;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a figure could not be drawn. Names the file (and the line).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// The input could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A line of the input is not what it should be.
    #[error("{} line {line}: {reason}", path.display())]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The input has no data rows.
    #[error("{} has no profile rows (a study whose runs measured no obstacle?)", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The data given to a chart cannot be drawn (a non-finite value, nothing to draw).
    #[error("{}: {reason}", path.display())]
    Data {
        /// The figure's file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Drawing or writing failed.
    #[error("cannot draw {}: {message}", path.display())]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// The schemes in the columns, in the seed's order (Fig. 3.5's caption and §3.3).
pub const COLUMNS: [&str; 3] = ["assistive", "adaptive", "active-safety"];

/// The rows: (cooperative, grip request) and their label.
pub const ROWS: [(bool, &str, &str); 4] = [
    (true, "high", "cooperative, high grip"),
    (true, "low", "cooperative, low grip"),
    (false, "high", "uncooperative, high grip"),
    (false, "low", "uncooperative, low grip"),
];

/// One row of profiles.csv.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileRow {
    /// The run.
    pub run: String,
    /// The scheme.
    pub scheme: String,
    /// The obstacle's index.
    pub obstacle: u32,
    /// Same intent.
    pub cooperative: bool,
    /// `high` or `low`.
    pub grip: String,
    /// +1 when the participant was asked to pass on the left, −1 on the right: the figures
    /// draw `side_sign · lateral_m` and `side_sign · differential_torque_nm`, so that the
    /// participant's side is up in every pass (left and right passes would cancel in a mean).
    pub side_sign: f64,
    /// m.
    pub offset_m: f64,
    /// m.
    pub lateral_m: f64,
    /// N·m.
    pub differential_torque_nm: f64,
    /// N.
    pub grip_force_n: f64,
}

/// Reads a profiles.csv (its header must be [`PROFILE_CSV_HEADER`]).
pub fn read_profiles(path: &Path) -> Result<Vec<ProfileRow>, PlotError> {
    let text = std::fs::read_to_string(path).map_err(|source| PlotError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |line: usize, reason: String| PlotError::Line {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h == PROFILE_CSV_HEADER => {}
        Some((_, h)) => {
            return Err(bad(
                1,
                format!("the header is `{h}`, expected `{PROFILE_CSV_HEADER}`"),
            ));
        }
        None => return Err(bad(1, "empty file: no header".into())),
    }
    let mut rows = Vec::new();
    for (i, l) in lines {
        let n = i + 1;
        if l.is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').collect();
        if f.len() != 11 {
            return Err(bad(n, format!("{} fields, expected 11", f.len())));
        }
        let num = |k: usize, name: &str| -> Result<f64, PlotError> {
            f[k].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(n, format!("{name} `{}` is not a finite number", f[k])))
        };
        if !COLUMNS.contains(&f[2]) {
            return Err(bad(
                n,
                format!("scheme `{}`, expected one of {COLUMNS:?}", f[2]),
            ));
        }
        let cooperative = match f[4] {
            "1" => true,
            "0" => false,
            x => return Err(bad(n, format!("cooperative `{x}`, expected 0 or 1"))),
        };
        if f[5] != "high" && f[5] != "low" {
            return Err(bad(n, format!("grip `{}`, expected high or low", f[5])));
        }
        let side_sign = match f[6] {
            "left" => 1.0,
            "right" => -1.0,
            x => return Err(bad(n, format!("human_side `{x}`, expected left or right"))),
        };
        rows.push(ProfileRow {
            run: f[0].to_string(),
            scheme: f[2].to_string(),
            obstacle: f[3]
                .parse()
                .map_err(|_| bad(n, format!("obstacle `{}` is not an index", f[3])))?,
            cooperative,
            grip: f[5].to_string(),
            side_sign,
            offset_m: num(7, "offset_m")?,
            lateral_m: num(8, "lateral_m")?,
            differential_torque_nm: num(9, "differential_torque_nm")?,
            grip_force_n: num(10, "grip_force_n")?,
        });
    }
    if rows.is_empty() {
        return Err(PlotError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(rows)
}

/// The `p` quantile of sorted `v` (linear between order statistics; `v` not empty).
fn quantile(v: &[f64], p: f64) -> f64 {
    let h = (v.len() - 1) as f64 * p;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (h - lo as f64)
}

/// Per offset: the mean, the 5 % and the 95 % quantile, and the count of passes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Band {
    /// (offset, mean, q05, q95, n), by increasing offset.
    pub points: Vec<(f64, f64, f64, f64, usize)>,
    /// Obstacle passes (run, obstacle) in the cell.
    pub passes: usize,
}

/// The band of the rows `rows` selects, of the value `value` picks.
pub fn band<'a>(
    rows: impl Iterator<Item = &'a ProfileRow>,
    value: impl Fn(&ProfileRow) -> f64,
) -> Band {
    let mut at: BTreeMap<u64, (f64, Vec<f64>)> = BTreeMap::new();
    let mut passes = std::collections::BTreeSet::new();
    for r in rows {
        // Offsets as written (k · step) are the same bits in every run: keyed by them,
        // ordered by value (the total order of f64 through its bits, shifted).
        let key = r.offset_m.to_bits() ^ if r.offset_m < 0.0 { u64::MAX } else { 1 << 63 };
        at.entry(key)
            .or_insert_with(|| (r.offset_m, Vec::new()))
            .1
            .push(value(r));
        passes.insert((r.run.as_str(), r.obstacle));
    }
    let points = at
        .into_values()
        .map(|(off, mut v)| {
            v.sort_by(f64::total_cmp);
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            (off, mean, quantile(&v, 0.05), quantile(&v, 0.95), v.len())
        })
        .collect();
    Band {
        points,
        passes: passes.len(),
    }
}

/// Which figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProfileFigure {
    /// Fig. 3.5: lateral offset.
    Lateral,
    /// Fig. 3.9: τ_T.
    Torque,
}

impl ProfileFigure {
    /// The file name.
    pub fn file_name(self) -> &'static str {
        match self {
            ProfileFigure::Lateral => "fig3-5-lateral.png",
            ProfileFigure::Torque => "fig3-9-torque.png",
        }
    }

    fn value(self) -> fn(&ProfileRow) -> f64 {
        match self {
            ProfileFigure::Lateral => |r| r.side_sign * r.lateral_m,
            ProfileFigure::Torque => |r| r.side_sign * r.differential_torque_nm,
        }
    }

    fn title(self) -> &'static str {
        match self {
            ProfileFigure::Lateral => {
                "Fig. 3.5 (analogue): lateral offset around the obstacles, mean and 5–95 % band over the obstacle passes"
            }
            ProfileFigure::Torque => {
                "Fig. 3.9 (analogue): differential torque τ_T around the obstacles, mean and 5–95 % band over the obstacle passes"
            }
        }
    }

    fn y_label(self) -> &'static str {
        match self {
            ProfileFigure::Lateral => {
                "lateral offset towards the participant's instructed side [m]"
            }
            ProfileFigure::Torque => "τ_T, mirrored like the lateral offset [N·m]",
        }
    }
}

/// The profile figures' size in pixels.
pub const PROFILE_SIZE: (u32, u32) = (1600, 1200);
/// The bar charts' size in pixels.
pub const BAR_SIZE: (u32, u32) = (900, 600);

/// The colours of the schemes (and of the bars, in order).
pub(crate) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
];

pub(crate) const FONT_PX: f32 = 13.0;
pub(crate) const TITLE_PX: f32 = 17.0;
pub(crate) const BLACK_RGB: [u8; 3] = [0, 0, 0];
const OBSTACLE: RGBColor = RGBColor(200, 0, 0);

pub(crate) type Texts = Vec<(String, f32, f32, f32, Anchor, [u8; 3])>;

pub(crate) fn range_of(bands: &[&Band]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for b in bands {
        for p in &b.points {
            lo = lo.min(p.2).min(p.1);
            hi = hi.max(p.3).max(p.1);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    let pad = 0.06 * (hi - lo).max(1e-3);
    (lo - pad, hi + pad)
}

pub(crate) fn draw_err(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |message| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    }
}

/// One panel: bands (each a colour) on `area`, the axes' ticks into `texts`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    path: &Path,
    bands: &[(&Band, RGBColor)],
    x: (f64, f64),
    y: (f64, f64),
    obstacle: Option<ProfileFigure>,
    title: String,
    texts: &mut Texts,
) -> Result<(), PlotError> {
    let err = draw_err(path);
    let (x0, x1) = x;
    let (lo, hi) = y;
    let mut chart = ChartBuilder::on(area)
        .margin_top(24)
        .margin_bottom(24)
        .margin_left(52)
        .margin_right(12)
        .build_cartesian_2d(x0..x1, lo..hi)
        .map_err(|e| err(e.to_string()))?;
    let grid = RGBColor(225, 225, 225);
    let xt = ticks(x0, x1, 5);
    let yt = ticks(lo, hi, 5);
    for &t in &xt {
        chart
            .draw_series(LineSeries::new([(t, lo), (t, hi)], grid))
            .map_err(|e| err(e.to_string()))?;
    }
    for &v in &yt {
        chart
            .draw_series(LineSeries::new([(x0, v), (x1, v)], grid))
            .map_err(|e| err(e.to_string()))?;
    }
    if lo < 0.0 && hi > 0.0 {
        chart
            .draw_series(LineSeries::new(
                [(x0, 0.0), (x1, 0.0)],
                RGBColor(160, 160, 160),
            ))
            .map_err(|e| err(e.to_string()))?;
    }
    for (b, color) in bands {
        let with_band: Vec<&(f64, f64, f64, f64, usize)> =
            b.points.iter().filter(|p| p.4 > 1).collect();
        if with_band.len() > 1 {
            let poly: Vec<(f64, f64)> = with_band
                .iter()
                .map(|p| (p.0, p.3))
                .chain(with_band.iter().rev().map(|p| (p.0, p.2)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    poly,
                    color.mix(0.22).filled(),
                )))
                .map_err(|e| err(e.to_string()))?;
        }
    }
    for (b, color) in bands {
        chart
            .draw_series(LineSeries::new(
                b.points.iter().map(|p| (p.0, p.1)),
                color.stroke_width(2),
            ))
            .map_err(|e| err(e.to_string()))?;
    }
    match obstacle {
        Some(ProfileFigure::Lateral) => {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (0.0, 0.0),
                    7,
                    OBSTACLE.filled(),
                )))
                .map_err(|e| err(e.to_string()))?;
        }
        Some(ProfileFigure::Torque) => {
            chart
                .draw_series(LineSeries::new(
                    [(0.0, lo), (0.0, hi)],
                    OBSTACLE.stroke_width(4),
                ))
                .map_err(|e| err(e.to_string()))?;
        }
        None => {}
    }
    chart
        .plotting_area()
        .draw(&Rectangle::new([(x0, lo), (x1, hi)], BLACK))
        .map_err(|e| err(e.to_string()))?;
    let at = |x: f64, y: f64| {
        let (px, py) = chart.backend_coord(&(x, y));
        (px as f32, py as f32)
    };
    for &v in &yt {
        let (px, py) = at(x0, v);
        texts.push((fmt_tick(v), px - 5.0, py, FONT_PX, Anchor::Right, BLACK_RGB));
    }
    for &t in &xt {
        let (px, py) = at(t, lo);
        texts.push((
            fmt_tick(t),
            px,
            py + 11.0,
            FONT_PX,
            Anchor::Center,
            BLACK_RGB,
        ));
    }
    let (px, py) = at(x0, hi);
    texts.push((title, px, py - 12.0, FONT_PX, Anchor::Left, BLACK_RGB));
    Ok(())
}

pub(crate) fn font_or_warn() -> Option<FontVec> {
    let font = find_font();
    if font.is_none() {
        tracing::warn!(
            "no TrueType font found ({FONT_ENV} or {FONT_CANDIDATES:?}): figures without text"
        );
    }
    font
}

pub(crate) fn save(path: &Path, buf: &[u8], (w, h): (u32, u32)) -> Result<(), PlotError> {
    image::save_buffer(path, buf, w, h, image::ColorType::Rgb8)
        .map_err(|e| draw_err(path)(e.to_string()))
}

pub(crate) fn draw_texts(
    buf: &mut [u8],
    (w, h): (u32, u32),
    font: Option<&FontVec>,
    texts: &Texts,
) {
    let mut canvas = Canvas { buf, w, h, font };
    for (s, x, y, px, a, rgb) in texts {
        canvas.text(s, *x, *y, *px, *a, *rgb);
    }
}

/// Draws one of the profile figures of `rows` into `path` (module docs).
pub fn profile_figure(
    path: &Path,
    rows: &[ProfileRow],
    which: ProfileFigure,
    font: Option<&FontVec>,
) -> Result<(), PlotError> {
    let (w, h) = PROFILE_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let cell = |coop: bool, grip: &'static str, scheme: &'static str| {
        rows.iter()
            .filter(move |r| r.cooperative == coop && r.grip == grip && r.scheme == scheme)
    };
    let value = which.value();
    // bands[row][col], col 3: the grip force per scheme.
    let mut bands: Vec<[Band; 3]> = Vec::new();
    let mut grips: Vec<[Band; 3]> = Vec::new();
    for (coop, grip, _) in ROWS {
        bands.push(COLUMNS.map(|s| band(cell(coop, grip, s), value)));
        grips.push(COLUMNS.map(|s| band(cell(coop, grip, s), |r| r.grip_force_n)));
    }
    let x = rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, r| {
            (a.0.min(r.offset_m), a.1.max(r.offset_m))
        });
    let x = if x.1 > x.0 { x } else { (x.0 - 1.0, x.0 + 1.0) };
    let y = range_of(&bands.iter().flatten().collect::<Vec<_>>());
    let yg = range_of(&grips.iter().flatten().collect::<Vec<_>>());
    let mut texts: Texts = Vec::new();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let body = root.margin(60, 40, 150, 10);
        let areas = body.split_evenly((4, 4));
        for (i, _) in ROWS.iter().enumerate() {
            for j in 0..4 {
                let area = &areas[i * 4 + j];
                if j < 3 {
                    let b = &bands[i][j];
                    let title = format!("{}: {} passes", COLUMNS[j], b.passes);
                    panel(
                        area,
                        path,
                        &[(b, RGBColor(30, 30, 30))],
                        x,
                        y,
                        Some(which),
                        title,
                        &mut texts,
                    )?;
                } else {
                    let g: Vec<(&Band, RGBColor)> = grips[i].iter().zip(PALETTE).collect();
                    panel(
                        area,
                        path,
                        &g,
                        x,
                        yg,
                        None,
                        "grip force [N]".to_string(),
                        &mut texts,
                    )?;
                }
            }
        }
        root.present().map_err(|e| draw_err(path)(e.to_string()))?;
    }
    let (wf, hf) = (w as f32, h as f32);
    texts.push((
        which.title().to_string(),
        wf / 2.0,
        20.0,
        TITLE_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    let legend = format!(
        "y: {}; 4th column: the measured grip force, {} blue, {} green, {} red; x: offset from the obstacle's centre [m]; obstacle in red",
        which.y_label(),
        COLUMNS[0],
        COLUMNS[1],
        COLUMNS[2]
    );
    texts.push((legend, wf / 2.0, 42.0, FONT_PX, Anchor::Center, BLACK_RGB));
    let body_h = hf - 100.0;
    for (i, (_, _, label)) in ROWS.iter().enumerate() {
        let yc = 60.0 + body_h * (i as f32 + 0.5) / 4.0;
        texts.push((label.to_string(), 8.0, yc, FONT_PX, Anchor::Left, BLACK_RGB));
    }
    texts.push((
        "offset from the obstacle [m]".into(),
        wf / 2.0,
        hf - 14.0,
        FONT_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    draw_texts(&mut buf, (w, h), font, &texts);
    save(path, &buf, (w, h))
}

/// A bar of a [`bar_chart`].
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    /// Its label (the legend's; the same bar labels in every group give the colours).
    pub label: String,
    /// Its height.
    pub value: f64,
    /// The error bar's half length (a standard error, say): drawn from value − error to
    /// value + error; 0 for none.
    pub error: f64,
}

/// A group of bars side by side.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    /// The group's label, under it.
    pub label: String,
    /// Its bars, left to right.
    pub bars: Vec<Bar>,
}

/// Draws grouped bars with error bars into `path` (a PNG of [`BAR_SIZE`]): one colour per
/// bar label (in the order they first appear, with a legend), the groups' labels under
/// them, the title above, `y_label` on the left. Refuses no groups, a group without bars and
/// non-finite values or errors (naming the group and the bar). Without a font the chart has
/// no text (a warning says so).
pub fn bar_chart(
    path: &Path,
    title: &str,
    y_label: &str,
    groups: &[Group],
) -> Result<(), PlotError> {
    let data = |reason: String| PlotError::Data {
        path: path.to_path_buf(),
        reason,
    };
    if groups.is_empty() {
        return Err(data("no groups to draw".into()));
    }
    let mut labels: Vec<&str> = Vec::new();
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for g in groups {
        if g.bars.is_empty() {
            return Err(data(format!("group `{}` has no bars", g.label)));
        }
        for b in &g.bars {
            if !(b.value.is_finite() && b.error.is_finite() && b.error >= 0.0) {
                return Err(data(format!(
                    "group `{}`, bar `{}`: value {} ± {} (expected finite numbers, the error ≥ 0)",
                    g.label, b.label, b.value, b.error
                )));
            }
            if !labels.contains(&b.label.as_str()) {
                labels.push(&b.label);
            }
            lo = lo.min(b.value - b.error);
            hi = hi.max(b.value + b.error);
        }
    }
    let pad = 0.08 * (hi - lo).max(1e-9);
    let (lo, hi) = (if lo < 0.0 { lo - pad } else { 0.0 }, hi + pad);
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 1.0, lo + 1.0)
    };
    let err = draw_err(path);
    let font = font_or_warn();
    let (w, h) = BAR_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let mut texts: Texts = Vec::new();
    let n = groups.len() as f64;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let mut chart = ChartBuilder::on(&root)
            .margin_top(50)
            .margin_bottom(50)
            .margin_left(80)
            .margin_right(170)
            .build_cartesian_2d(0.0..n, lo..hi)
            .map_err(|e| err(e.to_string()))?;
        let yt = ticks(lo, hi, 6);
        for &v in &yt {
            chart
                .draw_series(LineSeries::new([(0.0, v), (n, v)], RGBColor(225, 225, 225)))
                .map_err(|e| err(e.to_string()))?;
        }
        for (gi, g) in groups.iter().enumerate() {
            let k = g.bars.len() as f64;
            let width = 0.8 / k;
            for (bi, b) in g.bars.iter().enumerate() {
                let c = labels
                    .iter()
                    .position(|l| *l == b.label)
                    .map_or(BLACK, |i| PALETTE[i % PALETTE.len()]);
                let x0 = gi as f64 + 0.1 + width * bi as f64;
                let x1 = x0 + width * 0.9;
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(x0, 0.0), (x1, b.value)],
                        c.filled(),
                    )))
                    .map_err(|e| err(e.to_string()))?;
                if b.error > 0.0 {
                    let xm = 0.5 * (x0 + x1);
                    let cap = 0.25 * (x1 - x0);
                    let (e0, e1) = (b.value - b.error, b.value + b.error);
                    for seg in [
                        [(xm, e0), (xm, e1)],
                        [(xm - cap, e0), (xm + cap, e0)],
                        [(xm - cap, e1), (xm + cap, e1)],
                    ] {
                        chart
                            .draw_series(LineSeries::new(seg, BLACK.stroke_width(2)))
                            .map_err(|e| err(e.to_string()))?;
                    }
                }
            }
        }
        chart
            .draw_series(LineSeries::new([(0.0, 0.0), (n, 0.0)], BLACK))
            .map_err(|e| err(e.to_string()))?;
        chart
            .plotting_area()
            .draw(&Rectangle::new([(0.0, lo), (n, hi)], BLACK))
            .map_err(|e| err(e.to_string()))?;
        let at = |x: f64, y: f64| {
            let (px, py) = chart.backend_coord(&(x, y));
            (px as f32, py as f32)
        };
        for &v in &yt {
            let (px, py) = at(0.0, v);
            texts.push((fmt_tick(v), px - 5.0, py, FONT_PX, Anchor::Right, BLACK_RGB));
        }
        for (gi, g) in groups.iter().enumerate() {
            let (px, py) = at(gi as f64 + 0.5, lo);
            texts.push((
                g.label.clone(),
                px,
                py + 14.0,
                FONT_PX,
                Anchor::Center,
                BLACK_RGB,
            ));
        }
        // The legend, right of the plot: a swatch per bar label.
        let (lx, ly) = at(n, hi);
        for (i, l) in labels.iter().enumerate() {
            let y = f64::from(ly) + 10.0 + 22.0 * i as f64;
            let x = f64::from(lx) + 14.0;
            root.draw(&Rectangle::new(
                [(x as i32, y as i32), (x as i32 + 14, y as i32 + 14)],
                PALETTE[i % PALETTE.len()].filled(),
            ))
            .map_err(|e| err(e.to_string()))?;
            texts.push((
                (*l).to_string(),
                x as f32 + 20.0,
                y as f32 + 7.0,
                FONT_PX,
                Anchor::Left,
                BLACK_RGB,
            ));
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    texts.push((
        title.to_string(),
        w as f32 / 2.0,
        22.0,
        TITLE_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    texts.push((
        y_label.to_string(),
        8.0,
        h as f32 / 2.0,
        FONT_PX,
        Anchor::Left,
        BLACK_RGB,
    ));
    draw_texts(&mut buf, (w, h), font.as_ref(), &texts);
    save(path, &buf, (w, h))
}

/// `rig study plot DIR --out FIGDIR`: the two profile figures of `DIR/profiles.csv`.
pub fn plot_study(dir: &Path, out: &Path) -> Result<Vec<PathBuf>, SupervisorError> {
    let fail = |e: PlotError| SupervisorError::Setup {
        what: "rig study plot".into(),
        reason: e.to_string(),
    };
    let rows = read_profiles(&dir.join("profiles.csv")).map_err(fail)?;
    std::fs::create_dir_all(out).map_err(|e| SupervisorError::Setup {
        what: format!("rig study plot --out {}", out.display()),
        reason: e.to_string(),
    })?;
    let font = find_font();
    if font.is_none() {
        eprintln!(
            "rig study plot: warning: no TrueType font found ({FONT_ENV} or {FONT_CANDIDATES:?}): figures without text"
        );
    }
    let mut written = Vec::new();
    for which in [ProfileFigure::Lateral, ProfileFigure::Torque] {
        let path = out.join(which.file_name());
        profile_figure(&path, &rows, which, font.as_ref()).map_err(fail)?;
        written.push(path);
    }
    let metrics = dir.join("metrics.csv");
    let name = metrics.display().to_string();
    let text = std::fs::read_to_string(&metrics).map_err(|e| SupervisorError::Setup {
        what: "rig study plot".into(),
        reason: format!("cannot read {name}: {e}"),
    })?;
    let parsed = analysis::parse_metrics(&name, &text).map_err(|e| SupervisorError::Setup {
        what: "rig study plot".into(),
        reason: e.to_string(),
    })?;
    for (file, title, y_label, groups) in table_charts(&parsed) {
        let path = out.join(file);
        bar_chart(&path, &title, y_label, &groups).map_err(fail)?;
        written.push(path);
    }
    Ok(written)
}

/// The bar charts of Tables 3.3-3.7's analogues (`rig study analyze`'s tables): per table a
/// file name, a title, the y label and 5 groups (the 4 intent × impedance cells and the
/// total) of 3 bars (the schemes, the seed's order). The continuous metrics' bars are the
/// means with ± 1 standard error over participants (of their per-participant cell means,
/// as in the tables; a cell nobody has is drawn as 0 without an error bar); the hits' bars
/// are the percentage of obstacles hit with ± 1 binomial standard error over obstacles,
/// `100·sqrt(p(1 − p)/n)`.
pub fn table_charts(rows: &[analysis::Row]) -> Vec<(String, String, &'static str, Vec<Group>)> {
    // Short enough to fit under a group of three bars.
    let group_labels: Vec<String> = [
        "coop., high Z",
        "coop., low Z",
        "uncoop., high Z",
        "uncoop., low Z",
        "total",
    ]
    .map(String::from)
    .to_vec();
    let bars = |cells: [(f64, f64); 3]| -> Vec<Bar> {
        analysis::SCHEME_TITLES
            .iter()
            .zip(cells)
            .map(|(t, (value, error))| Bar {
                label: (*t).to_string(),
                value,
                error,
            })
            .collect()
    };
    let mut out = Vec::new();
    let tables = ["3-3", "3-4", "3-6", "3-7"];
    for (metric, table_no) in analysis::Metric::ALL.into_iter().zip(tables) {
        let t = analysis::table(rows, metric);
        let cell = |c: &analysis::TableCell| {
            c.stat.map_or((0.0, 0.0), |m| {
                (m.mean, if m.se.is_finite() { m.se } else { 0.0 })
            })
        };
        let groups = t
            .modes
            .iter()
            .chain(std::iter::once(&t.total))
            .zip(&group_labels)
            .map(|(row, label)| Group {
                label: label.clone(),
                bars: bars([cell(&row[0]), cell(&row[1]), cell(&row[2])]),
            })
            .collect();
        let (title, unit) = metric
            .title()
            .split_once(", ")
            .map_or((metric.title(), ""), |(a, b)| (a, b));
        let unit = unit.split(' ').next().unwrap_or("");
        out.push((
            format!("table{table_no}-{}.png", metric.name().replace('_', "-")),
            format!(
                "{title} (Table {}), mean ± SE; Z: the impedance asked",
                table_no.replace('-', ".")
            ),
            unit_label(unit),
            groups,
        ));
    }
    let h = analysis::hit_table(rows);
    let rate = |(hits, n): (usize, usize)| {
        if n == 0 {
            return (0.0, 0.0);
        }
        let p = hits as f64 / n as f64;
        (100.0 * p, 100.0 * (p * (1.0 - p) / n as f64).sqrt())
    };
    let groups = h
        .modes
        .iter()
        .chain(std::iter::once(&h.total))
        .zip(&group_labels)
        .map(|(row, label)| Group {
            label: label.clone(),
            bars: bars([rate(row[0]), rate(row[1]), rate(row[2])]),
        })
        .collect();
    out.push((
        "table3-5-hits.png".to_string(),
        "Obstacles hit (Table 3.5), % ± binomial SE; Z: the impedance asked".to_string(),
        "%",
        groups,
    ));
    out
}

/// The y label of a metric's unit as `Metric::title` spells it.
fn unit_label(unit: &str) -> &'static str {
    match unit {
        "m" => "m",
        "N·m" => "N·m",
        _ => "",
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rig-study-plot-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_tiny_bar_chart_is_drawn() {
        let d = dir("bars");
        let path = d.join("bars.png");
        let bar = |label: &str, value, error| Bar {
            label: label.into(),
            value,
            error,
        };
        let groups = [
            Group {
                label: "cooperative".into(),
                bars: vec![bar("assistive", 1.0, 0.1), bar("adaptive", 1.5, 0.2)],
            },
            Group {
                label: "uncooperative".into(),
                bars: vec![bar("assistive", -0.5, 0.3), bar("adaptive", 2.0, 0.0)],
            },
        ];
        bar_chart(&path, "RMS lateral deviation", "m", &groups).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), BAR_SIZE);
        // The first bar's colour is there.
        let c = PALETTE[0];
        assert!(img.pixels().any(|p| p.0 == [c.0, c.1, c.2]));
        // Bad data is refused naming it.
        let e = bar_chart(
            &path,
            "t",
            "y",
            &[Group {
                label: "g".into(),
                bars: vec![bar("b", f64::NAN, 0.0)],
            }],
        )
        .unwrap_err();
        assert!(e.to_string().contains("group `g`, bar `b`"), "{e}");
        assert!(bar_chart(&path, "t", "y", &[]).is_err());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn the_band_is_the_mean_and_the_quantiles_at_each_offset() {
        let row = |run: &str, off: f64, lat: f64| ProfileRow {
            run: run.into(),
            scheme: "assistive".into(),
            obstacle: 0,
            cooperative: true,
            grip: "high".into(),
            side_sign: 1.0,
            offset_m: off,
            lateral_m: lat,
            differential_torque_nm: 0.0,
            grip_force_n: 0.0,
        };
        let mut rows = Vec::new();
        for k in 0..=20 {
            rows.push(row(&format!("r{k}"), -0.5, k as f64));
            rows.push(row(&format!("r{k}"), 0.5, 1.0));
        }
        let b = band(rows.iter(), |r| r.lateral_m);
        assert_eq!(b.passes, 21);
        assert_eq!(b.points.len(), 2);
        let (off, mean, q05, q95, n) = b.points[0];
        assert_eq!((off, mean, n), (-0.5, 10.0, 21));
        assert!((q05 - 1.0).abs() < 1e-12 && (q95 - 19.0).abs() < 1e-12);
        assert_eq!(b.points[1].0, 0.5);
    }

    #[test]
    fn a_malformed_profiles_file_is_refused_naming_the_line() {
        let d = dir("bad");
        let p = d.join("profiles.csv");
        std::fs::write(&p, format!("{PROFILE_CSV_HEADER}\nr,p,assistive,0,1,high,left,0,1,2,3\nr,p,assistive,0,1,high,left,0,x,2,3\n")).unwrap();
        let e = read_profiles(&p).unwrap_err().to_string();
        assert!(
            e.contains("profiles.csv line 3") && e.contains("lateral_m `x`"),
            "{e}"
        );
        std::fs::write(&p, "a,b\n").unwrap();
        let e = read_profiles(&p).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("header"), "{e}");
        std::fs::write(&p, format!("{PROFILE_CSV_HEADER}\n")).unwrap();
        assert!(matches!(read_profiles(&p), Err(PlotError::Empty { .. })));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
