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
            parts.push(format!("joint {}", clean(j)));
        }
        if let Some(s) = &self.segment {
            parts.push(format!("segment {}", clean(s)));
        }
        if let Some(fr) = self.frame {
            parts.push(format!("frame {fr}"));
        }
        if let Some(fi) = &self.field {
            parts.push(format!("field {}", clean(fi)));
        }
        write!(f, "{}", parts.join(", "))
    }
}

/// Formats `path: place: ` or `path: ` when the place is unknown.
fn prefix(path: &std::path::Path, at: &Location) -> String {
    let file = escape_controls(&path.display().to_string());
    if at.is_empty() { format!("{file}: ") } else { format!("{file}: {at}: ") }
}

/// `text` with control characters escaped and nothing cut: for paths the user typed.
pub fn escape_controls(text: &str) -> String {
    text.chars()
        .map(|c| if c.is_control() || c == '\u{feff}' { c.escape_default().to_string() } else { c.to_string() })
        .collect()
}

/// Longest run of text quoted from an input (a token, a name) that an error line shows.
pub const QUOTE_MAX_CHARS: usize = 80;

/// Longest error line, in characters, however many names it lists.
pub const LINE_MAX_CHARS: usize = 2000;

/// Text from a file made fit for one error line: control characters escaped (`\\n`, `\\u{1}`)
/// so that the message stays on one line, every quoted run (`"..."`) and every unquoted word
/// longer than [`QUOTE_MAX_CHARS`] characters cut there with `…` (a 10 MB token gives a short
/// line, not a 10 MB one), and the whole at most [`LINE_MAX_CHARS`]. Every error's display
/// goes through here, so no reader has to remember it.
pub fn clean(text: &str) -> String {
    let mut out = String::with_capacity(text.len().min(LINE_MAX_CHARS + 8));
    let (mut run, mut total) = (0usize, 0usize);
    let (mut quoted, mut cut) = (false, false);
    for c in text.chars() {
        if total >= LINE_MAX_CHARS {
            out.push('…');
            break;
        }
        // A quote opens or closes a run; outside quotes a space ends a word.
        if c == '"' || (c == ' ' && !quoted) {
            if c == '"' {
                quoted = !quoted;
            }
            run = 0;
            cut = false;
            out.push(c);
            total += 1;
            continue;
        }
        if cut {
            continue;
        }
        if run == QUOTE_MAX_CHARS {
            out.push('…');
            cut = true;
            continue;
        }
        run += 1;
        total += 1;
        match c {
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c.is_control() || c == '\u{feff}' => out.push_str(&c.escape_unicode().to_string()),
            c => out.push(c),
        }
    }
    out
}

/// Everything that can go wrong in kinsynth.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened or read.
    #[error("{}: cannot read: {source}", escape_controls(&path.display().to_string()))]
    Read { path: PathBuf, source: std::io::Error },

    /// A file could not be written (the folder is missing or not writable, the disk is full).
    #[error("{}: cannot write: {}", escape_controls(&path.display().to_string()), clean(&source.to_string()))]
    Write { path: PathBuf, source: std::io::Error },

    /// An input file is malformed or holds a value that is not allowed.
    #[error("{}{}", prefix(path, at), clean(message))]
    Input { path: PathBuf, at: Box<Location>, message: String },

    /// The input is well-formed, but the skeleton cannot be solved from it.
    #[error("{}cannot solve: {}", prefix(path, at), clean(message))]
    Unsolvable { path: PathBuf, at: Box<Location>, message: String },

    /// Some inputs of a batch failed; the summary names them and says why.
    #[error("{failed} of {total} failed; see {}", summary.display())]
    Batch { failed: usize, total: usize, summary: PathBuf },

    /// A command-line value is out of range (exit status 2 like clap's own usage errors).
    #[error("{}", clean(.0))]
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clean_keeps_one_short_line() {
        assert_eq!(clean("frame 3: \"a\nb\" \u{1}"), "frame 3: \"a\\nb\" \\u{1}");
        let long = format!("value \"{}\" is not a number", "9".repeat(10_000_000));
        let c = clean(&long);
        assert!(c.chars().count() < 130, "{c}");
        assert!(c.starts_with("value \"99") && c.ends_with("…\" is not a number"), "{c}");
        let spaced = format!("found \"{}\"", "ab ".repeat(1000));
        assert!(clean(&spaced).chars().count() < 100);
        let word = "x".repeat(500);
        assert_eq!(clean(&word).chars().count(), QUOTE_MAX_CHARS + 1);
        let many = "name, ".repeat(5000);
        assert!(clean(&many).chars().count() <= LINE_MAX_CHARS + 1);
    }

    #[test]
    fn error_lines_escape_names_and_messages() {
        let e = Error::input("p.json", Location::segment("a\nb").with_frame(2), "bad\rthing");
        let line = e.to_string();
        assert!(!line.contains('\n') && !line.contains('\r'), "{line}");
        assert_eq!(line, "p.json: segment a\\nb, frame 2: bad\\rthing");
    }
}
