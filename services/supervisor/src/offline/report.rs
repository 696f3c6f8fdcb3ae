//! `rig report RUN --out DIR`: a self-contained folder describing one recorded run —
//! `report.md` (Markdown) and PNG figures drawn with plotters (the bitmap backend, text by
//! ab_glyph as `rig sim chapter2` draws it: [`rig_repro::plot`]).
//!
//! * The run: scenario, preset, clock, bus, domain, versions, duration, when it was recorded.
//! * The loss check ([`rig_recorder::Summary`]) and the messages per stream.
//! * Times are seconds from the recording's first message's stamp.
//! * The time series a researcher looks at first, from `rig/plant/state`: intents θ_H (the
//!   scenario's simulated driver, evaluated at each sample's time; the rig measures no θ_H),
//!   θ_A and θ_S; τ_T and τ_A; both agents' damping and stiffness (B̂_H, K̂_H as the plant
//!   estimates them, B_A, K_A); the duty; the vehicle's lateral position when it is not
//!   zero throughout. Each as a figure and as min / max / mean / final in a table.
//! * The 1 kHz loop's timing (the last `rig/plant/timing` message: its histograms count the
//!   whole run) and every fault event of `rig/safety/fault`.
//!
//! Memory is bounded for any length of run: the figures keep at most `--max-points`
//! min/max buckets per signal, faults beyond [`MAX_FAULT_ROWS`] are counted, not listed. The
//! recording is read twice (the loss check, then the data); the second pass shows its
//! progress on stderr.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use plotters::prelude::*;
use rig_config::{IntentProfile, Scenario};
use rig_contract::{Fault, FaultCode, LoopTiming, Recorded, RigState, ServiceId, Severity};
use rig_recorder::{Header, ReadError, Record, RecordingReader, StreamId, Summary};
use rig_repro::plot::{Anchor, Canvas, find_font, fmt_tick, ticks};

use crate::SupervisorError;
use crate::offline::recording::recording_path;

/// Fault events listed one by one in report.md (the rest are counted).
pub const MAX_FAULT_ROWS: usize = 200;
/// Figure size, pixels.
pub const FIGURE_SIZE: (u32, u32) = (1100, 380);
/// The report's Markdown file in the output folder.
pub const REPORT_FILE: &str = "report.md";

/// `rig report`'s options.
#[derive(Debug, Clone, clap::Args)]
pub struct ReportArgs {
    /// The run: a directory holding run.rigrec, or a recording file.
    pub run: PathBuf,
    /// The folder to write report.md and the figures into [default: RUN/report, or
    /// FILE's folder/report].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Points per signal in the figures: longer runs are drawn as min/max envelopes of that
    /// many buckets.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(10..))]
    pub max_points: u64,
}

