//! Errors in TOML input that name the file, the line, the full dotted key, the value as
//! written and what is allowed; shared by every parser of spfc's files (agent, formation,
//! scenario). Text in, located error out: reading the files is the caller's.

use toml::de::{DeTable, DeValue};

/// A configuration problem, fully located.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{}: {key} = {value}: {allowed}", line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct ConfigError {
    pub file: String,
    pub line: Option<usize>,
    pub key: String,
    pub value: String,
    pub allowed: String,
}

/// Deserialize TOML `text` of file `name`, turning a parse error into a located
/// [`ConfigError`]: its line and full dotted key from the error's span, the value as written
/// and what is allowed in words. Shared by every TOML file spfc reads.
pub fn from_toml<T: serde::de::DeserializeOwned>(name: &str, text: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let span = e.span();
        let message = e.message().trim().to_string();
        let line = span
            .as_ref()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
        let key = span.as_ref().and_then(|s| key_at(text, s.start));
        let written = span
            .as_ref()
            .and_then(|s| text.get(s.clone()))
            .map(|w| w.trim().to_string())
            .unwrap_or_default();
        let (key, value, allowed) = match (key, message.strip_prefix("invalid type: ")) {
            (Some(k), Some(rest)) => {
                let expected = rest.rsplit_once(", expected ").map_or(rest, |(_, x)| x);
                (
                    k,
                    written,
                    format!("expected {}", expected_in_words(expected)),
                )
            }
            (Some(k), None) if message.starts_with("unknown field") => {
                (k, "(unknown key)".to_string(), message)
            }
            (Some(k), None) => (k, written, message),
            (None, _) => ("(syntax)".to_string(), String::new(), message),
        };
        ConfigError {
            file: name.into(),
            line,
            key,
            value,
            allowed,
        }
    })
}

/// 1-based line of the value at `path` (e.g. `["controller", "period"]`) in `text`, if present.
pub fn line_of(text: &str, path: &[&str]) -> Option<usize> {
    let doc = DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut span = None;
    for (i, key) in path.iter().enumerate() {
        let (_, v) = table.iter().find(|(k, _)| k.get_ref().as_ref() == *key)?;
        span = Some(v.span());
        if i + 1 < path.len() {
            match v.get_ref() {
                DeValue::Table(t) => table = t,
                _ => return None,
            }
        }
    }
    span.map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
}

/// The dotted key whose key or value holds byte `offset` of `text` (the innermost one), e.g.
/// `controller.period` for an offset inside `period = "fast"` under `[controller]`.
pub fn key_at(text: &str, offset: usize) -> Option<String> {
    let doc = DeTable::parse(text).ok()?;
    find(doc.get_ref(), offset).map(|p| p.join("."))
}

/// Depth-first: a table's span in the document may be just its header, so every table is
/// searched; a key whose own key or value span holds the offset answers.
fn find(table: &toml::de::DeTable<'_>, offset: usize) -> Option<Vec<String>> {
    let inside = |s: std::ops::Range<usize>| s.start <= offset && offset < s.end.max(s.start + 1);
    for (k, v) in table.iter() {
        let name = k.get_ref().to_string();
        let here = inside(k.span()) || inside(v.span());
        let nested = match v.get_ref() {
            DeValue::Table(t) => find(t, offset),
            DeValue::Array(items) => items.iter().find_map(|it| match it.get_ref() {
                DeValue::Table(t) => find(t, offset),
                _ => None,
            }),
            _ => None,
        };
        match nested {
            Some(mut inner) => {
                inner.insert(0, name);
                return Some(inner);
            }
            None if here => return Some(vec![name]),
            None => {}
        }
    }
    None
}

/// A serde expectation ("f64", "u32", "a boolean", …) in the words of a config file's reader.
pub fn expected_in_words(expected: &str) -> String {
    let e = expected.trim();
    let words = match e {
        "f64" | "f32" => "a number",
        "u8" | "u16" | "u32" | "u64" | "usize" => "a whole number ≥ 0",
        "i8" | "i16" | "i32" | "i64" | "isize" => "a whole number",
        "a boolean" | "bool" => "true or false",
        "a string" => "a quoted string",
        "a sequence" => "an array [..]",
        _ => return e.to_string(),
    };
    words.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_nested_and_top_level_keys() {
        let t = "a = 1\n\n[controller]\nperiod = 0.1\nnp = 5\n[robot]\nport = \"x\"\n";
        assert_eq!(line_of(t, &["a"]), Some(1));
        assert_eq!(line_of(t, &["controller", "np"]), Some(5));
        assert_eq!(line_of(t, &["robot", "port"]), Some(7));
        assert_eq!(line_of(t, &["robot", "nope"]), None);
        assert_eq!(line_of("not toml [", &["a"]), None);
    }

    #[test]
    fn key_at_names_the_innermost_key() {
        let t = "a = 1\n[controller]\nperiod = \"fast\"\n[robot]\nport = \"x\"\n";
        let at = |s: &str| t.find(s).unwrap();
        assert_eq!(
            key_at(t, at("\"fast")).as_deref(),
            Some("controller.period")
        );
        assert_eq!(
            key_at(t, at("period")).as_deref(),
            Some("controller.period")
        );
        assert_eq!(key_at(t, at("1")).as_deref(), Some("a"));
        assert_eq!(key_at(t, at("\"x")).as_deref(), Some("robot.port"));
    }
}
