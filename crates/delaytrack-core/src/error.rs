//! Typed errors of the core.
//!
//! Two kinds, as a caller needs them: [`ConfigError`] says the configuration
//! is wrong (and names the scenario key), [`SimError`] says a well-formed run
//! failed (and says when).

use thiserror::Error;

/// A configuration value the core refuses, with the scenario key it came from.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{key}: {problem}")]
pub struct ConfigError {
    /// Dotted scenario key, e.g. `"simulation.step"`.
    pub key: String,
    /// What is wrong with it, in words.
    pub problem: String,
}

impl ConfigError {
    /// Builds an error for `key` with the given explanation (its long
    /// numbers written with an exponent: a refused `1e300` reads `1e300`,
    /// not 301 digits; the key as [`shown_key`] writes it).
    pub fn new(key: impl Into<String>, problem: impl Into<String>) -> Self {
        Self { key: shown_key(&key.into()), problem: compact_numbers(problem.into()) }
    }
}

/// A key's name as an error shows it: control characters (a newline, a
/// NUL, an escape) written as `\n`, `\0`, `\u{1b}`, so that a key a
/// document made up stays on one line and says exactly what the document
/// held; every other character as it is (so a key already shown is shown
/// the same).
pub fn shown_key(name: &str) -> String {
    if !name.chars().any(char::is_control) {
        return name.to_string();
    }
    name.chars().map(|c| if c.is_control() { c.escape_debug().to_string() } else { c.to_string() }).collect()
}

/// `text` with every number written in more than 16 characters rewritten
/// with an exponent: Rust's `{}` writes a double in full positional form
/// (a refused `1e300` as 301 digits, `1e-300` as 302), which would bury the
/// message. Both forms read back to the same double. Shorter numbers, and
/// runs of digits and dots that are not a number, stay as they are.
fn compact_numbers(text: String) -> String {
    let is_part = |c: char| c.is_ascii_digit() || c == '.';
    if !text.split(|c: char| !is_part(c)).any(|run| run.len() > 16) {
        return text;
    }
    let mut out = String::with_capacity(text.len());
    let mut rest = text.as_str();
    while let Some(start) = rest.find(is_part) {
        out.push_str(&rest[..start]);
        let run_len = rest[start..].find(|c: char| !is_part(c)).unwrap_or(rest.len() - start);
        let run = &rest[start..start + run_len];
        match run.parse::<f64>() {
            Ok(v) if run.len() > 16 => out.push_str(&format!("{v:e}")),
            _ => out.push_str(run),
        }
        rest = &rest[start + run_len..];
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_numbers_in_a_message_get_an_exponent() {
        let e = ConfigError::new("delay.input", format!("{} s is {} steps of {} s", 1e300, 1e-300, 0.001));
        assert_eq!(e.problem, "1e300 s is 1e-300 steps of 0.001 s");
        // The same doubles back.
        assert_eq!("1e300".parse::<f64>().unwrap(), format!("{}", 1e300).parse::<f64>().unwrap());
        // Short numbers, version-like runs and text without digits stay.
        for text in ["h = 0.12 s, 3 stages, 1234567890123456 steps", "1.2.3.4.5.6.7.8.9.10", "no numbers", ""] {
            assert_eq!(ConfigError::new("k", text).problem, text);
        }
        // A long run that is not a number stays too.
        let dots = "1.2.3.4.5.6.7.8.9.10.11";
        assert_eq!(ConfigError::new("k", dots).problem, dots);
        assert_eq!(ConfigError::new("k", format!("-{}", 2.5e-20)).problem, "-2.5e-20");
    }
}

/// A run that could not be completed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// The configuration was refused before the run started.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The closed loop left the finite numbers (the loop is unstable for
    /// these gains and this delay).
    #[error("the closed loop diverged at t = {time} s (a state became non-finite)")]
    Diverged {
        /// Simulated time of the first non-finite state, in seconds.
        time: f64,
    },
}
