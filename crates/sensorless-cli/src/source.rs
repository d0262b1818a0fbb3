//! Where each setting came from: the line of the configuration file that holds a key (from the TOML
//! parser's spans), or the command-line flag that overrode it, so that every error can point at what
//! the user wrote.

use std::collections::BTreeMap;
use std::fmt;
use toml::de::{DeTable, DeValue};

/// A configuration error: the user's key, where it was written, and what is wrong with it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ConfigError {
    /// The key as the file spells it (`motor.ld`, `scenario.speed_profile[2]`), a section, or empty
    /// when the error is not about one key (a syntax error between keys).
    pub(crate) key: String,
    /// `line 12`, `--duration`, `built-in value`; filled in by [`Origins::locate`].
    pub(crate) origin: Option<String>,
    /// The key's value as the configuration holds it, where there is one.
    pub(crate) value: Option<String>,
    /// What is wrong.
    pub(crate) message: String,
    /// Other keys that enter the rejected value.
    pub(crate) also: Vec<String>,
}

impl ConfigError {
    pub(crate) fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self { key: key.into(), origin: None, value: None, message: message.into(), also: Vec::new() }
    }

    /// The same error about `key` = `value`.
    pub(crate) fn of(key: impl Into<String>, value: impl Into<String>, message: impl Into<String>) -> Self {
        Self { value: Some(value.into()), ..Self::new(key, message) }
    }

    #[must_use]
    pub(crate) fn also(mut self, keys: &[&str]) -> Self {
        self.also.extend(keys.iter().map(|k| k.to_string()));
        self
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.key.is_empty(), &self.origin) {
            (false, Some(o)) => write!(f, "`{}` ({o}) ", self.key)?,
            (false, None) => write!(f, "`{}` ", self.key)?,
            (true, Some(o)) => write!(f, "{o}: ")?,
            (true, None) => {}
        }
        match &self.value {
            Some(v) => write!(f, "= {v}: {}", self.message)?,
            None => f.write_str(&self.message)?,
        }
        if !self.also.is_empty() {
            let keys: Vec<String> = self.also.iter().map(|k| format!("`{k}`")).collect();
            write!(f, " (it depends on {} too)", keys.join(", "))?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigError {}

/// Where every key that the user set came from.
#[derive(Debug, Clone, Default)]
pub(crate) struct Origins {
    /// Dotted key → its span in the text (key and value); list entries as `key[i]`.
    spans: Vec<(String, std::ops::Range<usize>)>,
    /// Line starts of the text, to turn a span into a line number.
    line_starts: Vec<usize>,
    /// Keys set on the command line → the flag.
    flags: BTreeMap<String, &'static str>,
}

impl Origins {
    /// The keys of `text`, which must parse.
    pub(crate) fn of(text: &str, table: &DeTable<'_>) -> Self {
        let mut o = Self { line_starts: line_starts(text), ..Self::default() };
        o.index(table, "");
        o
    }

    fn index(&mut self, table: &DeTable<'_>, prefix: &str) {
        for (k, v) in table.iter() {
            let path =
                if prefix.is_empty() { k.get_ref().to_string() } else { format!("{prefix}.{}", k.get_ref()) };
            let (key, value) = (k.span(), v.span());
            self.spans.push((path.clone(), key.start.min(value.start)..key.end.max(value.end)));
            match v.get_ref() {
                DeValue::Table(t) => self.index(t, &path),
                DeValue::Array(a) => {
                    for (i, e) in a.iter().enumerate() {
                        self.spans.push((format!("{path}[{i}]"), e.span()));
                    }
                }
                _ => {}
            }
        }
    }

    /// Records that `key` was set by the command-line `flag`.
    pub(crate) fn set_by_flag(&mut self, key: &str, flag: &'static str) {
        self.flags.insert(key.to_string(), flag);
    }

    /// The keys whose spans hold `offset`, innermost first.
    fn keys_at(&self, offset: usize) -> Vec<&str> {
        let mut around: Vec<_> = self.spans.iter().filter(|(_, s)| s.contains(&offset)).collect();
        around.sort_by_key(|(_, s)| s.len());
        around.into_iter().map(|(k, _)| k.as_str()).collect()
    }

    fn line(&self, offset: usize) -> usize {
        self.line_starts.partition_point(|&s| s <= offset)
    }

    /// Whether the file or a flag sets `key`.
    pub(crate) fn is_set(&self, key: &str) -> bool {
        self.flags.contains_key(key) || self.spans.iter().any(|(k, _)| k == key)
    }

    /// Where `key` was set: its flag, its line, or the built-in value when neither holds it.
    pub(crate) fn origin(&self, key: &str) -> String {
        if let Some(flag) = self.flags.get(key) {
            return format!("from {flag}");
        }
        match self.spans.iter().find(|(k, _)| k == key) {
            Some((_, span)) => format!("line {}", self.line(span.start)),
            None if self.line_starts.is_empty() => "built-in value".into(),
            None => "built-in value: not in the file".into(),
        }
    }

    /// `e` with the origin of its key. An error about a key the user did not write, that depends on
    /// one the user did, is told about the latter (with `value` giving its value), which is what the
    /// user has to look at.
    pub(crate) fn locate(&self, mut e: ConfigError, value: impl Fn(&str) -> String) -> ConfigError {
        if !e.key.is_empty()
            && !self.is_set(&e.key)
            && let Some(i) = e.also.iter().position(|k| self.is_set(k))
        {
            let written = e.also.remove(i);
            e.also.insert(0, std::mem::replace(&mut e.key, written));
            if e.value.is_some() {
                e.value = Some(value(&e.key));
            }
        }
        if e.origin.is_none() && !e.key.is_empty() {
            e.origin = Some(self.origin(&e.key));
        }
        e
    }
}

fn line_starts(text: &str) -> Vec<usize> {
    std::iter::once(0).chain(text.match_indices('\n').map(|(i, _)| i + 1)).collect()
}

/// Parses `text` into `T`, every error naming the key and its line: syntax errors and duplicate keys
/// (which stop the parser, so the key is read from the text around them), then wrong types and unknown
/// keys (located through the parsed document's spans). `is_key` tells the keys a file can hold: a wrong
/// value names the innermost of them around it (`polarity_rule` for `polarity_rule = { a = 1 }`), an
/// unknown key itself.
pub(crate) fn parse<T: serde::de::DeserializeOwned>(
    text: &str,
    is_key: fn(&str) -> bool,
) -> Result<(T, Origins), ConfigError> {
    let table = DeTable::parse(text).map_err(|e| {
        let at = e.span().map_or(0, |s| s.start);
        let (key, line) = key_in_text(text, at);
        ConfigError {
            origin: Some(format!("line {line}")),
            ..ConfigError::new(key, format!("does not parse: {}", e.message()))
        }
    })?;
    let origins = Origins::of(text, table.get_ref());
    let value = toml::from_str::<T>(text).map_err(|e| {
        let at = e.span().map_or(0, |s| s.start);
        let around = origins.keys_at(at);
        let innermost = around.first().copied().unwrap_or_default();
        let key = match around.iter().find(|k| is_key(k)) {
            Some(k) if !e.message().starts_with("unknown field") => k,
            _ => innermost,
        }
        .to_string();
        ConfigError {
            origin: Some(format!("line {}", origins.line(at))),
            ..ConfigError::new(key, plain_types(e.message()))
        }
    })?;
    Ok((value, origins))
}

/// The dotted key around `offset` of a text that does not parse, and its line: the last table header
/// before it joined with the key of its line (or the header itself when the offset is in one).
fn key_in_text(text: &str, offset: usize) -> (String, usize) {
    let starts = line_starts(text);
    let line = starts.partition_point(|&s| s <= offset.min(text.len()));
    let mut table = String::new();
    for l in text.lines().take(line.saturating_sub(1)) {
        if let Some(h) = header(l) {
            table = h;
        }
    }
    let this = text.lines().nth(line.saturating_sub(1)).unwrap_or("");
    let key = if let Some(h) = header(this) {
        h
    } else if let Some((k, _)) = this.split_once('=') {
        let k: String = k.trim().chars().filter(|c| *c != '"' && *c != '\'').collect();
        if table.is_empty() { k } else { format!("{table}.{k}") }
    } else {
        table
    };
    (key, line)
}

/// The name of a `[table]` or `[[array]]` header line.
fn header(line: &str) -> Option<String> {
    let l = line.trim_start();
    let rest = l.strip_prefix('[')?;
    let rest = rest.strip_prefix('[').unwrap_or(rest);
    let name = rest.split(']').next()?;
    Some(name.trim().to_string())
}

/// Serde's messages name Rust types; say what the file must hold instead.
fn plain_types(message: &str) -> String {
    let mut m = message.to_string();
    for (rust, plain) in [
        ("expected f64", "expected a number"),
        ("expected u8", "expected an integer in [0, 255]"),
        ("expected u16", "expected an integer in [0, 65535]"),
        ("expected u32", "expected an integer in [0, 4294967295]"),
        ("expected u64", "expected an integer >= 0"),
        ("expected a boolean", "expected true or false"),
        ("expected a sequence", "expected a list [...]"),
    ] {
        m = m.replace(rust, plain);
    }
    if let Some(rest) = m.strip_prefix("invalid type: ") {
        m = format!("has the wrong type: {rest}");
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_read_around_syntax_errors() {
        let text = "[motor]\nld = 0.01\nld = 0.02\n[scenario.ekf_mismatch]\nrs = 1 2\n";
        assert_eq!(key_in_text(text, text.find("ld = 0.02").unwrap()), ("motor.ld".into(), 3));
        assert_eq!(key_in_text(text, text.find("1 2").unwrap() + 2), ("scenario.ekf_mismatch.rs".into(), 5));
        assert_eq!(
            key_in_text(text, text.find("[scenario").unwrap() + 1),
            ("scenario.ekf_mismatch".into(), 4)
        );
    }
}
