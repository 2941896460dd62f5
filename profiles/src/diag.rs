//! Diagnostics: where a problem is, how bad it is, and what it is.
//!
//! Every problem found while loading or checking a profile is a [`Diagnostic`] naming the file,
//! the line and column (1-based; a column counts characters, so a tab is one column) and the
//! element it concerns. Warnings never stop a check; one error makes the check fail, but the
//! loader keeps going so that one run reports every problem it can find.

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// A place in a profile file.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Location {
    /// The file, as it was named (the user's path, or the referring file's directory joined with
    /// the reference).
    pub file: PathBuf,
    /// Line, 1-based; 0 when the problem concerns the file as a whole (for example it cannot be read).
    pub line: u32,
    /// Column, 1-based, in characters; 0 together with `line == 0`.
    pub column: u32,
}

impl Location {
    /// A location at `line:column` of `file`.
    pub fn new(file: impl Into<PathBuf>, line: u32, column: u32) -> Self {
        Location {
            file: file.into(),
            line,
            column,
        }
    }

    /// The file as a whole (no line or column).
    pub fn file(file: impl Into<PathBuf>) -> Self {
        Location::new(file, 0, 0)
    }

    /// The file's name without its directory, for compact messages.
    pub fn file_name(&self) -> &str {
        self.file
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.file.display())
        } else {
            write!(f, "{}:{}:{}", self.file.display(), self.line, self.column)
        }
    }
}

/// How bad a diagnostic is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Severity {
    /// The profile is accepted; something in it is suspicious or ignored.
    Warning,
    /// The profile cannot be deployed.
    Error,
}

impl fmt::Display for Severity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Severity::Warning => "warning",
            Severity::Error => "error",
        })
    }
}

/// One problem found in a profile.
///
/// Displayed as `file:line:column: severity: <element> message`, for example
/// `HelloMaker.xml:31:2: warning: <data_port> 'UserDataOut' is named like an output but declared as input`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Diagnostic {
    /// Warning or error.
    pub severity: Severity,
    /// Where.
    pub location: Location,
    /// The element the problem concerns (without angle brackets), e.g. `data_port`.
    pub element: String,
    /// What is wrong, in one sentence.
    pub message: String,
}

impl Diagnostic {
    /// Whether this is an error.
    pub fn is_error(&self) -> bool {
        self.severity == Severity::Error
    }
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}: ", self.location, self.severity)?;
        if !self.element.is_empty() {
            write!(f, "<{}> ", self.element)?;
        }
        f.write_str(&self.message)
    }
}

/// Loading or checking failed: at least one diagnostic is an error.
///
/// `diagnostics` holds every diagnostic found (errors and warnings, in the order they were
/// found); its `Display` prints one per line followed by a count.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct LoadError {
    /// Every diagnostic of the run, errors and warnings.
    pub diagnostics: Vec<Diagnostic>,
}

impl LoadError {
    /// The errors only.
    pub fn errors(&self) -> impl Iterator<Item = &Diagnostic> {
        self.diagnostics.iter().filter(|d| d.is_error())
    }

    /// The warnings only.
    pub fn warnings(&self) -> impl Iterator<Item = &Diagnostic> {
        self.diagnostics.iter().filter(|d| !d.is_error())
    }
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for d in &self.diagnostics {
            writeln!(f, "{d}")?;
        }
        let errors = self.errors().count();
        let warnings = self.diagnostics.len() - errors;
        write!(
            f,
            "check failed: {errors} error{}, {warnings} warning{}",
            plural(errors),
            plural(warnings)
        )
    }
}

pub(crate) fn plural(n: usize) -> &'static str {
    if n == 1 { "" } else { "s" }
}

/// Collects diagnostics during one load/check run.
#[derive(Debug, Default)]
pub(crate) struct Diags {
    list: Vec<Diagnostic>,
    seen: HashSet<Diagnostic>,
    /// Diagnostics beyond [`MAX_DIAGNOSTICS`]: counted, not kept.
    dropped: usize,
    dropped_error: bool,
    last_file: Option<PathBuf>,
}

