//! The error every parameter check in `common` returns.

use std::fmt;

/// A configuration value outside what a component accepts. The message names the parameter,
/// the value given and the accepted range, so a user can fix the call without reading code.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid {parameter} = {value}: expected {expected}")]
pub struct InvalidParameter {
    pub parameter: &'static str,
    pub value: String,
    pub expected: String,
}

impl InvalidParameter {
    pub fn new(parameter: &'static str, value: impl fmt::Display, expected: impl Into<String>) -> Self {
        Self {
            parameter,
            value: value.to_string(),
            expected: expected.into(),
        }
    }
}

/// Checks that `value` is finite and within `min..=max`.
/// A command-line option's positive number of seconds (`--reader-timeout 2.5`), its error
/// naming the option.
pub fn positive_seconds(option: &str, value: f64) -> Result<std::time::Duration, String> {
    std::time::Duration::try_from_secs_f64(value)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| format!("--{option} {value}: expected a positive number of seconds"))
}

pub fn check_range(parameter: &'static str, value: f64, min: f64, max: f64) -> Result<(), InvalidParameter> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(InvalidParameter::new(
            parameter,
            value,
            format!("a finite number in [{min}, {max}]"),
        ))
    }
}

/// Checks that `value` is finite and strictly positive.
pub fn check_positive(parameter: &'static str, value: f64) -> Result<(), InvalidParameter> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(InvalidParameter::new(parameter, value, "a finite number > 0"))
    }
}

/// Checks that a `(low, high)` interval is finite, ordered and inside `min..=max`.
pub fn check_interval(
    parameter: &'static str,
    (low, high): (f64, f64),
    min: f64,
    max: f64,
) -> Result<(), InvalidParameter> {
    if low.is_finite() && high.is_finite() && min <= low && low <= high && high <= max {
        Ok(())
    } else {
        Err(InvalidParameter::new(
            parameter,
            format!("({low}, {high})"),
            format!("finite (low, high) with {min} <= low <= high <= {max}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_parameter_value_and_range() {
        let err = check_range("slope_std_deg", f64::NAN, 0.0, 10.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid slope_std_deg = NaN: expected a finite number in [0, 10]"
        );
        assert!(
            check_positive("sample_rate_hz", -400.0)
                .unwrap_err()
                .to_string()
                .contains("-400")
        );
        assert!(check_interval("payload_kg", (5.0, 1.0), 0.0, 100.0).is_err());
        assert!(check_interval("payload_kg", (1.0, 5.0), 0.0, 100.0).is_ok());
    }
}
