//! The trainer's errors: one typed [`Error`] for the library, whose variants say what kind of
//! thing failed (a file, a foreign format, a parameter, the runtime), with the runtime's and
//! the host crate's own errors kept as sources. The `plume` binary prints the chain on one line.

use plume_host::fs::WriteError;
use plume_host::policy::{DeciderError, PolicyLoadError};
use plume_runtime::belief::BeliefError;
use plume_runtime::file::FileError;
use plume_runtime::model::ModelError;
use plume_runtime::policy::PolicyError;

/// Why a trainer operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter or an input is out of its range, or two disagree (the message says which).
    #[error("{0}")]
    Invalid(String),
    /// A file made by another tool (SARSOP, Keras, a checkpoint) does not follow its format.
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
    /// A policy file is invalid.
    #[error("policy file")]
    File(#[from] FileError),
    /// A case or its likelihood is invalid.
    #[error("model")]
    Model(#[from] ModelError),
    /// A belief operation was refused.
    #[error("belief")]
    Belief(#[from] BeliefError),
    /// A policy could not decide.
    #[error("policy")]
    Policy(#[from] PolicyError),
    /// A policy could not be set up to decide.
    #[error(transparent)]
    Decider(#[from] DeciderError),
    /// An XML document (SARSOP's policy) is malformed.
    #[error("XML")]
    Xml(#[from] quick_xml::Error),
    /// An XML attribute is malformed.
    #[error("XML attribute")]
    XmlAttribute(#[from] quick_xml::events::attributes::AttrError),
    /// A count or size does not fit its type.
    #[error("a number out of range")]
    Range(#[from] std::num::TryFromIntError),
    /// An HDF5 file (a Keras model) could not be read.
    #[error("HDF5")]
    Hdf5(#[from] hdf5_reader::error::Error),
    /// A JSON document (an evaluation part) could not be encoded or decoded.
    #[error("JSON")]
    Json(#[from] serde_json::Error),
    /// A checkpoint could not be encoded or decoded.
    #[error("postcard")]
    Postcard(#[from] postcard::Error),
    /// A plot could not be drawn.
    #[error("drawing: {0}")]
    Plot(String),
    /// The worker pool could not be built.
    #[error("thread pool")]
    ThreadPool(#[from] rayon::ThreadPoolBuildError),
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

impl<E: std::error::Error + Send + Sync> From<plotters::drawing::DrawingAreaErrorKind<E>>
    for Error
{
    fn from(e: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        Error::Plot(e.to_string())
    }
}

impl Error {
    /// The error and its sources, outermost first, joined by `: ` (as `anyhow` prints `{:#}`).
    pub fn report(&self) -> plume_host::error::ErrorChain<'_> {
        plume_host::error::ErrorChain(self)
    }
}

/// The trainer's result.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Says what was being done when an error happened, as `anyhow`'s `Context` does, keeping the
/// error typed.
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
        self.ok_or_else(|| Error::Invalid(context.into()))
    }

    fn with_context<C: Into<String>>(self, f: impl FnOnce() -> C) -> Result<T> {
        self.ok_or_else(|| Error::Invalid(f().into()))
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

/// Returns an [`Error::Format`] (a foreign file breaks its format) made with `format!`.
macro_rules! bail_format {
    ($($arg:tt)*) => {
        return Err($crate::error::Error::Format(format!($($arg)*)))
    };
}

/// Returns an [`Error::Format`] made with `format!` unless the condition holds.
macro_rules! ensure_format {
    ($cond:expr, $($arg:tt)*) => {
        let holds: bool = $cond;
        if !holds {
            $crate::error::bail_format!($($arg)*);
        }
    };
}

/// An [`Error::Format`] made with `format!`.
macro_rules! format_error {
    ($($arg:tt)*) => {
        $crate::error::Error::Format(format!($($arg)*))
    };
}

pub(crate) use {bail, bail_format, ensure, ensure_format, format_error, invalid};

#[cfg(test)]
mod tests {
    use super::*;

    fn refuse(n: usize) -> Result<usize> {
        ensure!(n < 3, "n is {n}, at most 2");
        Ok(n)
    }

    #[test]
    fn errors_keep_their_kind_and_chain() {
        assert!(matches!(refuse(5), Err(Error::Invalid(m)) if m == "n is 5, at most 2"));
        let e = refuse(5).context("checking n").unwrap_err();
        assert_eq!(e.to_string(), "checking n");
        assert_eq!(e.report().to_string(), "checking n: n is 5, at most 2");
        let source = std::error::Error::source(&e).unwrap();
        assert_eq!(source.to_string(), "n is 5, at most 2");
        let e: Error = Err::<(), _>(FileError::BadMagic)
            .context("loading x.plume")
            .unwrap_err();
        let Error::Context { source, .. } = &e else {
            panic!("{e:?}")
        };
        assert!(matches!(**source, Error::File(FileError::BadMagic)));
    }
}
