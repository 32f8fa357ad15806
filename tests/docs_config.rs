//! The file references in docs/reference/ against the schemas the code reads:
//! - every key the agent, formation and scenario files accept is documented, with a unit, a
//!   default and what is allowed, and every documented key is accepted;
//! - where the "allowed" column is a plain `LO ..= HI`, both ends load and a value just
//!   outside either end is refused.
//!
//! The schema's key list is not copied here: it is read from the parser itself, from the
//! "unknown field `…`, expected one of …" error serde gives for a key no table has.

use spfc_core::formation::Formation;
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

const UNKNOWN: &str = "zz_not_a_key";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// One documented key: its section ("" = top level) and its columns.
#[derive(Debug, Clone)]
struct Row {
    section: String,
    key: String,
    unit: String,
    default: String,
    allowed: String,
}

/// The rows of a reference page: under a heading that names a table (`` `[robot]` ``,
/// `` `[agents.N]` ``, `` `[[fault]]` ``), or the top level (a heading without one); each row
/// `` | `key`, `key2` | unit | default | allowed | meaning | ``.
fn documented(page: &str) -> (Vec<Row>, BTreeSet<String>) {
    let text = std::fs::read_to_string(root().join(page)).unwrap();
    let mut section = String::new();
    let mut sections = BTreeSet::new();
    let mut rows = Vec::new();
    for line in text.lines() {
        if line.starts_with('#') {
            section = match line.split_once("`[") {
                Some((_, rest)) => {
                    let name = rest.trim_start_matches('[');
                    let name = name.split([']', '.']).next().unwrap_or("");
                    sections.insert(name.to_string());
                    name.to_string()
                }
                None => String::new(),
            };
            continue;
        }
        if !line.starts_with("| `") {
            continue;
        }
        // `\|` is a pipe inside a cell (|v ± w·b/2|), not a column break.
        let line = line.replace("\\|", "\u{1}");
        let cells: Vec<String> = line
            .trim()
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().replace('\u{1}', "|"))
            .collect();
        assert!(
            cells.len() >= 5,
            "{page}: a key row needs | key | unit | default | allowed | meaning |: {line}"
        );
        for key in cells[0].split(',') {
            let key = key.trim().trim_matches('`').to_string();
            rows.push(Row {
                section: section.clone(),
                key,
                unit: cells[1].clone(),
                default: cells[2].clone(),
                allowed: cells[3].clone(),
            });
        }
    }
    (rows, sections)
}

