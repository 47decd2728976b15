//! The TOML error locator: one line per error, naming the dotted key and the line.

use std::path::Path;

use super::ConfigError;

/// Builds a one-line parse error: the key path from serde_path_to_error (or, for syntax errors,
/// the key found at the error's position), the message without the snippet, and the line.
pub(super) fn toml_error(path: &Path, text: &str, e: &toml::de::Error, key: &str) -> ConfigError {
    let line = e
        .span()
        .map(|span| text[..span.start.min(text.len())].matches('\n').count() + 1);
    let mut key = key.to_string();
    if (key == "." || key.is_empty())
        && let Some(l) = line
    {
        key = key_at_line(text, l).unwrap_or_else(|| ".".to_string());
    }
    let reason = e.message().trim().replace('\n', " ");
    ConfigError::Parse {
        path: path.to_path_buf(),
        key,
        reason,
        line,
    }
}

/// The dotted key defined on a line (the last `[table]` header above it + the key before `=`).
fn key_at_line(text: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let this = lines.get(line.checked_sub(1)?)?.trim();
    let mut table = String::new();
    for l in lines[..line - 1].iter().rev() {
        let l = l.trim();
        if l.starts_with('[') {
            table = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            break;
        }
    }
    if this.starts_with('[') {
        return Some(
            this.trim_matches(|c| c == '[' || c == ']')
                .trim()
                .to_string(),
        );
    }
    let name = this.split('=').next()?.trim();
    if name.is_empty() {
        return None;
    }
    Some(if table.is_empty() {
        name.to_string()
    } else {
        format!("{table}.{name}")
    })
}
