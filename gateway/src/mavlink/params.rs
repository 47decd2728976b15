//! The parameter table the ground station reads and writes, and its file.
//!
//! The table is fixed at start (names, ranges and rules come from the gateway's configuration);
//! only values change. Rules:
//! - every value is a finite f32 inside `[min, max]`; integer parameters must be whole numbers;
//! - [`ArmedRule::DisarmedOnly`] parameters (gains that reshape the control law, timeouts, rates)
//!   change only while the motors are disabled (any state but Armed); [`ArmedRule::Anytime`]
//!   parameters (limits that only tighten or loosen a bound smoothly) may change while balancing;
//! - an accepted change is written to the parameter file at once (write to a temporary file,
//!   then rename), and the next start loads the file over the configured defaults;
//! - a change the gateway applies only at its next start is *pending*: the file holds the new
//!   value, the table (and so every PARAM_VALUE) the value in force ([`ParamTable::pending`]).
//!
//! The file is MAVProxy's `param save` format: one `NAME VALUE` per line, `#` comments. Names in
//! the file that the table does not know are kept (rewritten unchanged) and warned about, so an
//! older or newer build never loses them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Longest parameter name MAVLink carries.
pub const MAX_NAME_LEN: usize = 16;

/// When a parameter may change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmedRule {
    /// Also while Armed (balancing).
    Anytime,
    /// Only while the motors are disabled (every state but Armed).
    DisarmedOnly,
}

/// Who applies a change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamOwner {
    /// The gateway: the change goes to it as a [`Request::SetParam`](super::Request::SetParam)
    /// and takes effect only when it accepts.
    Gateway,
    /// The MAVLink service itself (its GCS timeout and link-loss action).
    Mavlink,
}

/// One parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSpec {
    /// Name, at most 16 ASCII characters (upper-case by convention).
    pub name: String,
    /// Current value.
    pub value: f32,
    /// Smallest allowed value.
    pub min: f32,
    /// Largest allowed value.
    pub max: f32,
    /// Whole numbers only.
    pub integer: bool,
    /// When it may change.
    pub rule: ArmedRule,
    /// Who applies a change.
    pub owner: ParamOwner,
    /// One line for the docs / the operator.
    pub description: String,
}

impl ParamSpec {
    /// A gateway-owned float parameter.
    pub fn new(name: &str, value: f32, min: f32, max: f32, rule: ArmedRule) -> ParamSpec {
        ParamSpec {
            name: name.to_string(),
            value,
            min,
            max,
            integer: false,
            rule,
            owner: ParamOwner::Gateway,
            description: String::new(),
        }
    }

    /// The same, whole numbers only.
    pub fn integer(mut self) -> ParamSpec {
        self.integer = true;
        self
    }

    /// With a description.
    pub fn describe(mut self, text: &str) -> ParamSpec {
        self.description = text.to_string();
        self
    }

    /// Owned by the MAVLink service.
    pub(crate) fn mavlink_owned(mut self) -> ParamSpec {
        self.owner = ParamOwner::Mavlink;
        self
    }

    /// Why `value` is not acceptable, if it is not.
    pub fn check(&self, value: f32) -> Result<(), String> {
        if !value.is_finite() {
            return Err(format!("{}: {value} is not a finite number", self.name));
        }
        if value < self.min || value > self.max {
            return Err(format!(
                "{}: {value} outside [{}, {}]",
                self.name, self.min, self.max
            ));
        }
        if self.integer && value.fract() != 0.0 {
            return Err(format!("{}: {value} is not a whole number", self.name));
        }
        Ok(())
    }
}

