//! Typed errors of the replay library, and how each maps to a gRPC status.

use tonic::{Code, Status};

/// Why an episode was refused; every message names the field at fault.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EpisodeError {
    #[error("env_id: unknown env {env_id:?}; this server knows {known}")]
    UnknownEnv { env_id: String, known: String },
    #[error("actions: the episode has no steps")]
    Empty,
    #[error(
        "actions: {steps} steps is more than the server's limit of {max} (--max-episode-steps)"
    )]
    TooLong { steps: usize, max: usize },
    #[error("{field}: {actual} values, expected {expected} ({shape})")]
    Shape {
        field: &'static str,
        actual: usize,
        expected: usize,
        shape: &'static str,
    },
    #[error(transparent)]
    Floats(#[from] ker_proto::floats::FloatsError),
    #[error("{field}: value {value} at index {index} is not finite")]
    NonFinite {
        field: &'static str,
        index: usize,
        value: f32,
    },
    #[error(
        "{field}: value {value} at index {index} is beyond ±{max} (no goal task's quantity is)"
    )]
    TooLarge {
        field: &'static str,
        index: usize,
        value: f32,
        max: f32,
    },
    #[error("actor_id: {bytes} bytes, more than {max}")]
    ActorIdTooLong { bytes: usize, max: usize },
}

impl From<&EpisodeError> for Status {
    fn from(e: &EpisodeError) -> Self {
        Status::invalid_argument(e.to_string())
    }
}

/// Why a sample or read request failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RequestError {
    #[error("env_id: unknown env {env_id:?}; this server knows {known}")]
    UnknownEnv { env_id: String, known: String },
    #[error("env_id: required, since the server holds {tables} tables ({ids})")]
    AmbiguousEnv { tables: usize, ids: String },
    #[error("env_id: the server holds no episodes yet, so env_id must name the table")]
    NoTable,
    #[error("batch_size: {requested} is more than the server's limit of {max}")]
    BatchTooLarge { requested: u32, max: u32 },
    #[error(
        "rate limiter: no batch of {batch} transitions became available within {waited_ms} ms ({reason})"
    )]
    Timeout {
        batch: u64,
        waited_ms: u64,
        reason: String,
    },
    #[error("server is shutting down")]
    ShuttingDown,
}

impl From<RequestError> for Status {
    fn from(e: RequestError) -> Self {
        let code = match e {
            RequestError::UnknownEnv { .. }
            | RequestError::AmbiguousEnv { .. }
            | RequestError::NoTable => Code::InvalidArgument,
            RequestError::BatchTooLarge { .. } => Code::ResourceExhausted,
            RequestError::Timeout { .. } => Code::DeadlineExceeded,
            RequestError::ShuttingDown => Code::Unavailable,
        };
        Status::new(code, e.to_string())
    }
}

/// Why the shared-memory transport could not start.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ShmError {
    #[error("shared memory: {0}")]
    Setup(String),
}

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum PersistError {
    #[error("cannot {action} {path}: {source}")]
    Io {
        action: &'static str,
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path}: {problem}; restore a good copy of the data directory, or move the directory \
         away to start empty"
    )]
    Corrupt {
        path: std::path::PathBuf,
        problem: String,
    },
    #[error(
        "{path}: {problem}: the data is whole, but this server's settings refuse what the \
         server that wrote it accepted; start it with that server's --tasks and \
         --max-episode-steps, or move the data directory away to start empty"
    )]
    Settings {
        path: std::path::PathBuf,
        problem: String,
    },
    #[error(
        "no checkpoint in {dir} checks out ({faults}); restore a good copy of one, or move \
         {dir} away to start empty"
    )]
    NoGoodCheckpoint {
        dir: std::path::PathBuf,
        faults: String,
    },
}

impl PersistError {
    pub fn io(action: &'static str, path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            action,
            path: path.to_owned(),
            source,
        }
    }

    pub fn corrupt(path: &std::path::Path, problem: &str) -> Self {
        Self::Corrupt {
            path: path.to_owned(),
            problem: problem.to_owned(),
        }
    }

    pub fn settings(path: &std::path::Path, problem: &str) -> Self {
        Self::Settings {
            path: path.to_owned(),
            problem: problem.to_owned(),
        }
    }

    /// A restore's refusal of one episode: damage, or a setting that differs.
    pub fn restoring(path: &std::path::Path, e: &crate::server::RestoreError) -> Self {
        match e.is_settings() {
            true => Self::settings(path, &e.to_string()),
            false => Self::corrupt(path, &e.to_string()),
        }
    }

    /// Damage in a log segment. In the newest one, a record that fails its checksum may be
    /// one the server was writing when the power went, never acknowledged: the message
    /// says how to drop it.
    pub fn damaged_log(
        path: &std::path::Path,
        damage: &crate::record_file::Damage,
        newest: bool,
    ) -> Self {
        let problem = match damage {
            crate::record_file::Damage::Damaged { at, .. } if newest => format!(
                "{damage} (if the server lost power while writing this, its last record, \
                 it was never acknowledged, and `truncate -s {at} {}` drops it)",
                path.display()
            ),
            _ => damage.to_string(),
        };
        Self::corrupt(path, &problem)
    }
}
