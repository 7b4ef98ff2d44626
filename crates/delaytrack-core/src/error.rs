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
    /// numbers written as people write them, to four significant digits:
    /// `h/n = 0.06667 s`, not `0.06666666666666667`; a refused `1e300` reads
    /// `1e300`, not 301 digits; the key as [`shown_key`] writes it).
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
/// to four significant digits ([`readable`]): Rust's `{}` writes a double
/// in full (`1/15` as `0.06666666666666667`, a refused `1e300` as 301
/// digits), which buries the message. Shorter numbers (the values a file
/// gave, as it gave them), and runs of digits and dots that are not a
/// number, stay as they are.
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
            Ok(v) if run.len() > 16 => out.push_str(&readable(v)),
            _ => out.push_str(run),
        }
        rest = &rest[start + run_len..];
    }
    out.push_str(rest);
    out
}

/// `v` to four significant digits as C's `%.4g` writes it, without its
/// trailing zeros: positional from 1e-4 to below 1e4 (`0.06667`, `1235`),
/// else with an exponent (`1.235e5`, `1e300`, `2.5e-20`).
pub fn readable(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let sci = format!("{v:.3e}");
    let (mantissa, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    let trim = |s: &str| if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s.to_string() };
    if (-4..4).contains(&exp) {
        trim(&format!("{v:.*}", (3 - exp) as usize))
    } else {
        format!("{}e{exp}", trim(mantissa))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn readable_writes_four_significant_digits() {
        for (v, want) in [
            (1.0 / 15.0, "0.06667"),
            (0.1 + 0.2, "0.3"),
            (1234.6, "1235"),
            (12346.0, "1.235e4"),
            (9.99996, "10"),
            (-0.000123456, "-0.0001235"),
            (0.0000123456, "1.235e-5"),
            (1e300, "1e300"),
            (0.0, "0"),
        ] {
            assert_eq!(readable(v), want, "{v:e}");
        }
        let e = ConfigError::new("simulation.step", format!("does not divide h/n = {} s", 0.2 / 3.0));
        assert_eq!(e.problem, "does not divide h/n = 0.06667 s");
    }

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
