//! The recurring rules a configuration value meets, each written once with
//! one wording: finite, > 0, ≥ 0, a fraction in [0, 1), a whole number of
//! steps. Every module that refuses a value uses these, so the same mistake
//! reads the same wherever it is caught (docs/scenario.md lists the rule of
//! every scenario key).

use crate::error::ConfigError;

/// `v` if it is a finite number.
pub fn finite(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ConfigError::new(key, format!("must be a finite number, not {v}")))
    }
}

/// `v` if it is a finite number > 0.
pub fn positive(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(ConfigError::new(key, format!("must be a finite number > 0, not {v}")))
    }
}

/// `v` if it is a number > 0, +∞ allowed: a limit, where +∞ is "unlimited"
/// (the law's command limits of (37), [`crate::control::CommandLimits`]).
pub fn positive_limit(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v > 0.0 {
        Ok(v)
    } else {
        Err(ConfigError::new(key, format!("must be a number > 0 (infinity: unlimited), not {v}")))
    }
}

/// `v` if it is a finite number ≥ 0.
pub fn non_negative(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(ConfigError::new(key, format!("must be a finite number >= 0, not {v}")))
    }
}

/// `v` if it is a probability below one, in [0, 1).
pub fn fraction(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && (0.0..1.0).contains(&v) {
        Ok(v)
    } else {
        Err(ConfigError::new(key, format!("must be a number in [0, 1), not {v}")))
    }
}

/// `v` if it is a finite number other than 0.
pub fn non_zero(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v != 0.0 {
        Ok(v)
    } else {
        Err(ConfigError::new(key, format!("must be a finite number other than 0, not {v}")))
    }
}

/// `None`, or `Some(v)` with `v` finite and > 0 (an option that is off when
/// absent).
pub fn positive_or_off(key: &str, v: Option<f64>) -> Result<Option<f64>, ConfigError> {
    v.map(|v| positive(key, v)).transpose()
}

/// Every entry of `values` finite and > 0; the message names the entry
/// (1-based) and, for a list of triples, the triple.
pub fn positive_entries(key: &str, values: &[f64]) -> Result<(), ConfigError> {
    match values.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
        None => Ok(()),
        Some(i) => Err(ConfigError::new(key, format!("entry {} = {} must be a finite number > 0", i + 1, values[i]))),
    }
}

/// Every gain of every triple finite and > 0 (gains of (10)–(12), of (37)
/// and of the baselines): the message names the triple when there are
/// several.
pub fn positive_triples(key: &str, triples: &[[f64; 3]]) -> Result<(), ConfigError> {
    for (j, g) in triples.iter().enumerate() {
        if let Err(e) = positive_entries(key, g) {
            let problem = if triples.len() > 1 { format!("triple {} {}", j + 1, e.problem) } else { e.problem };
            return Err(ConfigError::new(key, problem));
        }
    }
    Ok(())
}

/// Every entry of `values` finite.
pub fn finite_entries(key: &str, values: &[f64]) -> Result<(), ConfigError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(ConfigError::new(key, format!("entry {} = {} is not a finite number", i + 1, values[i]))),
    }
}

/// `Some(k)` when `total ≈ k · step` for a whole `k ≥ 1` (relative 1e-9):
/// how a duration, a delay or a period becomes a count of steps.
pub fn whole_steps(total: f64, step: f64) -> Option<usize> {
    let k = (total / step).round();
    if (1.0..1e12).contains(&k) && (k * step - total).abs() <= 1e-9 * total.abs() {
        Some(k as usize)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_rule_refuses_what_it_names_and_keeps_what_it_accepts() {
        assert_eq!(positive("k", 2.0), Ok(2.0));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(positive("k", bad).unwrap_err().problem, format!("must be a finite number > 0, not {bad}"));
        }
        assert_eq!(positive_limit("k", f64::INFINITY), Ok(f64::INFINITY));
        for bad in [0.0, -1.0, f64::NAN, f64::NEG_INFINITY] {
            assert_eq!(positive_limit("k", bad).unwrap_err().problem, format!("must be a number > 0 (infinity: unlimited), not {bad}"));
        }
        assert_eq!(non_negative("k", 0.0), Ok(0.0));
        assert!(non_negative("k", -1e-300).is_err());
        assert_eq!(fraction("k", 0.0), Ok(0.0));
        assert!(fraction("k", 1.0).is_err());
        assert_eq!(finite("k", -3.0), Ok(-3.0));
        assert!(finite("k", f64::NEG_INFINITY).is_err());
        assert_eq!(positive_or_off("k", None), Ok(None));
        assert_eq!(positive_triples("g", &[[1.0, 2.0, 3.0]]), Ok(()));
        assert_eq!(positive_triples("g", &[[1.0, 0.0, 3.0]]).unwrap_err().problem, "entry 2 = 0 must be a finite number > 0");
        assert_eq!(
            positive_triples("g", &[[1.0; 3], [1.0, 1.0, -2.0]]).unwrap_err().problem,
            "triple 2 entry 3 = -2 must be a finite number > 0"
        );
    }

    #[test]
    fn whole_steps_takes_rounding_noise_and_refuses_fractions() {
        // 0.12 / 0.001 is 119.99999999999999 in doubles: still 120 steps.
        assert_eq!(whole_steps(0.12, 0.001), Some(120));
        assert_eq!(whole_steps(0.12, 0.0007), None);
        assert_eq!(whole_steps(0.0, 0.001), None);
        assert_eq!(whole_steps(1e300, 1e-300), None);
    }
}
