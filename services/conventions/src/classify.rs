//! The higher-level interaction behaviours of seed §4.3.1.
//!
//! For a driver who chose a path (`|w_HR − w_HL| > ε_undecided`) the automation is
//!
//! * **cooperative** when `|w_HR − w_AR| ≤ ε_coop` (or `|w_HL − w_AL| ≤ ε_coop`),
//! * **uncooperative** when `|w_HR − w_AL| ≤ ε_comp` (or `|w_HL − w_AR| ≤ ε_comp`),
//! * **undecided** when `|w_AR − w_AL| ≤ ε_undecided`,
//!
//! checked in that order (with the seed's ε a weight vector can meet two definitions; the
//! first wins). Weights that meet none lie between the behaviours; a driver who did not choose
//! is outside §4.3.1 ("we don't consider such a case").

use crate::agent::Weights;

/// The automation's behaviour relative to the driver's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Interaction {
    /// The automation chose the driver's path.
    Cooperative,
    /// The automation chose the other path.
    Uncooperative,
    /// The automation weighs both paths alike.
    Undecided,
    /// None of the three (between them).
    Between,
    /// The driver weighs both paths alike: outside §4.3.1.
    DriverUndecided,
}

impl Interaction {
    /// Its name in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cooperative => "cooperative",
            Self::Uncooperative => "uncooperative",
            Self::Undecided => "undecided",
            Self::Between => "between",
            Self::DriverUndecided => "driver-undecided",
        }
    }
}

/// §4.3.1's classification with `eps = [ε_undecided, ε_comp, ε_coop]`.
pub fn classify(human: &Weights, automation: &Weights, eps: [f64; 3]) -> Interaction {
    let [undecided, comp, coop] = eps;
    let (hr, hl, ar, al) = (human.right, human.left, automation.right, automation.left);
    if (hr - hl).abs() <= undecided {
        Interaction::DriverUndecided
    } else if (hr - ar).abs() <= coop || (hl - al).abs() <= coop {
        Interaction::Cooperative
    } else if (hr - al).abs() <= comp || (hl - ar).abs() <= comp {
        Interaction::Uncooperative
    } else if (ar - al).abs() <= undecided {
        Interaction::Undecided
    } else {
        Interaction::Between
    }
}