/// At most this many diagnostics are kept per run; the rest are counted and summarised.
pub const MAX_DIAGNOSTICS: usize = 1000;

impl Diags {
    pub(crate) fn push(
        &mut self,
        severity: Severity,
        location: &Location,
        element: &str,
        message: impl Into<String>,
    ) {
        let d = Diagnostic {
            severity,
            location: location.clone(),
            element: element.to_string(),
            message: message.into(),
        };
        // The same problem reached twice (e.g. a file referenced from two places) is reported once.
        if self.seen.contains(&d) {
            return;
        }
        if self.list.len() >= MAX_DIAGNOSTICS {
            self.dropped += 1;
            self.dropped_error |= severity == Severity::Error;
            self.last_file = Some(location.file.clone());
            return;
        }
        self.seen.insert(d.clone());
        self.list.push(d);
    }

    pub(crate) fn warn(&mut self, location: &Location, element: &str, message: impl Into<String>) {
        self.push(Severity::Warning, location, element, message);
    }

    pub(crate) fn error(&mut self, location: &Location, element: &str, message: impl Into<String>) {
        self.push(Severity::Error, location, element, message);
    }

    pub(crate) fn has_errors(&self) -> bool {
        self.dropped_error || self.list.iter().any(Diagnostic::is_error)
    }

    /// The diagnostics, grouped by file (in order of each file's first diagnostic) and sorted by
    /// position within a file.
    pub(crate) fn into_vec(self) -> Vec<Diagnostic> {
        let mut files: Vec<&Path> = Vec::new();
        for d in &self.list {
            if !files.contains(&d.location.file.as_path()) {
                files.push(&d.location.file);
            }
        }
        let mut keyed: Vec<(usize, u32, u32, usize)> = self
            .list
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let f = files
                    .iter()
                    .position(|p| *p == d.location.file.as_path())
                    .unwrap_or(0);
                (f, d.location.line, d.location.column, i)
            })
            .collect();
        keyed.sort_unstable();
        let mut slots: Vec<Option<Diagnostic>> = self.list.into_iter().map(Some).collect();
        let mut out: Vec<Diagnostic> = keyed
            .into_iter()
            .filter_map(|(_, _, _, i)| slots[i].take())
            .collect();
        if self.dropped > 0 {
            out.push(Diagnostic {
                severity: if self.dropped_error {
                    Severity::Error
                } else {
                    Severity::Warning
                },
                location: Location::file(self.last_file.unwrap_or_default()),
                element: String::new(),
                message: format!(
                    "{} more diagnostic{} not shown (at most {MAX_DIAGNOSTICS} are listed)",
                    self.dropped,
                    plural(self.dropped)
                ),
            });
        }
        out
    }
}

/// Maps byte offsets of a source text to 1-based line and column numbers.
#[derive(Debug, Clone)]
pub(crate) struct LineIndex {
    /// Byte offset of the first byte of every line.
    starts: Vec<usize>,
}

impl LineIndex {
    pub(crate) fn new(text: &str) -> Self {
        let mut starts = vec![0];
        starts.extend(
            text.bytes()
                .enumerate()
                .filter(|&(_, b)| b == b'\n')
                .map(|(i, _)| i + 1),
        );
        LineIndex { starts }
    }

    /// Line and column (1-based, column in characters) of byte `offset` in `text`.
    pub(crate) fn line_col(&self, text: &str, offset: usize) -> (u32, u32) {
        let offset = offset.min(text.len());
        let line = match self.starts.binary_search(&offset) {
            Ok(i) => i,
            Err(i) => i - 1,
        };
        let start = self.starts[line];
        // Count characters; `offset` may fall inside a multi-byte character on bad input.
        let column = text
            .get(start..offset)
            .map(|s| s.chars().count())
            .unwrap_or_else(|| text.as_bytes()[start..offset].len());
        (
            u32::try_from(line + 1).unwrap_or(u32::MAX),
            u32::try_from(column + 1).unwrap_or(u32::MAX),
        )
    }

