//! Markdown tables, the human-readable side of every report.

/// A GitHub-flavoured Markdown table; `|` in cells is escaped.
pub fn markdown_table<S: AsRef<str>>(header: &[S], rows: &[Vec<String>]) -> String {
    let escape = |cell: &str| cell.replace('|', "\\|");
    let line = |cells: &mut dyn Iterator<Item = String>| {
        let mut out = String::from("|");
        for cell in cells {
            out.push(' ');
            out.push_str(&cell);
            out.push_str(" |");
        }
        out.push('\n');
        out
    };
    let mut out = line(&mut header.iter().map(|h| escape(h.as_ref())));
    out.push_str(&line(&mut header.iter().map(|_| "---".to_owned())));
    for row in rows {
        out.push_str(&line(&mut row.iter().map(|c| escape(c))));
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn renders_header_rule_and_rows() {
        let table = super::markdown_table(&["a", "b"], &[vec!["1".into(), "x|y".into()]]);
        assert_eq!(table, "| a | b |\n| --- | --- |\n| 1 | x\\|y |\n");
    }
}
