//! `rig study analyze`: a study's (or `rig metrics`') metrics CSV through
//! [`rig_study::analysis`] into `analysis/`: `report.md` (Tables 3.3-3.7 in the seed's layout,
//! the ANOVAs, post-hoc tests and the hits' logistic regression), `tables.csv` and
//! `tests.csv` (docs/study.md "Statistics").

use crate::SupervisorError;
use rig_study::analysis;
use std::path::{Path, PathBuf};

fn setup(what: impl Into<String>, reason: impl std::fmt::Display) -> SupervisorError {
    SupervisorError::Setup {
        what: what.into(),
        reason: reason.to_string(),
    }
}

/// The metrics file of `input` (a study directory: its `metrics.csv`; else the file itself)
/// and the default output directory (`<study>/analysis`, or `<file stem>-analysis` beside the
/// file).
pub fn locate(input: &Path) -> (PathBuf, PathBuf) {
    if input.is_dir() {
        (input.join("metrics.csv"), input.join("analysis"))
    } else {
        let stem = input
            .file_stem()
            .map_or_else(|| "metrics".into(), |s| s.to_string_lossy().to_string());
        let dir = input.parent().unwrap_or(Path::new("."));
        (input.to_path_buf(), dir.join(format!("{stem}-analysis")))
    }
}

/// Runs the analysis of `input` into `out` (default: [`locate`]); returns the report's path.
pub fn analyze(input: &Path, out: Option<&Path>) -> Result<PathBuf, SupervisorError> {
    let (file, default_out) = locate(input);
    let out = out.map_or(default_out, Path::to_path_buf);
    let name = file.display().to_string();
    let text = std::fs::read_to_string(&file).map_err(|e| setup(&name, e))?;
    let rows = analysis::parse_metrics(&name, &text).map_err(|e| setup("rig study analyze", e))?;
    let a = analysis::analyse(&rows);
    std::fs::create_dir_all(&out).map_err(|e| setup(out.display().to_string(), e))?;
    let report = out.join("report.md");
    for (path, body) in [
        (report.clone(), analysis::report_markdown(&a, &name)),
        (out.join("tables.csv"), analysis::tables_csv(&a)),
        (out.join("tests.csv"), analysis::tests_csv(&a)),
    ] {
        std::fs::write(&path, body).map_err(|e| setup(path.display().to_string(), e))?;
    }
    Ok(report)
}