    pub(crate) fn location(&self, file: &Path, text: &str, offset: usize) -> Location {
        let (line, column) = self.line_col(text, offset);
        Location::new(file, line, column)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_lines_and_characters() {
        let text = "ab\r\n\tcd\né<x>";
        let idx = LineIndex::new(text);
        assert_eq!(idx.line_col(text, 0), (1, 1));
        assert_eq!(idx.line_col(text, 1), (1, 2));
        assert_eq!(idx.line_col(text, 4), (2, 1));
        assert_eq!(idx.line_col(text, 5), (2, 2));
        // 'é' is two bytes but one column.
        let lt = text.find('<').unwrap();
        assert_eq!(idx.line_col(text, lt), (3, 2));
        assert_eq!(idx.line_col(text, 10_000), (3, 5));
    }

    #[test]
    fn diagnostic_display_shape() {
        let d = Diagnostic {
            severity: Severity::Warning,
            location: Location::new("path/to/file.xml", 12, 5),
            element: "data_port".into(),
            message: "'UserDataOut' is named like an output but declared as input".into(),
        };
        assert_eq!(
            d.to_string(),
            "path/to/file.xml:12:5: warning: <data_port> 'UserDataOut' is named like an output but declared as input"
        );
        let e = Diagnostic {
            severity: Severity::Error,
            location: Location::file("gone.xml"),
            element: String::new(),
            message: "cannot read".into(),
        };
        assert_eq!(e.to_string(), "gone.xml: error: cannot read");
    }

    #[test]
    fn diags_deduplicate_and_count() {
        let mut d = Diags::default();
        let l = Location::new("a.xml", 1, 1);
        d.warn(&l, "x", "same");
        d.warn(&l, "x", "same");
        d.error(&l, "x", "bad");
        assert!(d.has_errors());
        assert_eq!(d.into_vec().len(), 2);
    }

    #[test]
    fn diagnostics_beyond_the_limit_are_counted() {
        let mut d = Diags::default();
        for i in 0..MAX_DIAGNOSTICS + 5 {
            d.warn(&Location::new("a.xml", 1, 1), "x", format!("w{i}"));
        }
        d.error(&Location::new("b.xml", 2, 2), "y", "late error");
        assert!(d.has_errors());
        let v = d.into_vec();
        assert_eq!(v.len(), MAX_DIAGNOSTICS + 1);
        let last = v.last().unwrap();
        assert!(last.is_error());
        assert_eq!(
            last.to_string(),
            "b.xml: error: 6 more diagnostics not shown (at most 1000 are listed)"
        );
    }

    #[test]
    fn diagnostics_are_sorted_by_file_then_position() {
        let mut d = Diags::default();
        d.warn(&Location::new("a.xml", 9, 1), "x", "late in a");
        d.warn(&Location::new("b.xml", 1, 1), "x", "b");
        d.warn(&Location::new("a.xml", 2, 7), "x", "early in a");
        let order: Vec<String> = d.into_vec().into_iter().map(|x| x.message).collect();
        assert_eq!(order, ["early in a", "late in a", "b"]);
    }

    #[test]
    fn load_error_lists_everything() {
        let e = LoadError {
            diagnostics: vec![
                Diagnostic {
                    severity: Severity::Error,
                    location: Location::new("a.xml", 2, 3),
                    element: "period".into(),
                    message: "period must be greater than 0".into(),
                },
                Diagnostic {
                    severity: Severity::Warning,
                    location: Location::new("a.xml", 4, 1),
                    element: "exports".into(),
                    message: "ignored".into(),
                },
            ],
        };
        assert_eq!(
            e.to_string(),
            "a.xml:2:3: error: <period> period must be greater than 0\n\
             a.xml:4:1: warning: <exports> ignored\n\
             check failed: 1 error, 1 warning"
        );
        assert_eq!(e.errors().count(), 1);
        assert_eq!(e.warnings().count(), 1);
    }
}
