//! The layered check: embedded defaults < file < environment, every problem at once.
//!
//! 1. The file is parsed with error recovery, so every syntax error is reported (with its
//!    line and column). The key spans locate every later problem in the file.
//! 2. Its table is walked against the defaults' table: an unknown key (with a "did you
//!    mean"), a value of the wrong TOML type, a negative integer, NaN or infinity are each an
//!    [`Issue`] with the key path.
//! 3. Then the environment, by the rule of [`env_name`]: `TESSERA_` and the key path in
//!    capitals with `__` (a double underscore) between its levels. A `TESSERA_<SECTION>__…`
//!    variable that names no key is refused, and so is `TESSERA_<SECTION>_<KEY>` with a single
//!    underscore (a likely slip, with the right name suggested); every other `TESSERA_`
//!    variable (`TESSERA_LOG`, `TESSERA_CONFIG`, …) belongs to something else and is left
//!    alone. The value is TOML (a bare string where the key takes a string).
//! 4. Each value set by the file or the environment is deserialized on its own (so an
//!    integer too large for its field names its key), then the whole, then
//!    [`Config::problems`] checks ranges.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use toml::{Table, Value};

use crate::Config;
use crate::issue::{Issue, LoadError, Origin, Problem};

/// The inputs of [`load`] above the defaults.
#[derive(Debug, Clone, Default)]
pub struct Layers {
    /// The config file: its name (as the user gave it, for messages) and its text.
    pub file: Option<(String, String)>,
    /// Environment variables (all of them may be passed; only `TESSERA_` ones count).
    pub env: Vec<(String, String)>,
}

/// A checked configuration and where each key's value came from.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// The configuration.
    pub config: Config,
    /// Every leaf key path with the origin of its value.
    pub origins: BTreeMap<String, Origin>,
}

impl Resolved {
    /// The effective configuration as TOML, in the order of the defaults file, each key
    /// followed by a comment naming its origin.
    pub fn render(&self) -> String {
        let text = toml::to_string(&self.config).expect("the config serializes to TOML");
        let mut out = String::new();
        let mut section = String::new();
        for line in text.lines() {
            out.push_str(line);
            if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                section = header.to_owned();
            } else if let Some((key, _)) = line.split_once(" = ") {
                let path = join(&section, key);
                let origin = self.origins.get(&path).cloned().unwrap_or(Origin::Default);
                out.push_str(&format!("  # {origin}"));
            }
            out.push('\n');
        }
        out
    }
}

/// Why [`read_file`] failed.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read (missing, a directory, not UTF-8, no permission).
    #[error("reading config file {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// The user named a file that cannot be read: their input, like a bad value in it.
impl tessera_core::ErrorDomain for ReadError {
    fn domain(&self) -> tessera_core::Domain {
        tessera_core::Domain::User
    }
}

/// Reads a config file's text (the only I/O of this crate).
pub fn read_file(path: &Path) -> Result<String, ReadError> {
    std::fs::read_to_string(path).map_err(|source| ReadError::Io { path: path.to_owned(), source })
}

/// The environment variable of a key path: `TESSERA_`, then the path in capitals with `__`
/// between its levels. `transport.publish_timeout_ms` → `TESSERA_TRANSPORT__PUBLISH_TIMEOUT_MS`,
/// `cost.class_weights.vehicle` → `TESSERA_COST__CLASS_WEIGHTS__VEHICLE`.
///
/// Keys contain single underscores, never two in a row (a test checks every key), so the
/// name maps back to exactly one path; with one underscore between the levels,
/// `TESSERA_COST_CLASS_WEIGHTS_VEHICLE` could be `cost.class_weights.vehicle` or a key
/// `class_weights_vehicle` of `[cost]`, and a future key could make two names collide.
pub fn env_name(path: &str) -> String {
    format!("TESSERA_{}", path.replace('.', "__").to_ascii_uppercase())
}

/// Tables whose keys are not fixed: any key is accepted, its value a float (`cost.class_weights`,
/// keyed by class name; which names are valid is [`Config::problems`]' check against
/// `classes.names`). Environment variables name their keys in capitals
/// (`TESSERA_COST__CLASS_WEIGHTS__TRUCK` is `cost.class_weights.truck`).
const OPEN_TABLES: &[&str] = &["cost.class_weights"];

/// The value type of an open table's keys.
const OPEN_VALUE: Value = Value::Float(1.0);

/// The config file named by the environment, `TESSERA_CONFIG` (the flag `--config` wins).
pub const CONFIG_ENV: &str = "TESSERA_CONFIG";

/// Every leaf key path of the schema, sorted.
pub fn leaf_paths() -> Vec<String> {
    let mut out = Vec::new();
    collect_leaves(&defaults_table_of(&Config::default()), "", &mut out);
    out
}