/// Why a report could not be made. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// The recording could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The output folder or a file in it is not usable (a file, the recording itself).
    #[error(transparent)]
    Output(#[from] rig_recorder::export::OutputError),
    /// An output file or the folder could not be written.
    #[error("{path}: {source}")]
    Write {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A figure could not be drawn or encoded.
    #[error("figure {path}: {message}")]
    Plot {
        /// The figure.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// One signal: at most `max` buckets of (t, min, max), plus whole-run statistics.
#[derive(Debug, Clone)]
struct Series {
    per_bucket: u64,
    n_bucket: u64,
    cur: (f64, f64, f64),
    pts: Vec<(f64, f64, f64)>,
    n: u64,
    finite: u64,
    sum: f64,
    min: f64,
    max: f64,
    last: f64,
}

impl Series {
    fn new(per_bucket: u64) -> Self {
        Self {
            per_bucket: per_bucket.max(1),
            n_bucket: 0,
            cur: (0.0, f64::INFINITY, f64::NEG_INFINITY),
            pts: Vec::new(),
            n: 0,
            finite: 0,
            sum: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            last: f64::NAN,
        }
    }

    fn push(&mut self, t: f64, v: f64) {
        self.n += 1;
        self.last = v;
        if v.is_finite() {
            self.finite += 1;
            self.sum += v;
            self.min = self.min.min(v);
            self.max = self.max.max(v);
            if self.n_bucket == 0 {
                self.cur.0 = t;
            }
            self.cur.1 = self.cur.1.min(v);
            self.cur.2 = self.cur.2.max(v);
        }
        self.n_bucket += 1;
        if self.n_bucket >= self.per_bucket {
            self.close();
        }
    }

    fn close(&mut self) {
        if self.cur.1 <= self.cur.2 {
            self.pts.push(self.cur);
        }
        self.n_bucket = 0;
        self.cur = (0.0, f64::INFINITY, f64::NEG_INFINITY);
    }

    fn mean(&self) -> f64 {
        if self.finite == 0 {
            f64::NAN
        } else {
            self.sum / self.finite as f64
        }
    }

    /// The polyline: through each bucket's min and max (a single sample: its value).
    fn line(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.pts.iter().flat_map(|&(t, lo, hi)| {
            let two = lo != hi;
            std::iter::once((t, lo)).chain(two.then_some((t, hi)))
        })
    }

    fn all_zero(&self) -> bool {
        self.finite == 0 || (self.min == 0.0 && self.max == 0.0)
    }
}

/// The signals of `rig/plant/state` the report shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sig {
    ThetaH,
    ThetaA,
    ThetaS,
    TauT,
    TauA,
    BH,
    BA,
    KH,
    KA,
    Duty,
    Lateral,
}

impl Sig {
    const ALL: [Sig; 11] = [
        Sig::ThetaH,
        Sig::ThetaA,
        Sig::ThetaS,
        Sig::TauT,
        Sig::TauA,
        Sig::BH,
        Sig::BA,
        Sig::KH,
        Sig::KA,
        Sig::Duty,
        Sig::Lateral,
    ];

    fn label(self) -> &'static str {
        match self {
            Sig::ThetaH => "θ_H [rad] (scenario's driver intent)",
            Sig::ThetaA => "θ_A [rad] (automation_intent_rad)",
            Sig::ThetaS => "θ_S [rad] (column_angle_rad)",
            Sig::TauT => "τ_T [N·m] (sensor_torque_nm)",
            Sig::TauA => "τ_A [N·m] (automation_torque_nm)",
            Sig::BH => "B̂_H [N·m·s/rad] (driver_damping_nms_per_rad)",
            Sig::BA => "B_A [N·m·s/rad] (automation_damping_nms_per_rad)",
            Sig::KH => "K̂_H [N·m/rad] (driver_stiffness_nm_per_rad)",
            Sig::KA => "K_A [N·m/rad] (automation_stiffness_nm_per_rad)",
            Sig::Duty => "duty [-1, 1] (duty)",
            Sig::Lateral => "y [m] (vehicle_lateral_position_m)",
        }
    }

    fn short(self) -> &'static str {
        match self {
            Sig::ThetaH => "θ_H",
            Sig::ThetaA => "θ_A",
            Sig::ThetaS => "θ_S",
            Sig::TauT => "τ_T",
            Sig::TauA => "τ_A",
            Sig::BH => "B_H est.",
            Sig::BA => "B_A",
            Sig::KH => "K_H est.",
            Sig::KA => "K_A",
            Sig::Duty => "duty",
            Sig::Lateral => "y",
        }
    }

    fn of(self, s: &RigState) -> f64 {
        match self {
            Sig::ThetaH => f64::NAN,
            Sig::ThetaA => s.automation_intent_rad,
            Sig::ThetaS => s.column_angle_rad,
            Sig::TauT => s.sensor_torque_nm,
            Sig::TauA => s.automation_torque_nm,
            Sig::BH => s.driver_damping_nms_per_rad,
            Sig::BA => s.automation_damping_nms_per_rad,
            Sig::KH => s.driver_stiffness_nm_per_rad,
            Sig::KA => s.automation_stiffness_nm_per_rad,
            Sig::Duty => s.duty,
            Sig::Lateral => s.vehicle_lateral_position_m,
        }
    }
}

/// A figure: its file, title and lines.
struct Figure {
    file: &'static str,
    title: &'static str,
    /// The y axis's quantity and unit, drawn above its tick labels.
    y_label: &'static str,
    lines: &'static [(Sig, RGBColor)],
}

