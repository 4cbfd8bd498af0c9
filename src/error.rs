//! The crate's one error type. Every variant names the file and, where it applies, the place
//! in it (segment, frame, field, line), so that `main` can print a single clear line.

use std::fmt;
use std::path::PathBuf;

/// Where in an input file something is wrong. Each part is optional; the display form lists
/// the parts that are known, e.g. `segment left_forearm, frame 12, field rotation`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Location {
    pub segment: Option<String>,
    pub joint: Option<String>,
    pub frame: Option<usize>,
    pub field: Option<String>,
    pub line: Option<usize>,
}

impl Location {
    pub fn segment(name: &str) -> Self {
        Location { segment: Some(name.to_owned()), ..Default::default() }
    }
    pub fn joint(name: &str) -> Self {
        Location { joint: Some(name.to_owned()), ..Default::default() }
    }
    pub fn field(name: &str) -> Self {
        Location { field: Some(name.to_owned()), ..Default::default() }
    }
    pub fn with_frame(mut self, frame: usize) -> Self {
        self.frame = Some(frame);
        self
    }
    pub fn with_field(mut self, field: &str) -> Self {
        self.field = Some(field.to_owned());
        self
    }
    pub fn with_line(mut self, line: usize) -> Self {
        self.line = Some(line);
        self
    }
    fn is_empty(&self) -> bool {
        self.segment.is_none()
            && self.joint.is_none()
            && self.frame.is_none()
            && self.field.is_none()
            && self.line.is_none()
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts = Vec::new();
        if let Some(l) = self.line {
            parts.push(format!("line {l}"));
        }
        if let Some(j) = &self.joint {
            parts.push(format!("joint {j}"));
        }
        if let Some(s) = &self.segment {
            parts.push(format!("segment {s}"));
        }
        if let Some(fr) = self.frame {
            parts.push(format!("frame {fr}"));
        }
        if let Some(fi) = &self.field {
            parts.push(format!("field {fi}"));
        }
        write!(f, "{}", parts.join(", "))
    }
}

/// Formats `path: place: ` or `path: ` when the place is unknown.
fn prefix(path: &std::path::Path, at: &Location) -> String {
    if at.is_empty() { format!("{}: ", path.display()) } else { format!("{}: {}: ", path.display(), at) }
}

/// Everything that can go wrong in kinsynth.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened or read.
    #[error("{}: cannot read: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },

    /// A file could not be written (the folder is missing or not writable, the disk is full).
    #[error("{}: cannot write: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },

    /// An input file is malformed or holds a value that is not allowed.
    #[error("{}{message}", prefix(path, at))]
    Input { path: PathBuf, at: Box<Location>, message: String },

    /// The input is well-formed, but the skeleton cannot be solved from it.
    #[error("{}cannot solve: {message}", prefix(path, at))]
    Unsolvable { path: PathBuf, at: Box<Location>, message: String },

    /// A command-line value is out of range (exit status 2 like clap's own usage errors).
    #[error("{0}")]
    Usage(String),
}

impl Error {
    /// Shorthand for an [`Error::Input`].
    pub fn input(path: impl Into<PathBuf>, at: Location, message: impl Into<String>) -> Self {
        Error::Input { path: path.into(), at: Box::new(at), message: message.into() }
    }

    /// Shorthand for an [`Error::Unsolvable`].
    pub fn unsolvable(path: impl Into<PathBuf>, at: Location, message: impl Into<String>) -> Self {
        Error::Unsolvable { path: path.into(), at: Box::new(at), message: message.into() }
    }

    /// The process exit status this error maps to: 2 for usage errors, 1 for everything else.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Usage(_) => 2,
            _ => 1,
        }
    }
}

pub type Result<T> = std::result::Result<T, Error>;