fn collect_leaves(t: &Table, prefix: &str, out: &mut Vec<String>) {
    for (k, v) in t {
        match v {
            Value::Table(sub) => collect_leaves(sub, &join(prefix, k), out),
            _ => out.push(join(prefix, k)),
        }
    }
}

fn defaults_table_of(config: &Config) -> Table {
    Table::try_from(config).expect("the config serializes to a TOML table")
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() { key.to_owned() } else { format!("{prefix}.{key}") }
}

/// Layers `layers` over the embedded defaults and checks the result, reporting every
/// problem at once.
pub fn load(layers: &Layers) -> Result<Resolved, LoadError> {
    let defaults = defaults_table_of(&Config::default());
    let mut merged = defaults.clone();
    let mut origins: BTreeMap<String, Origin> =
        leaf_paths().into_iter().map(|p| (p, Origin::Default)).collect();
    let mut issues = Vec::new();

    if let Some((name, text)) = &layers.file {
        let (_, errors) = toml::de::DeTable::parse_recoverable(text);
        if !errors.is_empty() {
            for e in errors {
                let (line, col) = line_col(text, e.span().map_or(0, |s| s.start));
                issues.push(Issue {
                    path: String::new(),
                    origin: Origin::File { path: name.clone(), line, col },
                    problem: Problem::Syntax(e.message().trim().to_owned()),
                });
            }
        } else {
            match toml::from_str::<Table>(text) {
                Ok(user) => {
                    let spans = key_spans(text);
                    let at = |path: &str| {
                        let (line, col) = line_col(text, spans.get(path).copied().unwrap_or(0));
                        Origin::File { path: name.clone(), line, col }
                    };
                    merge(&defaults, &user, &mut merged, "", &at, &mut origins, &mut issues);
                }
                Err(e) => issues.push(Issue {
                    path: String::new(),
                    origin: Origin::File { path: name.clone(), line: 1, col: 1 },
                    problem: Problem::Syntax(e.message().to_owned()),
                }),
            }
        }
    }

    let by_env: BTreeMap<String, String> = leaf_paths().into_iter().map(|p| (env_name(&p), p)).collect();
    let sections: Vec<String> =
        defaults.keys().map(|k| format!("TESSERA_{}_", k.to_ascii_uppercase())).collect();
    let mut env: Vec<_> = layers.env.iter().filter(|(n, _)| n.starts_with("TESSERA_")).collect();
    env.sort();
    for (name, raw) in env {
        if !sections.iter().any(|s| name.starts_with(s.as_str())) {
            continue; // TESSERA_LOG, TESSERA_CONFIG, …: not a configuration key.
        }
        let origin = Origin::Env(name.clone());
        let open = OPEN_TABLES.iter().find_map(|t| {
            let key = name.strip_prefix(&format!("{}__", env_name(t)))?;
            (!key.is_empty()).then(|| join(t, &key.to_ascii_lowercase()))
        });
        let Some(path) = by_env.get(name).or(open.as_ref()) else {
            // A slip: the single-underscore spelling of a key, or a key that does not exist.
            let single = |n: &str| n.replace("__", "_");
            let suggestion = by_env
                .keys()
                .find(|k| single(k) == single(name))
                .cloned()
                .or_else(|| closest(name, by_env.keys().map(String::as_str)));
            issues.push(Issue { path: String::new(), origin, problem: Problem::UnknownEnv { suggestion } });
            continue;
        };
        let default = lookup(&defaults, path).unwrap_or(&OPEN_VALUE);
        let value = if default.is_str() {
            Value::String(raw.clone())
        } else {
            match parse_value(raw) {
                Ok(v) => v,
                Err(m) => {
                    issues.push(Issue { path: path.clone(), origin, problem: Problem::BadEnvValue(m) });
                    continue;
                }
            }
        };
        match coerce(default, value) {
            Ok(v) => {
                set(&mut merged, path, v);
                origins.insert(path.clone(), origin);
            }
            Err(problem) => issues.push(Issue { path: path.clone(), origin, problem }),
        }
    }

    // Each value set above on its own: a value that does not fit its field names its key.
    for (path, origin) in &origins {
        if *origin == Origin::Default {
            continue;
        }
        let mut single = defaults.clone();
        set(&mut single, path, lookup(&merged, path).expect("set above").clone());
        if let Err(e) = single.try_into::<Config>() {
            issues.push(Issue {
                path: path.clone(),
                origin: origin.clone(),
                problem: Problem::OutOfRange(e.message().trim().to_owned()),
            });
        }
    }
    if !issues.is_empty() {
        return Err(LoadError { issues });
    }
    let config: Config = match merged.try_into() {
        Ok(c) => c,
        Err(e) => {
            let problem = Problem::OutOfRange(e.message().trim().to_owned());
            return Err(LoadError {
                issues: vec![Issue { path: String::new(), origin: Origin::Default, problem }],
            });
        }
    };
    let issues: Vec<_> = config
        .problems()
        .into_iter()
        .map(|(path, problem)| Issue {
            origin: origins.get(&path).cloned().unwrap_or(Origin::Default),
            path,
            problem,
        })
        .collect();
    if issues.is_empty() { Ok(Resolved { config, origins }) } else { Err(LoadError { issues }) }
}

