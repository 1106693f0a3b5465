//! Errors for bad estimator input: every check that a caller can fail returns one.

/// What was wrong with the input of an estimator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// Fewer than two categories: there is nothing to choose.
    #[error("need at least 2 categories, got {0}")]
    TooFewCategories(usize),
    /// Logits, rewards or shapes do not line up.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// A NaN or infinite value where a finite number is required.
    #[error("non-finite value in {what} at index {index}: {value}")]
    NonFinite {
        /// Which input held the value.
        what: &'static str,
        /// Position of the value.
        index: usize,
        /// The value itself.
        value: f64,
    },
    /// A parameter outside its valid range (temperature, sample count, ...).
    #[error("invalid parameter: {0}")]
    Invalid(String),
}

/// Checks that every value is finite.
pub fn check_finite(what: &'static str, values: &[f64]) -> Result<(), EstimatorError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(EstimatorError::NonFinite {
            what,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// Checks a `dims × categories` logit matrix: `categories >= 2`, matching length, finite.
pub fn check_logits(logits: &[f64], categories: usize) -> Result<usize, EstimatorError> {
    if categories < 2 {
        return Err(EstimatorError::TooFewCategories(categories));
    }
    if logits.is_empty() || !logits.len().is_multiple_of(categories) {
        return Err(EstimatorError::Shape(format!(
            "{} logits is not a positive multiple of {categories} categories",
            logits.len()
        )));
    }
    check_finite("logits", logits)?;
    Ok(logits.len() / categories)
}
