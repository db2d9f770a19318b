//! Markdown tables, the one text format every report of dahm prints: a header, the
//! `|---|` rule and one row per line, cells already formatted by the caller.

/// `header` and `rows` as a Markdown table, lines joined by `\n`, no trailing newline.
pub fn markdown_table<R>(header: &[&str], rows: R) -> String
where
    R: IntoIterator<Item = Vec<String>>,
{
    let line = |cells: &[&str]| format!("| {} |", cells.join(" | "));
    let mut lines = vec![line(header), format!("|{}", "---|".repeat(header.len()))];
    lines.extend(rows.into_iter().map(|r| {
        let cells: Vec<&str> = r.iter().map(String::as_str).collect();
        line(&cells)
    }));
    lines.join("\n")
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_table_is_header_rule_and_rows() {
        let t = super::markdown_table(&["a", "b"], [vec!["1".into(), "2".into()]]);
        assert_eq!(t, "| a | b |\n|---|---|\n| 1 | 2 |");
    }
}