/// A bad table or parameter file.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    /// A table entry is invalid.
    #[error("parameter `{name}`: {reason}")]
    Spec {
        /// The parameter.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A line of the parameter file is invalid.
    #[error("{}:{line}: {reason}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// Reading or writing the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// The fixed table.
#[derive(Debug, Clone, Default)]
pub struct ParamTable {
    entries: Vec<ParamSpec>,
    /// Lines of the file with names the table does not know, kept verbatim.
    foreign: Vec<(String, String)>,
    /// Values saved for the next start, by index, that differ from the value in force.
    pending: Vec<(usize, f32)>,
    path: Option<PathBuf>,
}

impl ParamTable {
    /// A table from its entries. Errors on a name that is empty, longer than 16 characters,
    /// not ASCII graphic, or duplicated, and on a default outside its range.
    pub fn new(entries: Vec<ParamSpec>) -> Result<ParamTable, ParamError> {
        let mut t = ParamTable {
            entries: Vec::with_capacity(entries.len()),
            foreign: Vec::new(),
            pending: Vec::new(),
            path: None,
        };
        for e in entries {
            t.push(e)?;
        }
        Ok(t)
    }

    pub(crate) fn push(&mut self, e: ParamSpec) -> Result<(), ParamError> {
        let bad = |reason: String| ParamError::Spec {
            name: e.name.clone(),
            reason,
        };
        if e.name.is_empty() || e.name.len() > MAX_NAME_LEN {
            return Err(bad(format!("name must be 1..={MAX_NAME_LEN} characters")));
        }
        if !e.name.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(bad("name must be printable ASCII without spaces".into()));
        }
        if self.index_of(&e.name).is_some() {
            return Err(bad("duplicate name".into()));
        }
        if e.min.is_nan() || e.max.is_nan() || e.min > e.max {
            return Err(bad(format!("min {} > max {}", e.min, e.max)));
        }
        e.check(e.value).map_err(bad)?;
        if self.entries.len() >= usize::from(u16::MAX) {
            return Err(bad("too many parameters".into()));
        }
        self.entries.push(e);
        Ok(())
    }

    /// Append an entry; when the loaded file had a value for its name (kept as unknown until
    /// now), that value is taken if it is in range (else the default stays, with a warning).
    pub(crate) fn adopt(&mut self, mut e: ParamSpec) -> Result<(), ParamError> {
        if let Some(pos) = self.foreign.iter().position(|(n, _)| *n == e.name) {
            let (_, text) = self.foreign.remove(pos);
            match text
                .parse::<f32>()
                .map_err(|x| x.to_string())
                .and_then(|v| e.check(v).map(|_| v))
            {
                Ok(v) => e.value = v,
                Err(why) => tracing::warn!(name = %e.name, %why, "stored parameter value ignored"),
            }
        }
        self.push(e)
    }

    /// Number of parameters (`param_count`).
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// No parameters.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// All entries in index order.
    pub fn entries(&self) -> &[ParamSpec] {
        &self.entries
    }

    /// Entry by index.
    pub fn get(&self, index: usize) -> Option<&ParamSpec> {
        self.entries.get(index)
    }

    /// Index of a name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.entries.iter().position(|e| e.name == name)
    }

    /// Value by name.
    pub fn value(&self, name: &str) -> Option<f32> {
        self.index_of(name).map(|i| self.entries[i].value)
    }

    /// Store an already-checked value, in force now (the caller applied the rules); a pending
    /// value of that parameter is dropped.
    pub(crate) fn set_value(&mut self, index: usize, value: f32) {
        if let Some(e) = self.entries.get_mut(index) {
            e.value = value;
            self.pending.retain(|(i, _)| *i != index);
        }
    }

    /// Record an already-checked value for the next start: saved to the file, not in force
    /// ([`ParamTable::value`] is unchanged). The value in force itself clears what was pending.
    pub(crate) fn set_pending(&mut self, index: usize, value: f32) {
        let Some(e) = self.entries.get(index) else {
            return;
        };
        self.pending.retain(|(i, _)| *i != index);
        if value != e.value {
            self.pending.push((index, value));
        }
    }

    /// The value saved for the next start of the parameter at `index`, when it differs from
    /// the one in force.
    pub fn pending(&self, index: usize) -> Option<f32> {
        self.pending
            .iter()
            .find(|(i, _)| *i == index)
            .map(|(_, v)| *v)
    }

    /// The file this table persists to, if any.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Use `path` as the parameter file: load it over the current values if it exists (every
    /// line checked: a malformed line or out-of-range value is an error naming the file and
    /// line; unknown names are kept and warned about), and save to it after each change.
    pub fn load_file(&mut self, path: &Path) -> Result<usize, ParamError> {
        self.path = Some(path.to_path_buf());
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
            Err(source) => {
                return Err(ParamError::Io {
                    path: path.to_path_buf(),
                    source,
                });
            }
        };
        let mut staged = Vec::new();
        let mut foreign = Vec::new();
        for (n, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let bad = |reason: String| ParamError::File {
                path: path.to_path_buf(),
                line: n + 1,
                reason,
            };
            let mut parts = line.split(|c: char| c.is_whitespace() || c == ',');
            let name = parts.next().unwrap_or("");
            let value_text = parts
                .find(|s| !s.is_empty())
                .ok_or_else(|| bad(format!("`{line}`: expected NAME VALUE")))?;
            let value: f32 = value_text
                .parse()
                .map_err(|_| bad(format!("{name}: `{value_text}` is not a number")))?;
            match self.index_of(name) {
                Some(i) => {
                    self.entries[i].check(value).map_err(bad)?;
                    staged.push((i, value));
                }
                None => {
                    tracing::warn!(file = %path.display(), line = n + 1, name, "unknown parameter kept in the file");
                    foreign.push((name.to_string(), value_text.to_string()));
                }
            }
        }
        for (i, v) in &staged {
            self.entries[*i].value = *v;
        }
        self.pending.clear();
        self.foreign = foreign;
        Ok(staged.len())
    }

    /// Write every value to the parameter file (no-op without one).
    pub fn save(&self) -> Result<(), ParamError> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        let mut text =
            String::from("# wipcar-gateway parameters (NAME VALUE), written on every change\n");
        for (i, e) in self.entries.iter().enumerate() {
            let _ = writeln!(
                text,
                "{:<16} {}",
                e.name,
                self.pending(i).unwrap_or(e.value)
            );
        }
        for (name, value) in &self.foreign {
            let _ = writeln!(text, "{name:<16} {value}  # unknown to this build, kept");
        }
        let io = |source| ParamError::Io {
            path: path.clone(),
            source,
        };
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn table() -> ParamTable {
        ParamTable::new(vec![
            ParamSpec::new("CTL_K_TILT", 900.0, 0.0, 10000.0, ArmedRule::DisarmedOnly),
            ParamSpec::new("LIM_SPEED", 3.0, 0.0, 5.0, ArmedRule::Anytime),
            ParamSpec::new("CTL_RATE", 500.0, 50.0, 1000.0, ArmedRule::DisarmedOnly).integer(),
        ])
        .unwrap()
    }

    #[test]
    fn rejects_bad_specs() {
        let long = ParamSpec::new("ABCDEFGHIJKLMNOPQ", 0.0, 0.0, 1.0, ArmedRule::Anytime);
        assert!(
            ParamTable::new(vec![long])
                .unwrap_err()
                .to_string()
                .contains("1..=16")
        );
        let out = ParamSpec::new("A", 2.0, 0.0, 1.0, ArmedRule::Anytime);
        assert!(
            ParamTable::new(vec![out])
                .unwrap_err()
                .to_string()
                .contains("outside")
        );
        let a = ParamSpec::new("A", 0.0, 0.0, 1.0, ArmedRule::Anytime);
        assert!(
            ParamTable::new(vec![a.clone(), a])
                .unwrap_err()
                .to_string()
                .contains("duplicate")
        );
    }

    #[test]
    fn checks_values() {
        let t = table();
        assert!(t.get(1).unwrap().check(5.0).is_ok());
        assert!(t.get(1).unwrap().check(5.1).is_err());
        assert!(t.get(1).unwrap().check(f32::NAN).is_err());
        assert!(t.get(2).unwrap().check(100.5).is_err());
        assert!(t.get(2).unwrap().check(100.0).is_ok());
    }

    #[test]
    fn file_round_trip_keeps_unknown_names() {
        let dir = std::env::temp_dir().join(format!("wipcar-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("params.txt");
        std::fs::write(&path, "# c\nLIM_SPEED 2.5\nOLD_NAME 7 # x\n").unwrap();
        let mut t = table();
        assert_eq!(t.load_file(&path).unwrap(), 1);
        assert_eq!(t.value("LIM_SPEED"), Some(2.5));
        t.set_value(0, 1200.0);
        t.save().unwrap();
        let mut t2 = table();
        t2.load_file(&path).unwrap();
        assert_eq!(t2.value("CTL_K_TILT"), Some(1200.0));
        assert_eq!(t2.value("LIM_SPEED"), Some(2.5));
        assert!(std::fs::read_to_string(&path).unwrap().contains("OLD_NAME"));
        std::fs::write(&path, "LIM_SPEED 9\n").unwrap();
        let e = table().load_file(&path).unwrap_err().to_string();
        assert!(e.contains("params.txt:1") && e.contains("outside"), "{e}");
        std::fs::write(&path, "LIM_SPEED\n").unwrap();
        assert!(
            table()
                .load_file(&path)
                .unwrap_err()
                .to_string()
                .contains("NAME VALUE")
        );
        std::fs::write(&path, "LIM_SPEED x\n").unwrap();
        assert!(
            table()
                .load_file(&path)
                .unwrap_err()
                .to_string()
                .contains("not a number")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_pending_value_is_saved_but_not_in_force() {
        let dir =
            std::env::temp_dir().join(format!("wipcar-params-pending-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("params.txt");
        let mut t = table();
        t.load_file(&path).unwrap();
        t.set_pending(1, 2.5);
        assert_eq!(
            t.value("LIM_SPEED"),
            Some(3.0),
            "the value in force is unchanged"
        );
        assert_eq!(t.pending(1), Some(2.5));
        t.save().unwrap();
        let mut next = table();
        next.load_file(&path).unwrap();
        assert_eq!(
            next.value("LIM_SPEED"),
            Some(2.5),
            "the next start has it in force"
        );
        assert_eq!(next.pending(1), None);
        // Asking for the value in force again drops the pending one, in the file too.
        t.set_pending(1, 3.0);
        assert_eq!(t.pending(1), None);
        t.save().unwrap();
        let mut next = table();
        next.load_file(&path).unwrap();
        assert_eq!(next.value("LIM_SPEED"), Some(3.0));
        // A value applied at once also replaces a pending one.
        t.set_pending(0, 1000.0);
        t.set_value(0, 1100.0);
        assert_eq!((t.value("CTL_K_TILT"), t.pending(0)), (Some(1100.0), None));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