/// Walks the user's table `user` against `defaults`, copying accepted values into `target`.
fn merge(
    defaults: &Table,
    user: &Table,
    target: &mut Table,
    prefix: &str,
    at: &dyn Fn(&str) -> Origin,
    origins: &mut BTreeMap<String, Origin>,
    issues: &mut Vec<Issue>,
) {
    for (k, v) in user {
        let path = join(prefix, k);
        let open = OPEN_TABLES.contains(&prefix).then_some(&OPEN_VALUE);
        match defaults.get(k).or(open) {
            None => {
                let suggestion = closest(k, defaults.keys().map(String::as_str)).map(|s| join(prefix, &s));
                issues.push(Issue { origin: at(&path), path, problem: Problem::UnknownKey { suggestion } });
            }
            Some(Value::Table(d)) => match v {
                Value::Table(u) => {
                    let Some(Value::Table(t)) = target.get_mut(k) else {
                        unreachable!("target mirrors defaults")
                    };
                    merge(d, u, t, &path, at, origins, issues);
                }
                other => issues.push(Issue {
                    origin: at(&path),
                    path,
                    problem: Problem::WrongType { expected: "table", found: other.type_str() },
                }),
            },
            Some(d) => match coerce(d, v.clone()) {
                Ok(v) => {
                    target.insert(k.clone(), v);
                    origins.insert(path.clone(), at(&path));
                }
                Err(problem) => issues.push(Issue { origin: at(&path), path, problem }),
            },
        }
    }
}

/// `value` in the type of `default` (an integer where a float is expected is the float), or
/// why not.
fn coerce(default: &Value, value: Value) -> Result<Value, Problem> {
    let value = match (default, value) {
        (Value::Float(_), Value::Integer(i)) => Value::Float(i as f64),
        (_, v) => v,
    };
    if std::mem::discriminant(default) != std::mem::discriminant(&value) {
        return Err(Problem::WrongType { expected: default.type_str(), found: value.type_str() });
    }
    match value {
        Value::Float(f) if !f.is_finite() => Err(Problem::NotFinite(f.to_string())),
        Value::Integer(i) if i < 0 => Err(Problem::OutOfRange(format!("{i} is negative"))),
        v => Ok(v),
    }
}

/// A TOML value written alone (an environment variable's).
fn parse_value(raw: &str) -> Result<Value, String> {
    let mut t: Table = toml::from_str(&format!("v = {raw}")).map_err(|e| e.message().trim().to_owned())?;
    match (t.remove("v"), t.is_empty()) {
        (Some(v), true) => Ok(v),
        _ => Err(format!("{raw:?} is more than one value")),
    }
}

fn lookup<'a>(t: &'a Table, path: &str) -> Option<&'a Value> {
    let (head, rest) = match path.split_once('.') {
        Some((h, r)) => (h, Some(r)),
        None => (path, None),
    };
    match (t.get(head)?, rest) {
        (v, None) => Some(v),
        (Value::Table(sub), Some(r)) => lookup(sub, r),
        _ => None,
    }
}

fn set(t: &mut Table, path: &str, value: Value) {
    match path.split_once('.') {
        None => {
            t.insert(path.to_owned(), value);
        }
        Some((head, rest)) => {
            if let Some(Value::Table(sub)) = t.get_mut(head) {
                set(sub, rest, value);
            }
        }
    }
}

/// The byte offset of every key path's key in `text`.
fn key_spans(text: &str) -> BTreeMap<String, usize> {
    fn walk(t: &toml::de::DeTable<'_>, prefix: &str, out: &mut BTreeMap<String, usize>) {
        for (k, v) in t.iter() {
            let path = join(prefix, k.get_ref());
            out.entry(path.clone()).or_insert(k.span().start);
            if let toml::de::DeValue::Table(sub) = v.get_ref() {
                walk(sub, &path, out);
            }
        }
    }
    let mut out = BTreeMap::new();
    if let Ok(root) = toml::de::DeTable::parse(text) {
        walk(root.get_ref(), "", &mut out);
    }
    out
}

/// 1-based line and column (in characters) of byte `offset`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The candidate within edit distance 3 of `name` (and less than its length), if any.
fn closest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> Option<String> {
    candidates
        .map(|c| (levenshtein(name, c), c))
        .filter(|&(d, _)| d <= 3 && d < name.len())
        .min()
        .map(|(_, c)| c.to_owned())
}

fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}
