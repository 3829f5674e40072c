//! One error type for the whole crate: a message a user can act on.
//!
//! Errors name the file, the line and what is wrong where there is one; the CLI prints
//! them on one line and exits non-zero.

use std::fmt;

/// A user-facing error: one line, naming what went wrong and where.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Error(pub String);

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An error from anything printable.
    pub fn new(msg: impl Into<String>) -> Self {
        Error(msg.into())
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Error {}

/// Build an [`Error`] with `format!` syntax.
#[macro_export]
macro_rules! err {
    ($($arg:tt)*) => { $crate::error::Error(format!($($arg)*)) };
}
