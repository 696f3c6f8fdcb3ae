use crate::{ConfigError, Issue};

/// A section that can check its own values.
pub trait Validate {
    /// Reports every out-of-range value to `c`; never stops at the first.
    fn validate(&self, c: &mut Checker);
}

/// One key a section checks, with what it allows and why: the rows of the configuration
/// reference (`rig config reference`, docs/parameters.md).
#[derive(Debug, Clone, PartialEq)]
pub struct Checked {
    /// Dotted path of the key (`mechanics.wheel_inertia_kg_m2`, `grip.levels[0].upper`).
    pub key: String,
    /// Its value in the checked configuration.
    pub value: String,
    /// What is allowed (`in [0.0001, 1]`).
    pub allowed: String,
    /// Where the bound comes from: the seed's table, a data sheet, physics.
    pub source: String,
}

/// Collects range violations with the dotted path of each key. Every numeric key is checked
/// against a closed, finite range that a real rig could have, and each check names where its
/// bound comes from, so that a value like `1e308` is refused at load, naming the key.
#[derive(Debug, Default)]
pub struct Checker {
    path: Vec<String>,
    issues: Vec<Issue>,
    checked: Option<Vec<Checked>>,
}

impl Checker {
    pub fn new() -> Self {
        Self::default()
    }

    /// A checker that also keeps every key it checked ([`Self::checked`]), passed or not.
    pub fn recording() -> Self {
        Self {
            checked: Some(Vec::new()),
            ..Self::default()
        }
    }

    /// Runs `f` with `name` pushed onto the key path.
    pub fn section(&mut self, name: &str, f: impl FnOnce(&mut Checker)) {
        self.path.push(name.to_string());
        f(self);
        self.path.pop();
    }

    fn key(&self, key: &str) -> String {
        let mut k = self.path.join(".");
        if !k.is_empty() {
            k.push('.');
        }
        k.push_str(key);
        k
    }

    fn note(&mut self, key: &str, value: &dyn ToString, allowed: &str, source: &str) {
        if self.checked.is_some() {
            let key = self.key(key);
            if let Some(list) = self.checked.as_mut() {
                list.push(Checked {
                    key,
                    value: value.to_string(),
                    allowed: allowed.to_string(),
                    source: source.to_string(),
                });
            }
        }
    }

    /// Records a violation for `key`.
    pub fn fail(&mut self, key: &str, value: impl ToString, allowed: impl Into<String>) {
        self.issues.push(Issue {
            key: self.key(key),
            value: value.to_string(),
            allowed: allowed.into(),
        });
    }

    /// `value` must be finite and in `[lo, hi]`; `source` says where the bound comes from.
    pub fn range(&mut self, key: &str, value: f64, lo: f64, hi: f64, source: &str) {
        let allowed = format!("in [{}, {}]", fmt_num(lo), fmt_num(hi));
        self.note(key, &fmt_num(value), &allowed, source);
        if !(value.is_finite() && value >= lo && value <= hi) {
            self.fail(key, fmt_num(value), format!("{allowed} ({source})"));
        }
    }

    /// Integer `value` must be in `[lo, hi]`; `source` says where the bound comes from.
    pub fn int_range(&mut self, key: &str, value: u64, lo: u64, hi: u64, source: &str) {
        let allowed = format!("an integer in [{lo}, {hi}]");
        self.note(key, &value, &allowed, source);
        if value < lo || value > hi {
            self.fail(key, value, format!("{allowed} ({source})"));
        }
    }

    /// A rule over one key that is not a plain range (`allowed` states it); `source` says
    /// why.
    pub fn rule(&mut self, ok: bool, key: &str, value: impl ToString, allowed: &str, source: &str) {
        self.note(key, &value.to_string(), allowed, source);
        if !ok {
            self.fail(key, value, format!("{allowed} ({source})"));
        }
    }

    /// A condition over one key, without an entry in the reference (cross-key rules, which
    /// the key's own range already lists).
    pub fn require(&mut self, ok: bool, key: &str, value: impl ToString, allowed: &str) {
        if !ok {
            self.fail(key, value, allowed);
        }
    }

    /// `value` (s) must be a whole multiple (≥ 1) of `period` (s): periods of the rig run
    /// on its cycle. `what` names `period` in the message.
    pub fn multiple_of(&mut self, key: &str, value: f64, period: f64, what: &str) {
        let n = value / period;
        let ok = n.is_finite() && n.round() >= 1.0 && (n - n.round()).abs() <= 1e-6 * n.max(1.0);
        if !ok {
            self.fail(
                key,
                fmt_num(value),
                format!(
                    "a whole multiple of {what} = {} s (the rig's services run on its cycle)",
                    fmt_num(period)
                ),
            );
        }
    }

    /// The issues found so far.
    pub fn issues(&self) -> &[Issue] {
        &self.issues
    }

    /// Every key checked so far (only for a [`Self::recording`] checker; else empty).
    pub fn checked(&self) -> &[Checked] {
        self.checked.as_deref().unwrap_or(&[])
    }

    /// `Ok` if nothing was reported, else an error naming `origin` and every issue.
    pub fn finish(self, origin: &str) -> Result<(), ConfigError> {
        if self.issues.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Invalid {
                file: origin.to_string(),
                issues: self.issues,
            })
        }
    }
}

/// A number as a person writes it: rounded to 9 significant digits (so a computed
/// `0.010070019000000001` prints as `0.010070019`), then the shortest text that reads back
/// as that value, in exponent form outside [1e-4, 1e9) so that `1e308` does not print as 309
/// digits. Integers and values written with up to 9 digits print as written.
pub fn fmt_num(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let x = format!("{x:.8e}").parse::<f64>().unwrap_or(x);
    if (1e-4..1e9).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_print_as_written() {
        assert_eq!(fmt_num(0.01), "0.01");
        assert_eq!(fmt_num(1e308), "1e308");
        assert_eq!(fmt_num(-1e308), "-1e308");
        assert_eq!(fmt_num(1e-9), "1e-9");
        assert_eq!(fmt_num(1000.0), "1000");
        assert_eq!(fmt_num(f64::NAN), "NaN");
        assert_eq!(fmt_num(0.010070019000000001), "0.010070019");
        assert_eq!(fmt_num(0.1 + 0.2), "0.3");
        assert_eq!(fmt_num(-1.0), "-1");
    }

    #[test]
    fn multiple_of_accepts_whole_multiples_only() {
        let mut c = Checker::new();
        c.multiple_of("a", 0.01, 0.001, "p");
        c.multiple_of("b", 0.002, 0.002, "p");
        assert!(c.issues().is_empty(), "{:?}", c.issues());
        c.multiple_of("c", 0.0015, 0.001, "p");
        c.multiple_of("d", 0.0005, 0.001, "p");
        let keys: Vec<_> = c.issues().iter().map(|i| i.key.as_str()).collect();
        assert_eq!(keys, ["c", "d"]);
    }

    #[test]
    fn a_recording_checker_lists_passed_and_failed_keys() {
        let mut c = Checker::recording();
        c.section("s", |c| {
            c.range("x", 1.0, 0.0, 2.0, "why x");
            c.int_range("n", 9, 0, 5, "why n");
        });
        let keys: Vec<_> = c.checked().iter().map(|k| k.key.as_str()).collect();
        assert_eq!(keys, ["s.x", "s.n"]);
        assert_eq!(c.issues().len(), 1);
        assert!(c.issues()[0].allowed.contains("why n"));
    }
}
