//! What [`crate::load`] reports: one [`Issue`] per problem, each with its key path and where
//! the value came from, all of them in one [`LoadError`].

use std::fmt;

/// Where a value came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// The embedded defaults.
    Default,
    /// A config file, at a 1-based line and column.
    File {
        /// The file as named by the user.
        path: String,
        /// Line, from 1.
        line: usize,
        /// Column (in characters), from 1.
        col: usize,
    },
    /// An environment variable.
    Env(String),
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Origin::Default => f.write_str("default"),
            Origin::File { path, line, col } => write!(f, "{path}:{line}:{col}"),
            Origin::Env(name) => write!(f, "environment {name}"),
        }
    }
}

/// What is wrong with one key.
#[derive(Debug, Clone, PartialEq)]
pub enum Problem {
    /// The file is not TOML (the parser's message).
    Syntax(String),
    /// The key is not in the schema.
    UnknownKey {
        /// The closest known key at that place, if one is close.
        suggestion: Option<String>,
    },
    /// A `TESSERA_<SECTION>__…` variable that names no key, or a `TESSERA_<SECTION>_…` one
    /// written with a single underscore after the section.
    UnknownEnv {
        /// The variable that names a key, if one is close.
        suggestion: Option<String>,
    },
    /// The value has the wrong TOML type.
    WrongType {
        /// The type the key takes.
        expected: &'static str,
        /// The type given.
        found: &'static str,
    },
    /// An environment variable's value is not a TOML value.
    BadEnvValue(String),
    /// A float is NaN or infinite.
    NotFinite(String),
    /// The value does not fit its field, or is outside its range (the reason).
    OutOfRange(String),
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let hint =
            |s: &Option<String>| s.as_ref().map(|s| format!(" (did you mean {s}?)")).unwrap_or_default();
        match self {
            Problem::Syntax(m) => write!(f, "not valid TOML: {m}"),
            Problem::UnknownKey { suggestion } => write!(f, "unknown key{}", hint(suggestion)),
            Problem::UnknownEnv { suggestion } => write!(
                f,
                "names no configuration key{} (a key is TESSERA_<SECTION>__<KEY>, a double underscore between the levels)",
                hint(suggestion)
            ),
            Problem::WrongType { expected, found } => write!(f, "expected {expected}, found {found}"),
            Problem::BadEnvValue(m) => write!(f, "value is not a TOML value: {m}"),
            Problem::NotFinite(v) => write!(f, "{v} is not a finite number"),
            Problem::OutOfRange(m) => f.write_str(m),
        }
    }
}

/// One problem: the key path (`transport.max_slice_len`; empty for a syntax error or an
/// environment variable that names no key), where its value came from, and what is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct Issue {
    /// Dotted key path.
    pub path: String,
    /// Where the value came from.
    pub origin: Origin,
    /// What is wrong.
    pub problem: Problem,
}

impl fmt::Display for Issue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.path.is_empty() {
            write!(f, "{}: {}", self.origin, self.problem)
        } else {
            write!(f, "{}: {}: {}", self.origin, self.path, self.problem)
        }
    }
}

/// Why [`crate::load`] refused a configuration: every problem found, in the order of the
/// layers (file, environment, then the range checks), never empty.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", render(.issues))]
pub struct LoadError {
    /// The problems, at least one.
    pub issues: Vec<Issue>,
}

fn render(issues: &[Issue]) -> String {
    let n = issues.len();
    let mut out = format!("invalid configuration ({n} problem{}):", if n == 1 { "" } else { "s" });
    for i in issues {
        out.push_str("\n  ");
        out.push_str(&i.to_string());
    }
    out
}

impl tessera_core::ErrorDomain for LoadError {
    fn domain(&self) -> tessera_core::Domain {
        tessera_core::Domain::User
    }
}
