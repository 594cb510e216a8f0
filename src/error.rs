//! Errors at the edges of the renderer: files, formats, the window.
//!
//! The frame path itself never fails. Every variant that comes from input names the file and,
//! where the parser knows them, the line and column, and says what was expected. `exit_code`
//! maps bad input to status 2 and everything else to 1 (SPEC §2).

use std::path::{Path, PathBuf};

/// Everything that can go wrong outside the frame path.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A TOML file is malformed, has an unknown key or a wrong type.
    #[error("{}:{line}:{column}: {message}", path.display())]
    Parse { path: PathBuf, line: usize, column: usize, message: String },
    /// A value parsed but is out of its allowed range (a NaN, a non-positive radius, ...).
    #[error("{}{}: {message}", path.display(), location(*line))]
    Invalid {
        path: PathBuf,
        /// 1-based line of the offending key, when known.
        line: Option<usize>,
        message: String,
    },
    /// An error in a file that a scene refers to, with where the scene refers to it.
    #[error("{}{}: {what}: {source}", path.display(), location(*line))]
    Referenced {
        /// The referring file, and the 1-based line of the reference when known.
        path: PathBuf,
        line: Option<usize>,
        /// The table and key that refer (``[panorama] `image` ``).
        what: String,
        source: Box<Error>,
    },
    /// An image is not a decodable PNG, or has the wrong size or layout.
    #[error("{}: {message}", path.display())]
    Image { path: PathBuf, message: String },
    /// A command-line argument is malformed (`--camera`, `--size`, `--light`, ...).
    #[error("{0}")]
    Usage(String),
    /// A failure that is not the input's fault (the window could not open, ...).
    #[error("{0}")]
    Other(String),
}

/// Whether an I/O error of this kind is the fault of the path given (exit status 2).
fn bad_path(kind: std::io::ErrorKind) -> bool {
    use std::io::ErrorKind::*;
    matches!(kind, NotFound | IsADirectory | NotADirectory | PermissionDenied | InvalidInput | InvalidFilename)
}

/// A number as an error message shows it: in full, but in exponent form where that would
/// be long (`1e300`, not three hundred digits).
pub fn show_number(v: f64) -> String {
    if v != 0.0 && !(1e-4..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn location(line: Option<usize>) -> String {
    line.map(|l| format!(":{l}")).unwrap_or_default()
}

impl Error {
    /// Process exit status: 2 for bad input, 1 for other failures.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Other(_) => 1,
            Error::Referenced { source, .. } => source.exit_code(),
            // A path that names nothing, or the wrong kind of thing, is bad input; a failing
            // disk (full, interrupted, ...) is not.
            Error::Io { source, .. } if !bad_path(source.kind()) => 1,
            _ => 2,
        }
    }

    /// An `Io` error for `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), source }
    }

    /// An `Invalid` error for `path` without a line.
    pub fn invalid(path: &Path, message: impl Into<String>) -> Self {
        Error::Invalid { path: path.to_path_buf(), line: None, message: message.into() }
    }

    /// An `Image` error for `path`.
    pub fn image(path: &Path, message: impl Into<String>) -> Self {
        Error::Image { path: path.to_path_buf(), message: message.into() }
    }
}

/// Result with the crate's error.
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::ErrorKind;

    #[test]
    fn a_path_of_the_wrong_kind_is_bad_input() {
        let io = |kind: ErrorKind| Error::io(Path::new("x"), std::io::Error::from(kind)).exit_code();
        for kind in
            [ErrorKind::NotFound, ErrorKind::IsADirectory, ErrorKind::NotADirectory, ErrorKind::PermissionDenied]
        {
            assert_eq!(io(kind), 2, "{kind:?}");
        }
        for kind in [ErrorKind::StorageFull, ErrorKind::Interrupted, ErrorKind::Other] {
            assert_eq!(io(kind), 1, "{kind:?}");
        }
        let referenced = Error::Referenced {
            path: "scene.toml".into(),
            line: Some(3),
            what: "[[sprite]] `asset`".into(),
            source: Box::new(Error::io(Path::new("a"), std::io::Error::from(ErrorKind::NotADirectory))),
        };
        assert_eq!(referenced.exit_code(), 2);
    }
}
