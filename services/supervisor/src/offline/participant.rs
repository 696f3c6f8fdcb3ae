//! `rig participant`: the participants' grip calibrations (seed §3.2.3, Eq. 3.3; issue #15
//! item 4) in a calibration store, one file `<id>.toml` per participant
//! (`rig_config::calibration`, docs/participants.md). `calibrate` writes one, from values the
//! experimenter enters or from a simulated participant drawn from a population; `show`
//! prints one. An adaptive run needs its participant's calibration.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use rig_config::calibration::is_participant_id;
use rig_config::{CalibrationMethod, CalibrationStore, GripCalibration, fmt_num};
use rig_emu::participant::{MAX_PARTICIPANTS, Population};

use crate::SupervisorError;

/// `rig participant`'s subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum ParticipantCommand {
    /// Store a participant's grip calibration (G_f,min and G_f,max of Eq. 3.3): the values
    /// entered (`--relaxed-n X --max-n Y`) or a simulated participant's (`--population
    /// NAME|FILE --index I --seed S`). An existing calibration is kept unless `--force`.
    Calibrate(CalibrateArgs),
    /// Print a participant's stored grip calibration.
    Show {
        /// The calibration store: a directory with one `<id>.toml` per participant.
        #[arg(long)]
        store: PathBuf,
        /// The participant's id.
        #[arg(long)]
        id: String,
    },
}

/// `rig participant calibrate`.
#[derive(Debug, clap::Args)]
#[command(group(
    clap::ArgGroup::new("values")
        .required(true)
        .args(["relaxed_n", "population"])
))]
pub struct CalibrateArgs {
    /// The calibration store: a directory with one `<id>.toml` per participant (created if
    /// missing).
    #[arg(long)]
    pub store: PathBuf,
    /// The participant's id (1-32 of A-Z a-z 0-9 _ -). With `--population` the drawn
    /// participant's id is used; `--id`, if given, must be that id.
    #[arg(long, required_unless_present = "population")]
    pub id: Option<String>,
    /// The relaxed grip G_f,min in N (method `entered`).
    #[arg(
        long,
        requires = "max_n",
        conflicts_with = "population",
        allow_negative_numbers = true
    )]
    pub relaxed_n: Option<f64>,
    /// The maximal grip G_f,max in N (method `entered`).
    #[arg(long, requires = "relaxed_n", allow_negative_numbers = true)]
    pub max_n: Option<f64>,
    /// Where the entered values come from (free text, stored as `source`).
    #[arg(long, requires = "relaxed_n")]
    pub source: Option<String>,
    /// A population (a shipped name or a file): store the calibration of its participant
    /// `--index` drawn with `--seed` (method `simulated`).
    #[arg(long, requires_all = ["index", "seed"])]
    pub population: Option<String>,
    /// The participant's index in the draw, from 0 (index 0 is `sim-001` of `seed-ch3`).
    #[arg(long, requires = "population")]
    pub index: Option<usize>,
    /// The population seed of the draw.
    #[arg(long, requires = "population")]
    pub seed: Option<u64>,
    /// Replace an existing calibration of this participant.
    #[arg(long)]
    pub force: bool,
}

/// `rig participant ...`.
#[derive(Debug, clap::Args)]
pub struct ParticipantArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: ParticipantCommand,
}

fn setup(what: String, e: impl std::fmt::Display) -> SupervisorError {
    SupervisorError::Setup {
        what,
        reason: e.to_string(),
    }
}

/// `--population NAME|FILE`: a shipped population by name, else a population file.
fn population(arg: &str) -> Result<Population, SupervisorError> {
    let what = || format!("participant calibrate --population {arg}");
    if rig_config::populations::population_text(arg).is_some() {
        return Population::shipped(arg).map_err(|e| setup(what(), e));
    }
    let path = Path::new(arg);
    if !path.is_file() {
        return Err(setup(
            what(),
            format!(
                "neither a shipped population (known: {}) nor a file",
                rig_config::populations::names().join(", ")
            ),
        ));
    }
    Population::load(path).map_err(|e| setup(what(), e))
}

