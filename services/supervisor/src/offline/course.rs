//! `rig course`: the chapter-3 course and run plans as files (docs/world.md): generate a
//! course from a seed, shuffle a run plan (Table 3.2) onto it, check both, and draw them as a
//! PNG (seed Fig. 3.3). A study fixes its courses and plans with these files.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use rig_config::RigConfig;
use rig_world::{Course, ReferencePath, RunPlan, draw_png, figure_options};

use crate::SupervisorError;

/// `rig course`'s subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum CourseCommand {
    /// Generate a course from a seed under `[course]` and save it as TOML.
    Generate {
        /// The course seed.
        #[arg(long)]
        seed: u64,
        /// Where to write the course (TOML).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        config: ConfigChoice,
    },
    /// Shuffle the protocol of `[protocol]` (Table 3.2) onto a course's obstacles with a run
    /// seed and save the run plan as TOML.
    Plan {
        /// The course file.
        #[arg(long)]
        course: PathBuf,
        /// The run seed (the order of the protocol's entries).
        #[arg(long)]
        run_seed: u64,
        /// Where to write the run plan (TOML).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        config: ConfigChoice,
    },
    /// Load a course (and a run plan) and check it: the course file's own rules, its
    /// dimensions and obstacle count against `[course]`, and with `--plan` the plan against
    /// the course and `[protocol]` and both of the run's paths (the automation's and the
    /// driver's instructed one) against `[pursuit]`. Prints a summary, exit 0 when valid.
    Check {
        /// The course file.
        course: PathBuf,
        /// A run plan to check against the course and the protocol.
        #[arg(long)]
        plan: Option<PathBuf>,
        #[command(flatten)]
        config: ConfigChoice,
    },
    /// Draw a course as a PNG: road, shoulders, centreline, obstacles; with `--plan` also the
    /// driver's instructed path (dotted blue), the automation's reference path (dotted black)
    /// and the automation driving alone (green).
    Draw {
        /// The course file.
        course: PathBuf,
        /// Where to write the PNG.
        #[arg(long)]
        out: PathBuf,
        /// A run plan whose paths to draw.
        #[arg(long)]
        plan: Option<PathBuf>,
        /// Pixels per metre.
        #[arg(long, default_value_t = 2.0)]
        px_per_m: f64,
        #[command(flatten)]
        config: ConfigChoice,
    },
}

/// The configuration whose `[course]`, `[pursuit]`, `[protocol]` and `[vehicle]` apply.
#[derive(Debug, Clone, clap::Args)]
pub struct ConfigChoice {
    /// A configuration file [default: the `seed-ch2-assistive` preset].
    #[arg(long, conflicts_with = "preset")]
    pub config: Option<PathBuf>,
    /// A shipped preset by name.
    #[arg(long)]
    pub preset: Option<String>,
}

impl ConfigChoice {
    fn load(&self) -> Result<RigConfig, SupervisorError> {
        let r = match (&self.config, &self.preset) {
            (Some(f), _) => RigConfig::load(f),
            (None, Some(p)) => RigConfig::preset(p),
            (None, None) => RigConfig::preset(rig_config::presets::DEFAULT),
        };
        r.map_err(|source| {
            SupervisorError::Service(rig_service::ServiceError::Config {
                service: "rig",
                source,
            })
        })
    }
}

/// `rig course ...`.
#[derive(Debug, clap::Args)]
pub struct CourseArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: CourseCommand,
}

fn setup(what: String, e: impl std::fmt::Display) -> SupervisorError {
    SupervisorError::Setup {
        what,
        reason: e.to_string(),
    }
}

fn load_course(path: &Path) -> Result<Course, SupervisorError> {
    Course::load(path).map_err(|e| setup(format!("course {}", path.display()), e))
}

fn load_plan(path: &Path, course: &Course, cfg: &RigConfig) -> Result<RunPlan, SupervisorError> {
    let what = || format!("run plan {}", path.display());
    let plan = RunPlan::load(path).map_err(|e| setup(what(), e))?;
    plan.check_against(course, &cfg.protocol)
        .map_err(|e| setup(what(), e))?;
    // Both paths of the run must exist: the automation's and the driver's instructed one.
    for (who, sides) in [
        ("the automation's", plan.automation_sides()),
        ("the driver's instructed", plan.human_sides()),
    ] {
        ReferencePath::around_obstacles(course, &sides, &cfg.pursuit)
            .map_err(|e| setup(format!("{} path of {}", who, path.display()), e))?;
    }
    Ok(plan)
}

