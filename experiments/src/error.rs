//! The experiments crate's error type.

use std::path::PathBuf;

use thiserror::Error;

use crate::config::ConfigError;

/// Exit code of a failure of the environment: a file that cannot be written, a full disk,
/// worker threads that cannot start.
pub const EXIT_FAILURE: u8 = 1;
/// Exit code of bad input (experiment file, arguments, shards) or a refused request
/// (results of another configuration, a locked output directory).
pub const EXIT_INPUT: u8 = 2;
/// Exit code of an internal error (a bug).
pub const EXIT_INTERNAL: u8 = 3;
/// Exit code after SIGINT (128 + 2).
pub const EXIT_SIGINT: u8 = 130;
/// Exit code after SIGTERM (128 + 15).
pub const EXIT_SIGTERM: u8 = 143;

/// Everything that can stop an experiment.
#[derive(Debug, Error)]
pub enum ExperimentError {
    /// The experiment file is invalid.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// An estimator could not be built.
    #[error("case `{case}`: {source}")]
    Estimator {
        /// The case.
        case: String,
        /// Why.
        source: vsloss_estimators::EstimatorError,
    },
    /// The core rejected a run.
    #[error("case `{case}`: {source}")]
    Core {
        /// The case.
        case: String,
        /// Why.
        source: vsloss_core::CoreError,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A shard file is unusable or the set of shards is inconsistent.
    #[error("{}: {reason}", path.display())]
    Shard {
        /// The shard file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A figure could not be drawn.
    #[error("figure `{file}`: {reason}")]
    Figure {
        /// The figure file.
        file: String,
        /// Why.
        reason: String,
    },
    /// The output directory holds results of a different configuration.
    #[error("{}: holds results of experiment `{name}` from a different configuration (hash {found:016x}, now {expected:016x}); use --force to overwrite, or another --out", path.display())]
    ResultsMixed {
        /// The manifest file.
        path: PathBuf,
        /// Experiment name.
        name: String,
        /// Hash found.
        found: u64,
        /// Hash of the current configuration.
        expected: u64,
    },
    /// Another `vsloss` process is writing into the same output directory.
    #[error("{}: another vsloss process is writing into this directory; wait for it or use another --out", path.display())]
    Locked {
        /// The lock file.
        path: PathBuf,
    },
    /// An output file would replace one that another experiment's manifest vouches for.
    #[error("{}: belongs to experiment `{owner}` (listed in its manifest); give the file another name or use another --out", path.display())]
    FileOwned {
        /// The file.
        path: PathBuf,
        /// The experiment whose manifest lists it.
        owner: String,
    },
    /// A bad command-line value.
    #[error("{0}")]
    Usage(String),
    /// A broken invariant of the program itself (a bug, not the input's fault).
    #[error("internal error: {0}")]
    Internal(String),
    /// Worker threads could not be started.
    #[error("cannot start {threads} worker thread(s): {reason}")]
    Threads {
        /// Requested threads (0: one per core).
        threads: usize,
        /// Why.
        reason: String,
    },
}

impl ExperimentError {
    /// Wraps an I/O error with its path.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ExperimentError::Io { path: path.into(), source }
    }

    /// Whether the error is the user's input or a refused request (exit code 2).
    pub fn is_input_error(&self) -> bool {
        matches!(
            self,
            ExperimentError::Config(_)
                | ExperimentError::ResultsMixed { .. }
                | ExperimentError::Usage(_)
                | ExperimentError::Shard { .. }
                | ExperimentError::Locked { .. }
                | ExperimentError::FileOwned { .. }
        )
    }

    /// The process exit code: 2 for bad input or a refused request, 3 for an internal
    /// error, 1 for a failure of the environment (I/O, threads) or of a run.
    pub fn exit_code(&self) -> u8 {
        if self.is_input_error() {
            EXIT_INPUT
        } else if matches!(self, ExperimentError::Internal(_)) {
            EXIT_INTERNAL
        } else {
            EXIT_FAILURE
        }
    }
}