/// The field names serde lists when it meets an unknown one.
fn expected_fields(message: &str) -> BTreeSet<String> {
    let (_, list) = message
        .split_once("expected")
        .unwrap_or_else(|| panic!("not an unknown-field error: {message}"));
    list.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// Check the documented rows against `schema` (section -> keys; "" = top level, where the
/// tables themselves are listed as headings rather than rows).
fn compare(page: &str, schema: &BTreeMap<String, BTreeSet<String>>) {
    let (rows, sections) = documented(page);
    let mut problems = Vec::new();
    for (section, keys) in schema {
        for key in keys {
            let as_row = rows.iter().any(|r| &r.section == section && &r.key == key);
            let as_heading = section.is_empty() && sections.contains(key);
            if !as_row && !as_heading {
                problems.push(format!("[{section}] {key}: in the schema, not documented"));
            }
        }
    }
    for r in &rows {
        let known = schema.get(&r.section).is_some_and(|k| k.contains(&r.key));
        if !known {
            problems.push(format!(
                "[{}] {}: documented, but the file format has no such key",
                r.section, r.key
            ));
        }
        for (what, v) in [
            ("unit", &r.unit),
            ("default", &r.default),
            ("allowed", &r.allowed),
        ] {
            if v.is_empty() {
                problems.push(format!("[{}] {}: no {what}", r.section, r.key));
            }
        }
    }
    for s in &sections {
        if !schema.contains_key(s) && !schema[""].contains(s) {
            problems.push(format!(
                "[{s}]: documented table the file format does not have"
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "{page} disagrees with the code:\n{}",
        problems.join("\n")
    );
}

/// `LO ..= HI` if that is all the "allowed" column says.
fn plain_range(allowed: &str) -> Option<(f64, f64)> {
    let (lo, hi) = allowed.split_once("..=")?;
    let num = |s: &str| s.trim().replace('−', "-").parse::<f64>().ok();
    Some((num(lo)?, num(hi)?))
}

/// Values just outside `lo ..= hi`: whole numbers stay whole (integer keys).
fn outside(lo: f64, hi: f64) -> [f64; 2] {
    if lo.fract() == 0.0 && hi.fract() == 0.0 {
        [lo - 1.0, hi + 1.0]
    } else {
        [
            lo - lo.abs().max(1e-3) * 0.01,
            hi + hi.abs().max(1e-3) * 0.01,
        ]
    }
}

fn toml_number(v: f64) -> String {
    if v.fract() == 0.0 {
        format!("{}", v as i64)
    } else {
        format!("{v}")
    }
}

/// Check both ends of every plain range with `load(section, key, value)` (true = accepted).
fn check_ranges(page: &str, load: impl Fn(&str, &str, &str) -> bool) -> usize {
    let (rows, _) = documented(page);
    let mut problems = Vec::new();
    let mut checked = 0;
    for r in rows {
        let Some((lo, hi)) = plain_range(&r.allowed) else {
            continue;
        };
        checked += 1;
        for v in [lo, hi] {
            if !load(&r.section, &r.key, &toml_number(v)) {
                problems.push(format!(
                    "[{}] {} = {v}: documented allowed, refused",
                    r.section, r.key
                ));
            }
        }
        for v in outside(lo, hi) {
            if load(&r.section, &r.key, &toml_number(v)) {
                problems.push(format!(
                    "[{}] {} = {v}: documented refused, accepted",
                    r.section, r.key
                ));
            }
        }
    }
    assert!(
        problems.is_empty(),
        "{page}: ranges disagree with the code:\n{}",
        problems.join("\n")
    );
    checked
}

// ---- agent file ----

/// A minimal valid agent file, table by table.
fn agent_tables() -> BTreeMap<String, Vec<String>> {
    let mut t = BTreeMap::new();
    t.insert("agent".into(), vec!["id = 1".into()]);
    t.insert("robot".into(), vec!["port = \"/dev/null\"".into()]);
    t.insert(
        "path".into(),
        vec![
            "from = [0.0, 0.0, 0.0]".into(),
            "to = [4.0, 3.0, 90.0]".into(),
            "radius = 0.5".into(),
        ],
    );
    t
}

fn agent_text(tables: &BTreeMap<String, Vec<String>>, top: &[String]) -> String {
    let mut s = top.join("\n");
    s.push('\n');
    for (name, lines) in tables {
        s.push_str(&format!("[{name}]\n{}\n", lines.join("\n")));
    }
    s
}

fn agent_unknown(section: &str) -> String {
    let mut t = agent_tables();
    let line = format!("{UNKNOWN} = 1");
    if section.is_empty() {
        return spfc_config::parse("a.toml", &agent_text(&t, &[line]))
            .unwrap_err()
            .allowed;
    }
    t.entry(section.into()).or_default().push(line);
    spfc_config::parse("a.toml", &agent_text(&t, &[]))
        .unwrap_err()
        .allowed
}

fn agent_schema() -> BTreeMap<String, BTreeSet<String>> {
    let top = expected_fields(&agent_unknown(""));
    let mut schema = BTreeMap::new();
    for s in &top {
        schema.insert(s.clone(), expected_fields(&agent_unknown(s)));
    }
    schema.insert(String::new(), top);
    schema
}

#[test]
fn agent_file_reference_documents_every_key_and_only_those() {
    compare("docs/reference/agent-file.md", &agent_schema());
}

#[test]
fn agent_file_reference_ranges_are_the_validators() {
    let n = check_ranges("docs/reference/agent-file.md", |section, key, value| {
        let mut t = agent_tables();
        let lines = t.entry(section.into()).or_default();
        lines.retain(|l| !l.starts_with(&format!("{key} ")));
        lines.push(format!("{key} = {value}"));
        if section == "formation" && key != "file" {
            // `[formation]` needs its file; the ranges checked here need no formation.
            lines.push("file = \"formation.toml\"".into());
        }
        if section == "model" {
            // `[model]` needs all its keys; the others at the nominal robot's values.
            for (k, v) in [
                ("gain_right", "1.0"),
                ("gain_left", "1.0"),
                ("lag", "0.05"),
                ("accel", "0.5"),
                ("wheel_base", "0.235"),
            ] {
                if k != key {
                    lines.push(format!("{k} = {v}"));
                }
            }
        }
        let text = agent_text(&t, &[]);
        match spfc_config::parse("a.toml", &text) {
            // `[formation] latency` is checked where the socket is bound, against the
            // formation the file names.
            Ok(c) => c.formation.as_ref().is_none_or(|f| {
                let formation =
                    Formation::parse("f.toml", &format!("{FORMATION}{MEMBERS}"), group_key())
                        .expect("test formation");
                f.bind_addr("a.toml", &formation, 1).is_ok()
            }),
            Err(_) => false,
        }
    });
    assert!(n >= 20, "only {n} plain ranges checked");
}

// ---- formation file ----

const FORMATION: &str = "name = \"t\"\nkey_file = \"k\"\n";
const MEMBERS: &str = "[agents.1]\ndelta_s = 0.0\naddress = \"127.0.0.1:7101\"\nneighbours = [2]\n\
                       [agents.2]\ndelta_s = -0.6\naddress = \"127.0.0.1:7102\"\nneighbours = [1]\n";

fn group_key() -> spfc_wire::Key {
    spfc_wire::Key::new(&[7; 32])
}

fn formation_schema() -> BTreeMap<String, BTreeSet<String>> {
    let top = Formation::parse(
        "f.toml",
        &format!("{UNKNOWN} = 1\n{FORMATION}{MEMBERS}"),
        group_key(),
    )
    .unwrap_err()
    .allowed;
    let agents = Formation::parse(
        "f.toml",
        &format!("{FORMATION}{MEMBERS}{UNKNOWN} = 1\n"),
        group_key(),
    )
    .unwrap_err()
    .allowed;
    BTreeMap::from([
        (String::new(), expected_fields(&top)),
        ("agents".to_string(), expected_fields(&agents)),
    ])
}

#[test]
fn formation_file_reference_documents_every_key_and_only_those() {
    compare("docs/reference/formation-file.md", &formation_schema());
}

#[test]
fn formation_file_reference_ranges_are_the_validators() {
    let n = check_ranges("docs/reference/formation-file.md", |section, key, value| {
        let text = if section.is_empty() {
            format!("{FORMATION}{key} = {value}\n{MEMBERS}")
        } else {
            // The first member's key (written after its own lines: the last one wins
            // only if it is not a duplicate, so drop the default line first).
            let members = MEMBERS.replacen("delta_s = 0.0\n", "", 1);
            let members = members.replacen(
                "[agents.1]\n",
                &format!(
                    "[agents.1]\n{key} = {value}\n{}",
                    if key == "delta_s" {
                        ""
                    } else {
                        "delta_s = 0.0\n"
                    }
                ),
                1,
            );
            format!("{FORMATION}{members}")
        };
        Formation::parse("f.toml", &text, group_key()).is_ok()
    });
    assert!(n >= 8, "only {n} plain ranges checked");
}

// ---- scenario file ----

fn scenario_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spfc-docs-config-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A scenario file next to a copy of the shipped triangle formation (its test keys).
fn scenario_load(name: &str, text: &str) -> Result<(), spfc_config::ConfigError> {
    let d = scenario_dir(name);
    let formation = root().join("config/triangle/formation.toml");
    let file = d.join("s.toml");
    let text = text.replace("FORMATION", &formation.display().to_string());
    std::fs::write(&file, text).unwrap();
    let r = spfc_lab::scenario::Scenario::load(&file).map(|_| ());
    let _ = std::fs::remove_dir_all(&d);
    r
}

const SCENARIO_TOP: &str = "name = \"s\"\nformation = \"FORMATION\"\n";
const SCENARIO_PATH: &str = "[path]\nfrom = [0.0, 0.0, 0.0]\nto = [6.0, 0.0, 0.0]\nradius = 0.5\n";

fn scenario_schema() -> BTreeMap<String, BTreeSet<String>> {
    let unknown = |name: &str, text: String| {
        expected_fields(&scenario_load(name, &text).unwrap_err().allowed)
    };
    let u = format!("{UNKNOWN} = 1\n");
    BTreeMap::from([
        (
            String::new(),
            unknown("top", format!("{u}{SCENARIO_TOP}{SCENARIO_PATH}")),
        ),
        (
            "path".to_string(),
            unknown("path", format!("{SCENARIO_TOP}{SCENARIO_PATH}{u}")),
        ),
        (
            "realism".to_string(),
            unknown(
                "realism",
                format!("{SCENARIO_TOP}{SCENARIO_PATH}[realism]\n{u}"),
            ),
        ),
        (
            "fault".to_string(),
            unknown(
                "fault",
                format!("{SCENARIO_TOP}{SCENARIO_PATH}[[fault]]\n{u}"),
            ),
        ),
        // `[controller]` takes the agent file's [controller] keys (documented there).
        ("controller".to_string(), BTreeSet::new()),
    ])
}

#[test]
fn scenario_file_reference_documents_every_key_and_only_those() {
    compare("docs/reference/scenario-file.md", &scenario_schema());
}

#[test]
fn scenario_file_reference_ranges_are_the_validators() {
    let n = check_ranges("docs/reference/scenario-file.md", |section, key, value| {
        let text = match section {
            "" => format!("{SCENARIO_TOP}{key} = {value}\n{SCENARIO_PATH}"),
            s => format!("{SCENARIO_TOP}{SCENARIO_PATH}[{s}]\n{key} = {value}\n"),
        };
        scenario_load(&format!("{section}-{key}"), &text).is_ok()
    });
    assert!(n >= 15, "only {n} plain ranges checked");
}

#[test]
fn the_doc_table_parser_reads_keys_sections_and_columns() {
    let (rows, _) = documented("docs/reference/agent-file.md");
    let period = rows
        .iter()
        .find(|r| r.section == "controller" && r.key == "period")
        .expect("[controller] period documented");
    assert_eq!(period.unit, "s");
    assert_eq!(period.default, "0.1");
    assert_eq!(plain_range(&period.allowed), Some((0.01, 1.0)));
    assert_eq!(
        expected_fields("unknown field `x`, expected one of `a`, `b`"),
        BTreeSet::from(["a".to_string(), "b".to_string()])
    );
}