/// A course file made under other `[course]` dimensions than the configuration's: named.
fn check_dimensions(path: &Path, course: &Course, cfg: &RigConfig) -> Result<(), SupervisorError> {
    let (s, c) = (course.spec(), &cfg.course);
    for (field, file, config) in [
        ("road_width_m", s.road_width_m, c.road_width_m),
        ("shoulder_width_m", s.shoulder_width_m, c.shoulder_width_m),
        (
            "obstacle_diameter_m",
            s.obstacle_diameter_m,
            c.obstacle_diameter_m,
        ),
        ("visibility_m", s.visibility_m, c.visibility_m),
    ] {
        if file.to_bits() != config.to_bits() {
            return Err(setup(
                format!("course {}", path.display()),
                format!(
                    "{field} = {} differs from the configuration's course.{field} = {}",
                    rig_config::fmt_num(file),
                    rig_config::fmt_num(config)
                ),
            ));
        }
    }
    let n = course.obstacles().len() as u64;
    if n != cfg.course.obstacle_count {
        return Err(setup(
            format!("course {}", path.display()),
            format!(
                "{n} obstacles, the configuration's course.obstacle_count is {}",
                cfg.course.obstacle_count
            ),
        ));
    }
    Ok(())
}

fn summary(course: &Course) -> String {
    let (l, r) = course.turn_counts();
    format!(
        "course seed {}: {:.3} m, {l} left and {r} right turns, {} obstacles",
        course.seed(),
        course.length_m(),
        course.obstacles().len()
    )
}

/// Runs `rig course`.
#[allow(clippy::print_stdout)]
pub fn course(args: &CourseArgs) -> Result<ExitCode, SupervisorError> {
    match &args.command {
        CourseCommand::Generate { seed, out, config } => {
            let cfg = config.load()?;
            let course = Course::generate(&cfg.course, *seed)
                .map_err(|e| setup(format!("course seed {seed}"), e))?;
            course
                .save(out)
                .map_err(|e| setup(format!("writing {}", out.display()), e))?;
            println!("{}; wrote {}", summary(&course), out.display());
        }
        CourseCommand::Plan {
            course,
            run_seed,
            out,
            config,
        } => {
            let cfg = config.load()?;
            let c = load_course(course)?;
            let plan = RunPlan::new(&c, &cfg.protocol, *run_seed)
                .map_err(|e| setup(format!("run plan for {}", course.display()), e))?;
            plan.save(out)
                .map_err(|e| setup(format!("writing {}", out.display()), e))?;
            println!(
                "run seed {run_seed} on course seed {}: {} obstacles; wrote {}",
                c.seed(),
                plan.obstacles.len(),
                out.display()
            );
        }
        CourseCommand::Check {
            course,
            plan,
            config,
        } => {
            let cfg = config.load()?;
            let c = load_course(course)?;
            check_dimensions(course, &c, &cfg)?;
            println!("{}: valid", summary(&c));
            if let Some(p) = plan {
                let plan = load_plan(p, &c, &cfg)?;
                println!(
                    "run plan {} (run seed {}): valid for this course and [protocol]",
                    p.display(),
                    plan.run_seed
                );
            }
        }
        CourseCommand::Draw {
            course,
            out,
            plan,
            px_per_m,
            config,
        } => {
            let cfg = config.load()?;
            let c = load_course(course)?;
            let plan = match plan {
                Some(p) => Some(load_plan(p, &c, &cfg)?),
                None => None,
            };
            let (opts, fig) = figure_options(&c, plan.as_ref(), &cfg, *px_per_m)
                .map_err(|e| setup(format!("the paths of {}", course.display()), e))?;
            draw_png(&c, &opts, out).map_err(|e| setup(format!("drawing {}", out.display()), e))?;
            println!("{}; wrote {}", summary(&c), out.display());
            if let Some(f) = fig {
                println!(
                    "automation alone: smallest footprint-to-obstacle gap {:.3} m",
                    f.smallest_gap_m
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
