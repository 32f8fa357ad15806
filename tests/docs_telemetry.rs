//! docs/reference/logs.md documents every `telemetry.csv` column, with its unit, as
//! `spfc_core::telemetry::HEADER` writes them: the header line on the page is the code's, and
//! every column of it has a row in the page's table (and no row names a column that is not).

use std::collections::BTreeSet;

fn page() -> String {
    std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/docs/reference/logs.md"
    ))
    .expect("docs/reference/logs.md")
}

/// The column names in the first cell of each row of the table under `## \`telemetry.csv\``.
fn documented(text: &str) -> BTreeSet<String> {
    text.lines()
        .skip_while(|l| !l.starts_with("## `telemetry.csv`"))
        .skip(1)
        .take_while(|l| !l.starts_with("## "))
        .filter(|l| l.starts_with("| `"))
        .flat_map(|l| {
            let first = l.split('|').nth(1).unwrap_or_default();
            first
                .split(',')
                .map(|c| c.trim().trim_matches('`').to_string())
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn the_telemetry_columns_on_the_page_are_the_codes() {
    let text = page();
    assert!(
        text.contains(&format!("Header `{}`", spfc_core::telemetry::HEADER)),
        "docs/reference/logs.md: the header line is not spfc_core::telemetry::HEADER ({})",
        spfc_core::telemetry::HEADER
    );
    let code: BTreeSet<String> = spfc_core::telemetry::HEADER
        .split(',')
        .map(str::to_string)
        .collect();
    let doc = documented(&text);
    assert_eq!(
        doc, code,
        "columns documented in docs/reference/logs.md vs the code's HEADER"
    );
}

#[test]
fn the_table_parser_reads_grouped_cells() {
    let t = "## `telemetry.csv`\n\n| column | unit |\n|---|---|\n| `t` | s |\n| `x`, `y` | m |\n\n## next\n| `z` | m |\n";
    let got: Vec<String> = documented(t).into_iter().collect();
    assert_eq!(got, ["t", "x", "y"]);
}