const FIGURES: [Figure; 6] = [
    Figure {
        file: "intents.png",
        title: "Intents θ_H (red, scenario), θ_A (blue) and steering angle θ_S (black) [rad]",
        y_label: "θ [rad]",
        lines: &[
            (Sig::ThetaH, RED),
            (Sig::ThetaA, BLUE),
            (Sig::ThetaS, BLACK),
        ],
    },
    Figure {
        file: "torques.png",
        title: "Torques τ_T (black, torque sensor) and τ_A (blue, automation) [N·m]",
        y_label: "τ [N·m]",
        lines: &[(Sig::TauT, BLACK), (Sig::TauA, BLUE)],
    },
    Figure {
        file: "damping.png",
        title: "Damping B_H (red, the plant's estimate of the driver's) and B_A (blue, automation) [N·m·s/rad]",
        y_label: "B [N·m·s/rad]",
        lines: &[(Sig::BH, RED), (Sig::BA, BLUE)],
    },
    Figure {
        file: "stiffness.png",
        title: "Stiffness K_H (red, the plant's estimate of the driver's) and K_A (blue, automation) [N·m/rad]",
        y_label: "K [N·m/rad]",
        lines: &[(Sig::KH, RED), (Sig::KA, BLUE)],
    },
    Figure {
        file: "duty.png",
        title: "Motor duty requested by the plant [-1, 1]",
        y_label: "duty [1]",
        lines: &[(Sig::Duty, BLACK)],
    },
    Figure {
        file: "lateral.png",
        title: "Vehicle lateral position y [m]",
        y_label: "y [m]",
        lines: &[(Sig::Lateral, BLACK)],
    },
];

/// What the data pass collected.
struct Data {
    t0_ns: Option<u64>,
    t_last_ns: u64,
    series: Vec<Series>,
    theta_h: bool,
    timing: Option<LoopTiming>,
    timing_messages: u64,
    faults: Vec<(f64, Fault)>,
    fault_events: u64,
    fault_by_code: std::collections::BTreeMap<(u8, u8, bool), u64>,
    last_step_ns: Option<u64>,
}

fn stream_messages(s: &Summary, id: u8) -> u64 {
    s.seqs
        .iter()
        .filter(|((st, _), _)| *st == id)
        .map(|(_, r)| r.messages)
        .sum()
}

/// Progress of a pass on stderr, a line rewritten at every whole percent.
struct Progress {
    what: String,
    total: u64,
    shown: Option<u64>,
}

impl Progress {
    fn new(what: String, total: u64) -> Self {
        Self {
            what,
            total: total.max(1),
            shown: None,
        }
    }
    fn at(&mut self, offset: u64) {
        let pct = (offset.min(self.total) * 100) / self.total;
        if self.shown != Some(pct) {
            self.shown = Some(pct);
            let mut e = std::io::stderr().lock();
            let _ = write!(e, "\r{} {pct:3}%", self.what);
            let _ = e.flush();
        }
    }
    fn done(&mut self) {
        self.at(self.total);
        eprintln!();
    }
}

fn read_data(
    rec: &Path,
    summary: &Summary,
    max_points: u64,
    driver_intent: Option<&IntentProfile>,
) -> Result<Data, ReportError> {
    let n_state = stream_messages(summary, RigState::STREAM as u8);
    let per_bucket = n_state.div_ceil(max_points.max(1)).max(1);
    let mut d = Data {
        t0_ns: None,
        t_last_ns: 0,
        series: Sig::ALL.iter().map(|_| Series::new(per_bucket)).collect(),
        theta_h: driver_intent.is_some(),
        timing: None,
        timing_messages: 0,
        faults: Vec::new(),
        fault_events: 0,
        fault_by_code: std::collections::BTreeMap::new(),
        last_step_ns: None,
    };
    let size = std::fs::metadata(rec).map_or(0, |m| m.len());
    let mut progress = Progress::new(format!("rig report: reading {}", rec.display()), size);
    let mut r = RecordingReader::open(rec)?;
    let _ = r.header()?;
    let fault_t0 = |d: &Data, t_ns: u64| t_ns.saturating_sub(d.t0_ns.unwrap_or(0)) as f64 * 1e-9;
    let mut n = 0u64;
    while let Some(record) = r.next_record()? {
        n += 1;
        if n.is_multiple_of(4096) {
            progress.at(r.record_offset());
        }
        if let Record::Message { values, .. } = &record
            && d.t0_ns.is_none()
            && let Some(rig_recorder::Value::U64(t)) = values.get(1)
        {
            // Every contract message's second field is its stamp's t_ns: the run's time
            // axis starts at the first message's.
            d.t0_ns = Some(*t);
        }
        match record {
            Record::Message { stream, values, .. } => {
                if let Some(s) = r.decode_as::<RigState>(stream, &values)? {
                    let t0 = *d.t0_ns.get_or_insert(s.stamp.t_ns);
                    d.t_last_ns = s.stamp.t_ns;
                    let t = s.stamp.t_ns.saturating_sub(t0) as f64 * 1e-9;
                    for (i, sig) in Sig::ALL.iter().enumerate() {
                        let v = match (sig, driver_intent) {
                            (Sig::ThetaH, Some(p)) => p.at(t).angle_rad,
                            _ => sig.of(&s),
                        };
                        d.series[i].push(t, v);
                    }
                } else if let Some(t) = r.decode_as::<LoopTiming>(stream, &values)? {
                    d.timing = Some(t);
                    d.timing_messages += 1;
                } else if let Some(f) = r.decode_as::<Fault>(stream, &values)? {
                    d.fault_events += 1;
                    *d.fault_by_code
                        .entry((f.source, f.code, f.active))
                        .or_default() += 1;
                    if d.faults.len() < MAX_FAULT_ROWS {
                        let t = fault_t0(&d, f.stamp.t_ns);
                        d.faults.push((t, f));
                    }
                }
            }
            Record::Step { t_ns, .. } => d.last_step_ns = Some(t_ns),
            _ => {}
        }
    }
    progress.done();
    for s in &mut d.series {
        s.close();
    }
    Ok(d)
}

