//! Draws the course of a seed as a PNG (seed Fig. 3.3): road, shoulders, centreline,
//! obstacles, the automation's reference path of the seed's run plan (dotted black), the
//! driver's instructed path (dotted blue) and the kinematic vehicle's closed-loop trajectory
//! when the automation drives alone (green). `rig course draw` draws the same figure.
//!
//! ```sh
//! cargo run -p rig-world --example draw_course -- --seed 1 --out docs/figures/course-seed1.png
//! ```
//!
//! Options: `--seed N` (course seed, default 1; the run plan uses the same seed),
//! `--run-seed N`, `--preset NAME` or `--config FILE` (default the `seed-ch2-assistive`
//! preset), `--px-per-m X` (default 2), `--course-out FILE` and `--plan-out FILE` (also
//! save the course and the run plan as TOML), `--no-paths` (the course alone).

#![allow(clippy::print_stdout)]

use rig_config::RigConfig;
use rig_world::{Course, RunPlan, draw_png, figure_options};
use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("draw_course: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut seed = 1u64;
    let mut run_seed = None;
    let mut out = PathBuf::from("course.png");
    let mut cfg = None;
    let mut ppm = 2.0;
    let mut paths = true;
    let (mut course_out, mut plan_out) = (None, None);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || args.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--seed" => seed = val()?.parse()?,
            "--run-seed" => run_seed = Some(val()?.parse()?),
            "--out" => out = PathBuf::from(val()?),
            "--preset" => cfg = Some(RigConfig::preset(&val()?)?),
            "--config" => cfg = Some(RigConfig::load(&PathBuf::from(val()?))?),
            "--px-per-m" => ppm = val()?.parse()?,
            "--course-out" => course_out = Some(PathBuf::from(val()?)),
            "--plan-out" => plan_out = Some(PathBuf::from(val()?)),
            "--no-paths" => paths = false,
            other => return Err(format!("unknown option {other}").into()),
        }
    }
    let cfg = match cfg {
        Some(c) => c,
        None => RigConfig::preset(rig_config::presets::DEFAULT)?,
    };
    let course = Course::generate(&cfg.course, seed)?;
    let plan = RunPlan::new(&course, &cfg.protocol, run_seed.unwrap_or(seed))?;
    let (opts, summary) = figure_options(&course, paths.then_some(&plan), &cfg, ppm)?;
    if let Some(s) = summary {
        println!(
            "closed loop: {} steps, smallest footprint-to-obstacle gap {:.3} m",
            s.trace.samples.len(),
            s.smallest_gap_m
        );
    }
    draw_png(&course, &opts, &out)?;
    let (l, r) = course.turn_counts();
    println!(
        "course seed {seed}: {:.3} m, {l} left and {r} right turns, {} obstacles; wrote {}",
        course.length_m(),
        course.obstacles().len(),
        out.display()
    );
    if let Some(p) = course_out {
        course.save(&p)?;
        println!("wrote {}", p.display());
    }
    if let Some(p) = plan_out {
        plan.save(&p)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
