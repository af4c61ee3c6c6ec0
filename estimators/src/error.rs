//! The estimators crate's error type.

use thiserror::Error;

/// Errors raised while building an estimator from its configuration.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EstimatorError {
    /// No estimator is registered under this name.
    #[error("unknown estimator `{name}`; registered: {known}")]
    UnknownEstimator {
        /// The name asked for.
        name: String,
        /// The registered names, comma-separated.
        known: String,
    },
    /// A parameter could not be read (unknown key, wrong type).
    #[error("estimator `{estimator}`: {reason}")]
    Config {
        /// The estimator's name.
        estimator: String,
        /// The dotted path of the parameter (`degeneracy.min_depth`, `h[1]`), empty when
        /// the error is about the whole table.
        key: String,
        /// What is wrong, as the deserializer reports it.
        reason: String,
    },
    /// A parameter is out of range.
    #[error("estimator `{estimator}`: invalid value for `{key}`: {reason}")]
    InvalidParameter {
        /// The estimator's name.
        estimator: String,
        /// The parameter.
        key: String,
        /// What is allowed, and what was given.
        reason: String,
    },
}

impl EstimatorError {
    /// Shorthand for [`EstimatorError::InvalidParameter`].
    pub fn invalid(estimator: &str, key: &str, reason: impl Into<String>) -> Self {
        EstimatorError::InvalidParameter {
            estimator: estimator.to_string(),
            key: key.to_string(),
            reason: reason.into(),
        }
    }
}