type Coords = plotters::coord::types::RangedCoordf64;

fn draw_figure(
    path: &Path,
    fig: &Figure,
    data: &Data,
    t_end: f64,
    fault_times: &[f64],
    font: Option<&ab_glyph::FontVec>,
) -> Result<(), ReportError> {
    let err = |m: String| ReportError::Plot {
        path: path.to_path_buf(),
        message: m,
    };
    let (w, h) = FIGURE_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let lines: Vec<(Sig, RGBColor, &Series)> = fig
        .lines
        .iter()
        .filter(|(s, _)| *s != Sig::ThetaH || data.theta_h)
        .map(|&(s, c)| (s, c, &data.series[s as usize]))
        .collect();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, _, s) in &lines {
        if s.finite > 0 {
            lo = lo.min(s.min);
            hi = hi.max(s.max);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (-1.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-3);
    let (lo, hi) = (lo - pad, hi + pad);
    let t_end = t_end.max(1e-3);
    let mut texts: Vec<(String, f32, f32, Anchor, [u8; 3])> = Vec::new();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let mut chart = ChartBuilder::on(&root)
            .margin_top(56)
            .margin_bottom(40)
            .margin_left(70)
            .margin_right(20)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(|e| err(e.to_string()))?;
        let grid = RGBColor(225, 225, 225);
        let yt = ticks(lo, hi, 6);
        let xt = ticks(0.0, t_end, 8);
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
        for &t in fault_times {
            chart
                .draw_series(LineSeries::new(
                    [(t, lo), (t, hi)],
                    RGBColor(255, 140, 0).stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?;
        }
        for (_, color, s) in &lines {
            chart
                .draw_series(LineSeries::new(s.line(), color.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?;
        }
        chart
            .plotting_area()
            .draw(&Rectangle::new([(0.0, lo), (t_end, hi)], BLACK))
            .map_err(|e| err(e.to_string()))?;
        let frame: &ChartContext<'_, _, Cartesian2d<Coords, Coords>> = &chart;
        let at = |x: f64, y: f64| {
            let (px, py) = frame.backend_coord(&(x, y));
            (px as f32, py as f32)
        };
        for &v in &yt {
            let (x, y) = at(0.0, v);
            texts.push((fmt_tick(v), x - 6.0, y, Anchor::Right, [0, 0, 0]));
        }
        for &t in &xt {
            let (x, y) = at(t, lo);
            texts.push((fmt_tick(t), x, y + 12.0, Anchor::Center, [0, 0, 0]));
        }
        let (x, y) = at(t_end / 2.0, lo);
        texts.push(("t [s]".into(), x, y + 30.0, Anchor::Center, [0, 0, 0]));
        let (x0, y0) = at(0.0, hi);
        texts.push((fig.title.into(), x0, y0 - 34.0, Anchor::Left, [0, 0, 0]));
        // The y axis's quantity and unit, over its tick labels (left margin).
        texts.push((
            fig.y_label.into(),
            x0 - 64.0,
            y0 - 12.0,
            Anchor::Left,
            [0, 0, 0],
        ));
        let (mut xr, yr) = at(t_end, hi);
        for (sig, c, _) in lines.iter().rev() {
            let label = sig.short();
            texts.push((label.into(), xr, yr - 12.0, Anchor::Right, [c.0, c.1, c.2]));
            xr -= 9.0 * label.chars().count() as f32 + 18.0;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let mut canvas = Canvas {
        buf: &mut buf,
        w,
        h,
        font,
    };
    for (s, x, y, a, rgb) in &texts {
        canvas.text(s, *x, *y, 14.0, *a, *rgb);
    }
    image::save_buffer(path, &buf, w, h, image::ColorType::Rgb8).map_err(|e| err(e.to_string()))
}

/// `YYYY-MM-DD hh:mm:ss UTC` of ns since the Unix epoch.
fn utc(unix_ns: u64) -> String {
    let secs = unix_ns / 1_000_000_000;
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil from days (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

fn num(v: f64) -> String {
    if v.is_nan() {
        "—".into()
    } else {
        format!("{v:.4}")
    }
}

fn service_name(code: u8) -> String {
    ServiceId::from_code(code).map_or(format!("#{code}"), |s| s.name().to_string())
}

fn fault_name(code: u8) -> String {
    FaultCode::from_code(code).map_or(format!("#{code}"), |c| c.name().to_string())
}

fn severity_name(code: u8) -> &'static str {
    match code {
        0 => Severity::Info.name(),
        1 => Severity::Warning.name(),
        2 => Severity::Safety.name(),
        _ => "?",
    }
}

/// The report as Markdown.
fn markdown(
    rec: &Path,
    header: &Header,
    summary: &Summary,
    data: &Data,
    preset: &str,
    figures: &[&Figure],
    per_bucket: u64,
) -> String {
    let mut m = String::new();
    let duration_s = match (data.t0_ns, data.last_step_ns) {
        (_, Some(t)) if header.clock == "lock-step" => t as f64 * 1e-9,
        (Some(t0), _) => data.t_last_ns.saturating_sub(t0) as f64 * 1e-9,
        _ => 0.0,
    };
    let _ = writeln!(m, "# Run report: {}\n", header.scenario_name);
    let _ = writeln!(
        m,
        "Made by `rig report` from `{}`. Every number below is read from that file.\n",
        rec.display()
    );
    let _ = writeln!(m, "## The run\n");
    let _ = writeln!(m, "| | |\n|---|---|");
    let _ = writeln!(m, "| scenario | {} |", header.scenario_name);
    let _ = writeln!(m, "| preset | {preset} |");
    let _ = writeln!(m, "| clock | {} |", header.clock);
    let _ = writeln!(m, "| duration | {duration_s:.3} s |");
    let _ = writeln!(m, "| plant step | {} µs |", header.step_ns / 1000);
    let _ = writeln!(m, "| bus | {} (`{}`) |", header.bus, header.bus_name);
    let _ = writeln!(m, "| domain | {} |", header.domain);
    let _ = writeln!(m, "| recorded | {} |", utc(header.created_unix_ns));
    for (k, v) in &header.versions {
        let _ = writeln!(m, "| version {k} | {v} |");
    }
    let _ = writeln!(
        m,
        "\nThe scenario and configuration in force are in the recording's header \
         (`rig export` / the MCAP attachments `scenario.toml`, `config.toml`).\n"
    );

    let c = summary.counters.clone().unwrap_or_default();
    let _ = writeln!(m, "## Loss check\n");
    let _ = writeln!(
        m,
        "**{}**\n",
        if summary.complete() {
            "complete: no sample or frame lost (sequence numbers and counters agree)".to_string()
        } else {
            "NOT proven complete".to_string()
        }
    );
    let _ = writeln!(m, "Run ended: {}.\n", summary.end_in_words());
    let problems = summary.problems(header);
    if !problems.is_empty() {
        let _ = writeln!(m, "What is missing:\n");
        for p in &problems {
            let _ = writeln!(m, "* {p}");
        }
        let _ = writeln!(m);
    }
    let from = summary.counters_source(header);
    let _ = writeln!(
        m,
        "Counts without a qualifier are of the file's own records; \"recorder received/lost\" \
         are the recorder's counters, from {from}.\n"
    );
    let _ = writeln!(
        m,
        "records {}, steps {}, CAN frames {} (recorder received {}, lost {}), sequence gaps {}, \
         recorder lost {}, ended cleanly: {}, cut: {}, damaged ranges: {}\n",
        summary.records,
        summary.steps,
        summary.can_frames,
        c.can_received,
        c.can_lost,
        summary.missing(),
        summary.lost(),
        if summary.ended { "yes" } else { "no" },
        summary
            .truncation
            .map_or("no".to_string(), |t| t.to_string()),
        summary.damages.len()
    );
    let _ = writeln!(
        m,
        "| stream | topic | messages in file | recorder received | recorder lost |\n|---|---|---:|---:|---:|"
    );
    for info in &header.streams {
        let (rx, lost) = c
            .streams
            .iter()
            .find(|s| s.stream == info.id)
            .map_or((0, 0), |s| (s.received, s.lost));
        let name = StreamId::from_id(info.id).map_or(info.type_name.as_str(), |s| s.short_name());
        let _ = writeln!(
            m,
            "| {name} | `{}` | {} | {rx} | {lost} |",
            info.topic,
            stream_messages(summary, info.id)
        );
    }

    let _ = writeln!(m, "\n## Time series (`rig/plant/state`)\n");
    let n_state = data.series.first().map_or(0, |s| s.n);
    let _ = writeln!(
        m,
        "{n_state} rig-state samples{}. θ_H is the scenario's simulated driver intent at each \
         sample's time (the rig does not measure it); B̂_H and K̂_H are the plant's estimates \
         of the driver's impedance. Orange vertical lines: fault events.\n",
        if per_bucket > 1 {
            format!(", drawn as min/max envelopes of {per_bucket} samples each")
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        m,
        "| signal | min | max | mean | final |\n|---|---:|---:|---:|---:|"
    );
    for sig in Sig::ALL {
        if sig == Sig::ThetaH && !data.theta_h {
            continue;
        }
        let s = &data.series[sig as usize];
        if sig == Sig::Lateral && s.all_zero() {
            continue;
        }
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} |",
            sig.label(),
            num(if s.finite > 0 { s.min } else { f64::NAN }),
            num(if s.finite > 0 { s.max } else { f64::NAN }),
            num(s.mean()),
            num(s.last)
        );
    }
    if data.series[Sig::Lateral as usize].all_zero() {
        let _ = writeln!(
            m,
            "\nThe vehicle's lateral position is 0 throughout (no vehicle model in this run): not drawn."
        );
    }
    let _ = writeln!(m);
    for f in figures {
        let _ = writeln!(m, "![{}]({})\n", f.title, f.file);
    }

    let _ = writeln!(m, "## Loop timing (`rig/plant/timing`)\n");
    match &data.timing {
        Some(t) => {
            let q = |h, q| LoopTiming::quantile_us(h, q);
            let _ = writeln!(
                m,
                "{} timing messages; the last one's counters and histograms cover the whole run{}.\n",
                data.timing_messages,
                if header.clock == "lock-step" {
                    " (lock-step: lateness is measured against wall-clock ticks that lock-step does \
                     not keep, so only compute time means much)"
                } else {
                    ""
                }
            );
            let _ = writeln!(m, "| | |\n|---|---:|");
            let _ = writeln!(m, "| cycles | {} |", t.cycles);
            let _ = writeln!(m, "| skipped cycles | {} |", t.skipped);
            let _ = writeln!(m, "| overruns | {} |", t.overruns);
            let _ = writeln!(
                m,
                "| lateness p50 / p99 / p99.9 | < {} / < {} / < {} µs |",
                q(&t.lateness_us_log2, 0.5),
                q(&t.lateness_us_log2, 0.99),
                q(&t.lateness_us_log2, 0.999)
            );
            let _ = writeln!(m, "| lateness max | {} µs |", t.max_lateness_ns / 1000);
            let _ = writeln!(
                m,
                "| compute p50 / p99 / p99.9 | < {} / < {} / < {} µs |",
                q(&t.compute_us_log2, 0.5),
                q(&t.compute_us_log2, 0.99),
                q(&t.compute_us_log2, 0.999)
            );
            let _ = writeln!(m, "| compute max | {} µs |", t.max_compute_ns / 1000);
            let _ = writeln!(
                m,
                "\nQuantiles are upper edges of log2-µs histogram buckets (`< 8 µs`: in the bucket [4, 8) µs).\n"
            );
        }
        None => {
            let _ = writeln!(m, "No timing message in the recording.\n");
        }
    }

    let _ = writeln!(m, "## Faults (`rig/safety/fault`)\n");
    if data.fault_events == 0 {
        let _ = writeln!(m, "0 fault events.");
    } else {
        let _ = writeln!(m, "{} fault events.\n", data.fault_events);
        let _ = writeln!(
            m,
            "| source | fault | severity | raised / cleared | events |\n|---|---|---|---|---:|"
        );
        for ((src, code, active), n) in &data.fault_by_code {
            let _ = writeln!(
                m,
                "| {} | {} | {} | {} | {n} |",
                service_name(*src),
                fault_name(*code),
                FaultCode::from_code(*code).map_or("?", |c| c.severity().name()),
                if *active { "raised" } else { "cleared" }
            );
        }
        let _ = writeln!(
            m,
            "\n| t [s] | source | fault | severity | state | value | limit | detail |\n|---:|---|---|---|---|---:|---:|---:|"
        );
        for (t, f) in &data.faults {
            let _ = writeln!(
                m,
                "| {t:.3} | {} | {} | {} | {} | {} | {} | {} |",
                service_name(f.source),
                fault_name(f.code),
                severity_name(f.severity),
                if f.active { "raised" } else { "cleared" },
                f.value,
                f.limit,
                f.detail
            );
        }
        if data.fault_events > data.faults.len() as u64 {
            let _ = writeln!(
                m,
                "\n{} more events not listed (the first {MAX_FAULT_ROWS} are).",
                data.fault_events - data.faults.len() as u64
            );
        }
    }
    m
}

fn report_err(e: ReportError) -> SupervisorError {
    let what = match &e {
        ReportError::Read(_) => "reading the recording",
        ReportError::Output(_) => "the report's folder",
        ReportError::Write { .. } => "writing the report",
        ReportError::Plot { .. } => "drawing the report's figures",
    };
    SupervisorError::Setup {
        what: format!("rig report: {what}"),
        reason: e.to_string(),
    }
}

/// Checks the output folder before the recording is read: a directory or absent, and none
/// of the report's files the recording itself.
fn check_out(rec: &Path, out: &Path) -> Result<(), ReportError> {
    rig_recorder::export::check_output_dir(out)?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        let mut a = Some(parent);
        while let Some(p) = a {
            if let Ok(m) = std::fs::metadata(p) {
                if !m.is_dir() {
                    return Err(rig_recorder::export::OutputError::NotADirectory {
                        path: p.into(),
                    }
                    .into());
                }
                break;
            }
            a = p.parent().filter(|p| !p.as_os_str().is_empty());
        }
    }
    for f in std::iter::once(REPORT_FILE).chain(FIGURES.iter().map(|f| f.file)) {
        rig_recorder::export::check_output(rec, &out.join(f), true)?;
    }
    Ok(())
}

/// What [`make_report`] wrote.
#[derive(Debug, Clone)]
pub struct ReportFiles {
    /// report.md.
    pub markdown: PathBuf,
    /// The figures.
    pub figures: Vec<PathBuf>,
    /// The recording proved itself complete and its run ended normally.
    pub complete: bool,
    /// The recording was cut.
    pub truncated: bool,
    /// What keeps it from being proven complete ([`Summary::problems`]).
    pub problems: Vec<String>,
}

/// Writes the report of recording `rec` into `out`.
pub fn make_report(rec: &Path, out: &Path, max_points: u64) -> Result<ReportFiles, ReportError> {
    check_out(rec, out)?;
    std::fs::create_dir_all(out).map_err(|source| ReportError::Write {
        path: out.into(),
        source,
    })?;
    eprintln!("rig report: checking {}", rec.display());
    let (header, summary) = Summary::of_file(rec)?;
    let scenario = match Scenario::from_toml_str(&header.scenario_toml, "the recording's header") {
        Ok(s) => Some(s),
        Err(e) => {
            tracing::warn!(
                "rig report: {}: the header's scenario does not parse ({e}): no θ_H, no preset",
                rec.display()
            );
            None
        }
    };
    let preset = scenario
        .as_ref()
        .map_or("—".to_string(), |s| s.preset.clone());
    let data = read_data(
        rec,
        &summary,
        max_points,
        scenario.as_ref().map(|s| &s.driver.intent),
    )?;
    let font = find_font();
    if font.is_none() {
        tracing::warn!("rig report: no TrueType font found: figures without text");
    }
    let t_end = data
        .t0_ns
        .map_or(1.0, |t0| data.t_last_ns.saturating_sub(t0) as f64 * 1e-9);
    let fault_times: Vec<f64> = data
        .faults
        .iter()
        .filter(|(_, f)| f.active)
        .map(|(t, _)| *t)
        .collect();
    let mut drawn: Vec<&Figure> = Vec::new();
    let mut figures = Vec::new();
    for fig in &FIGURES {
        if fig.file == "lateral.png" && data.series[Sig::Lateral as usize].all_zero() {
            continue;
        }
        let path = out.join(fig.file);
        draw_figure(&path, fig, &data, t_end, &fault_times, font.as_ref())?;
        drawn.push(fig);
        figures.push(path);
    }
    let n_state = stream_messages(&summary, RigState::STREAM as u8);
    let per_bucket = n_state.div_ceil(max_points.max(1)).max(1);
    let md = markdown(rec, &header, &summary, &data, &preset, &drawn, per_bucket);
    let md_path = out.join(REPORT_FILE);
    std::fs::write(&md_path, md).map_err(|source| ReportError::Write {
        path: md_path.clone(),
        source,
    })?;
    Ok(ReportFiles {
        markdown: md_path,
        figures,
        complete: summary.complete(),
        truncated: summary.truncation.is_some(),
        problems: summary.problems(&header),
    })
}

/// `rig report`.
pub fn report(args: &ReportArgs) -> Result<ExitCode, SupervisorError> {
    let rec = recording_path(&args.run);
    let out = args.out.clone().unwrap_or_else(|| {
        if args.run.is_dir() {
            args.run.join("report")
        } else {
            args.run
                .parent()
                .unwrap_or_else(|| Path::new("."))
                .join("report")
        }
    });
    let r = make_report(&rec, &out, args.max_points).map_err(report_err)?;
    println!(
        "rig report: {} and {} figures in {}; recording {}",
        r.markdown.display(),
        r.figures.len(),
        out.display(),
        if r.complete {
            "complete: no sample or frame lost"
        } else {
            "NOT proven complete"
        }
    );
    for p in &r.problems {
        println!("rig report: missing: {p}");
    }
    // The report covers what could be read; the exit code says whether that is all.
    Ok(if r.complete {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_figure_labels_its_y_axis_with_a_unit() {
        for f in &FIGURES {
            let (q, unit) = f.y_label.split_once(' ').unwrap_or_default();
            assert!(
                !q.is_empty() && unit.starts_with('[') && unit.ends_with(']'),
                "{}: {:?}",
                f.file,
                f.y_label
            );
        }
    }

    #[test]
    fn utc_formats_unix_time() {
        assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(
            utc(1_700_000_000 * 1_000_000_000),
            "2023-11-14 22:13:20 UTC"
        );
        assert_eq!(utc(951_782_400 * 1_000_000_000), "2000-02-29 00:00:00 UTC");
    }

    #[test]
    fn series_keeps_at_most_one_min_max_bucket_per_n_samples_and_whole_run_stats() {
        let mut s = Series::new(10);
        for k in 0..10_005u64 {
            let v = if k == 4321 { 7.0 } else { (k % 10) as f64 };
            s.push(k as f64, if k == 99 { f64::NAN } else { v });
        }
        s.close();
        assert_eq!(
            s.pts.len(),
            1001,
            "1000 full buckets and the partial last one"
        );
        assert_eq!(s.n, 10_005);
        assert_eq!(s.finite, 10_004);
        assert_eq!((s.min, s.max), (0.0, 9.0));
        assert_eq!(s.last, 4.0);
        assert_eq!(s.pts[0], (0.0, 0.0, 9.0));
        assert_eq!(s.pts[432], (4320.0, 0.0, 9.0));
        assert_eq!(s.line().count(), 2 * 1001);
        let mut z = Series::new(1);
        z.push(0.0, 0.0);
        assert!(z.all_zero());
    }
}
