//! The bridge's errors: one typed [`Error`] for the library, whose variants say what kind of
//! thing failed (a parameter, a damaged recording or state, a file, DDS, the runtime), with
//! the runtime's and the host crate's errors kept as sources. `plume-bridge` prints the chain
//! on one line.

use plume_host::fs::WriteError;
use plume_host::policy::{DeciderError, PolicyLoadError};
use plume_runtime::belief::BeliefError;
use plume_runtime::model::ModelError;

/// Why a bridge operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter or an input is out of its range, or two disagree (the message says which).
    #[error("{0}")]
    Invalid(String),
    /// A recording, a saved state or a message is damaged or not of a known format.
    #[error("{0}")]
    Format(String),
    /// A file could not be read (or is larger than plume reads).
    #[error(transparent)]
    Read(#[from] plume_host::fs::ReadError),
    /// An output could not be written (atomically: the old file is intact).
    #[error(transparent)]
    Write(#[from] WriteError),
    /// Another input or output failure.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A policy name or file could not be resolved.
    #[error(transparent)]
    PolicyLoad(#[from] PolicyLoadError),
    /// A policy could not be set up to decide.
    #[error(transparent)]
    Decider(#[from] DeciderError),
    /// A case or its likelihood is invalid.
    #[error("model")]
    Model(#[from] ModelError),
    /// A belief operation was refused.
    #[error("belief")]
    Belief(#[from] BeliefError),
    /// An MCAP file could not be written or read.
    #[error("MCAP")]
    Mcap(#[from] mcap::McapError),
    /// JSON (session metadata) could not be encoded or decoded.
    #[error("JSON")]
    Json(#[from] serde_json::Error),
    /// A saved state could not be encoded or decoded.
    #[error("postcard")]
    Postcard(#[from] postcard::Error),
    /// A replay's command differs from the recording's.
    #[error(transparent)]
    Divergence(#[from] crate::replay::Divergence),
    /// A recording is damaged part-way (what could be read was replayed).
    #[error(transparent)]
    Damaged(#[from] crate::replay::Damaged),
    /// DDS or ROS 2 refused (its errors carry no more than their debug text).
    #[error("DDS: {0}")]
    Dds(String),
    /// What was being done when `source` failed.
    #[error("{context}")]
    Context {
        /// What was being done.
        context: String,
        /// Why it failed.
        #[source]
        source: Box<Error>,
    },
}

impl Error {
    /// A DDS or ROS 2 error, by its debug text.
    pub fn dds(e: impl std::fmt::Debug) -> Error {
        Error::Dds(format!("{e:?}"))
    }

    /// The error and its sources, outermost first, joined by `: ` (as `anyhow` prints `{:#}`).
    pub fn report(&self) -> plume_host::error::ErrorChain<'_> {
        plume_host::error::ErrorChain(self)
    }
}

/// DDS and ROS 2 errors, kept as their debug text (not every one is a `std::error::Error`).
macro_rules! from_dds {
    ($($t:ty),* $(,)?) => {
        $(impl From<$t> for Error {
            fn from(e: $t) -> Self {
                Error::dds(e)
            }
        })*
    };
}

from_dds!(
    ros2_client::CreateError,
    ros2_client::ReadError,
    ros2_client::NodeCreateError,
    rustdds::dds::CreateError,
);

impl From<std::num::ParseIntError> for Error {
    fn from(e: std::num::ParseIntError) -> Self {
        Error::Invalid(e.to_string())
    }
}

/// The bridge's result.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Says what was being done when an error happened, keeping the error typed.
pub trait Context<T> {
    /// Wraps the error with `context`.
    fn context(self, context: impl Into<String>) -> Result<T>;
    /// Wraps the error with the context `f` makes (only on error).
    fn with_context<C: Into<String>>(self, f: impl FnOnce() -> C) -> Result<T>;
}

impl<T, E: Into<Error>> Context<T> for std::result::Result<T, E> {
    fn context(self, context: impl Into<String>) -> Result<T> {
        self.map_err(|e| Error::Context {
            context: context.into(),
            source: Box::new(e.into()),
        })
    }

    fn with_context<C: Into<String>>(self, f: impl FnOnce() -> C) -> Result<T> {
        self.map_err(|e| Error::Context {
            context: f().into(),
            source: Box::new(e.into()),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, context: impl Into<String>) -> Result<T> {
        self.ok_or_else(|| Error::Format(context.into()))
    }

    fn with_context<C: Into<String>>(self, f: impl FnOnce() -> C) -> Result<T> {
        self.ok_or_else(|| Error::Format(f().into()))
    }
}

/// Returns an [`Error::Invalid`] made with `format!`.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::Error::Invalid(format!($($arg)*)))
    };
}

/// Returns an [`Error::Invalid`] made with `format!` unless the condition holds.
macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        let holds: bool = $cond;
        if !holds {
            $crate::error::bail!($($arg)*);
        }
    };
}

/// An [`Error::Invalid`] made with `format!`.
macro_rules! invalid {
    ($($arg:tt)*) => {
        $crate::error::Error::Invalid(format!($($arg)*))
    };
}

/// Returns an [`Error::Format`] (damaged input) made with `format!` unless the condition
/// holds.
macro_rules! ensure_format {
    ($cond:expr, $($arg:tt)*) => {
        let holds: bool = $cond;
        if !holds {
            return Err($crate::error::Error::Format(format!($($arg)*)));
        }
    };
}

/// An [`Error::Format`] made with `format!`.
macro_rules! format_error {
    ($($arg:tt)*) => {
        $crate::error::Error::Format(format!($($arg)*))
    };
}

pub(crate) use {bail, ensure, ensure_format, format_error, invalid};