/// The calibration that `calibrate` stores.
fn calibration(a: &CalibrateArgs) -> Result<GripCalibration, SupervisorError> {
    if let Some(id) = &a.id
        && !is_participant_id(id)
    {
        return Err(setup(
            format!("participant calibrate --id {id:?}"),
            format!("expected {}", rig_config::calibration::PARTICIPANT_ID_RULE),
        ));
    }
    let cal = match (&a.population, a.relaxed_n, a.max_n) {
        (Some(pop), _, _) => {
            let (Some(index), Some(seed)) = (a.index, a.seed) else {
                return Err(setup(
                    format!("participant calibrate --population {pop}"),
                    "needs --index and --seed",
                ));
            };
            if index >= MAX_PARTICIPANTS {
                return Err(setup(
                    format!("participant calibrate --index {index}"),
                    format!("expected an index below {MAX_PARTICIPANTS}"),
                ));
            }
            let p = population(pop)?;
            let drawn = p.draw_one(seed, index);
            if let Some(id) = &a.id
                && *id != drawn.id
            {
                return Err(setup(
                    format!("participant calibrate --id {id}"),
                    format!(
                        "participant {index} of population {} (seed {seed}) is {}: pass --id {} or leave --id out",
                        p.name, drawn.id, drawn.id
                    ),
                ));
            }
            let (relaxed, max) = drawn.calibration_n();
            GripCalibration {
                participant: drawn.id.clone(),
                relaxed_grip_n: relaxed,
                max_grip_n: max,
                method: CalibrationMethod::Simulated,
                source: Some(format!(
                    "population {}{}, seed {seed}, index {index}: simulated participant {}",
                    p.name,
                    if rig_config::populations::population_text(pop).is_some() {
                        " (shipped)".to_string()
                    } else {
                        format!(" (file {pop})")
                    },
                    drawn.id
                )),
            }
        }
        (None, Some(relaxed), Some(max)) => GripCalibration {
            participant: a.id.clone().unwrap_or_default(),
            relaxed_grip_n: relaxed,
            max_grip_n: max,
            method: CalibrationMethod::Entered,
            source: a.source.clone(),
        },
        _ => {
            return Err(setup(
                "participant calibrate".into(),
                "needs --relaxed-n and --max-n, or --population, --index and --seed",
            ));
        }
    };
    let what = match (a.relaxed_n, a.max_n) {
        (Some(r), Some(m)) => format!(
            "participant calibrate --id {} --relaxed-n {} --max-n {}",
            cal.participant,
            fmt_num(r),
            fmt_num(m)
        ),
        _ => format!(
            "participant calibrate: the drawn participant {}",
            cal.participant
        ),
    };
    cal.check(&what).map_err(|e| {
        let issues: Vec<_> = e.issues().iter().map(ToString::to_string).collect();
        setup(what.clone(), issues.join("; "))
    })?;
    Ok(cal)
}

fn describe(cal: &GripCalibration, file: &Path) -> String {
    let mut s = format!(
        "participant {} ({}):\n  relaxed grip G_f,min = {} N\n  maximal grip G_f,max = {} N\n  method: {}",
        cal.participant,
        file.display(),
        fmt_num(cal.relaxed_grip_n),
        fmt_num(cal.max_grip_n),
        cal.method
    );
    if let Some(src) = &cal.source {
        s.push_str(&format!("\n  source: {src}"));
    }
    s
}

/// Runs `rig participant`.
#[allow(clippy::print_stdout)]
pub fn participant(args: &ParticipantArgs) -> Result<ExitCode, SupervisorError> {
    match &args.command {
        ParticipantCommand::Calibrate(a) => {
            let cal = calibration(a)?;
            let store = CalibrationStore::new(&a.store);
            let file = store.save(&cal, a.force).map_err(|e| {
                setup(
                    format!(
                        "participant calibrate --store {} (participant {})",
                        a.store.display(),
                        cal.participant
                    ),
                    e,
                )
            })?;
            println!("{}\nwrote {}", describe(&cal, &file), file.display());
        }
        ParticipantCommand::Show { store, id } => {
            let s = CalibrationStore::new(store);
            let cal = s.load(id).map_err(|e| {
                setup(
                    format!("participant show --store {} --id {id}", store.display()),
                    e,
                )
            })?;
            let file = s.path_for(id).map_err(|e| {
                setup(
                    format!("participant show --store {} --id {id}", store.display()),
                    e,
                )
            })?;
            println!("{}", describe(&cal, &file));
        }
    }
    Ok(ExitCode::SUCCESS)
}
