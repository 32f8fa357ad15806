//! Where a key sits in a TOML file, so validation errors can name the line.

use toml::de::{DeTable, DeValue};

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
}
