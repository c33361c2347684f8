//! Typed failures of the numerical core.
//!
//! Every way an adjustment can fail on input a client could send, or on a
//! network that is geometrically or numerically degenerate, is a variant here
//! with a message a surveyor can act on. The core never panics on such input.

use thiserror::Error;

/// Failure of validation or of the adjustment itself.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum AdjustmentError {
    /// A model setting (sigma, drift, period) is zero, negative or not finite.
    #[error("invalid model setting `{field}`: {reason}")]
    InvalidModel {
        /// Dotted path of the setting, as in the wire format.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A traverse body that cannot be used as it stands.
    #[error("traverse `{traverse}`: {reason}")]
    InvalidTraverse {
        /// The traverse id as posted (may be empty when the id itself is wrong).
        traverse: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A control record that cannot be used as it stands.
    #[error("control point `{station}`: {reason}")]
    InvalidControl {
        /// The station id of the control record.
        station: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Two traverses of one data set or network share an id.
    #[error("duplicate traverse id `{0}`")]
    DuplicateTraverse(String),
    /// Two control records of one data set name the same station.
    #[error("duplicate control point `{0}`")]
    DuplicateControl(String),
    /// A traverse that is not part of the network was named.
    #[error("unknown traverse `{0}`")]
    UnknownTraverse(String),
    /// A control point that is not part of the network was named.
    #[error("unknown control point `{0}`")]
    UnknownControl(String),
    /// The new stations of a traverse are not determined by its observations
    /// (the whitened design matrix of the new parameters is rank deficient).
    #[error(
        "traverse `{traverse}`: the new parameter `{parameter}` cannot be determined from its observations"
    )]
    Undetermined {
        /// The traverse being added.
        traverse: String,
        /// The first parameter whose column is (numerically) dependent.
        parameter: String,
    },
    /// A matrix that must be symmetric positive definite is not
    /// (a singular network, or weights that lost all precision).
    #[error("{context}: matrix is not positive definite")]
    NotPositiveDefinite {
        /// Which step of the adjustment failed.
        context: String,
    },
    /// The batch Gauss-Newton iteration did not converge.
    #[error(
        "batch adjustment did not converge after {iterations} iterations (last largest correction {last_step:.3e} in internal units)"
    )]
    NotConverged {
        /// How many iterations were run.
        iterations: usize,
        /// Largest correction of the last iteration (arcseconds or ppm).
        last_step: f64,
    },
    /// No converged adjustment holds a change (a traverse, a constraint):
    /// with it, neither the relinearization nor a batch re-solve reaches a
    /// solution. The network is left as it was.
    #[error(
        "the adjustment does not converge with `{change}` in it ({reason}); the change was not applied: check its coordinates against the network"
    )]
    Diverges {
        /// The traverse id or the control point's station.
        change: String,
        /// Why the batch re-solve failed.
        reason: Box<AdjustmentError>,
    },
    /// A computed quantity came out NaN or infinite.
    #[error("{0}: result is not finite")]
    NotFinite(String),
}

/// Shorthand for results of the numerical core.
pub type Result<T, E = AdjustmentError> = std::result::Result<T, E>;
