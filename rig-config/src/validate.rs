use crate::{ConfigError, Issue};

/// A section that can check its own values.
pub trait Validate {
    /// Reports every out-of-range value to `c`; never stops at the first.
    fn validate(&self, c: &mut Checker);
}

/// Collects range violations with the dotted path of each key.
#[derive(Debug, Default)]
pub struct Checker {
    path: Vec<String>,
    issues: Vec<Issue>,
}

impl Checker {
    pub fn new() -> Self {
        Self::default()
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

    /// Records a violation for `key`.
    pub fn fail(&mut self, key: &str, value: impl ToString, allowed: impl Into<String>) {
        self.issues.push(Issue {
            key: self.key(key),
            value: value.to_string(),
            allowed: allowed.into(),
        });
    }

    /// `value` must be finite and strictly positive.
    pub fn positive(&mut self, key: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.fail(key, value, "> 0 and finite");
        }
    }

    /// `value` must be finite and non-negative.
    pub fn non_negative(&mut self, key: &str, value: f64) {
        if !(value.is_finite() && value >= 0.0) {
            self.fail(key, value, ">= 0 and finite");
        }
    }

    /// `value` must be finite (any sign).
    pub fn finite(&mut self, key: &str, value: f64) {
        if !value.is_finite() {
            self.fail(key, value, "a finite number");
        }
    }

    /// `value` must be finite and in `[lo, hi]`.
    pub fn range(&mut self, key: &str, value: f64, lo: f64, hi: f64) {
        if !(value.is_finite() && value >= lo && value <= hi) {
            self.fail(key, value, format!("in [{lo}, {hi}]"));
        }
    }

    /// Integer `value` must be in `[lo, hi]`.
    pub fn int_range(&mut self, key: &str, value: u64, lo: u64, hi: u64) {
        if value < lo || value > hi {
            self.fail(key, value, format!("an integer in [{lo}, {hi}]"));
        }
    }

    /// `value` must be finite and strictly negative (a stable memory coefficient).
    pub fn negative(&mut self, key: &str, value: f64) {
        if !(value.is_finite() && value < 0.0) {
            self.fail(key, value, "< 0 and finite");
        }
    }

    /// A free-form condition over one key.
    pub fn require(&mut self, ok: bool, key: &str, value: impl ToString, allowed: &str) {
        if !ok {
            self.fail(key, value, allowed);
        }
    }

    /// The issues found so far.
    pub fn issues(&self) -> &[Issue] {
        &self.issues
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
