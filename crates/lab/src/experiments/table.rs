//! Tables of results: written as CSV (raw numbers, full precision) and printed as aligned
//! text (a short summary on stdout).

use anyhow::{Context, Result, bail};
use std::fmt::Write as _;
use std::path::Path;

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    pub fn new(header: &[&str]) -> Table {
        Table {
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Append a row; it must have one cell per column.
    pub fn push(&mut self, row: Vec<String>) -> Result<()> {
        if row.len() != self.header.len() {
            bail!(
                "row of {} cells for {} columns",
                row.len(),
                self.header.len()
            );
        }
        self.rows.push(row);
        Ok(())
    }

    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        for row in std::iter::once(&self.header).chain(&self.rows) {
            let cells: Vec<String> = row.iter().map(|c| csv_cell(c)).collect();
            out.push_str(&cells.join(","));
            out.push('\n');
        }
        out
    }

    pub fn write_csv(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_csv()).with_context(|| format!("writing {}", path.display()))
    }

    /// Columns padded to their widest cell.
    pub fn to_text(&self) -> String {
        let widths: Vec<usize> = (0..self.header.len())
            .map(|c| {
                std::iter::once(&self.header)
                    .chain(&self.rows)
                    .map(|r| r[c].chars().count())
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        let mut out = String::new();
        for row in std::iter::once(&self.header).chain(&self.rows) {
            let line: Vec<String> = row
                .iter()
                .zip(&widths)
                .map(|(cell, w)| format!("{cell:>w$}"))
                .collect();
            let _ = writeln!(out, "{}", line.join("  ").trim_end());
        }
        out
    }
}

/// Quote a cell that holds a comma, quote or newline (RFC 4180).
fn csv_cell(c: &str) -> String {
    if c.contains([',', '"', '\n']) {
        format!("\"{}\"", c.replace('"', "\"\""))
    } else {
        c.to_string()
    }
}

/// A number for a CSV cell: full precision, `nan` for missing.
pub fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        "nan".into()
    }
}

/// "mean ± std" with `digits` decimals, for printed tables.
pub fn pm(mean: f64, std: f64, digits: usize) -> String {
    format!("{mean:.digits$} ± {std:.digits$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_and_text_aligns() {
        let mut t = Table::new(&["algo", "value"]);
        t.push(vec!["a,b".into(), num(1.5)]).unwrap();
        t.push(vec!["hmca".into(), num(f64::NAN)]).unwrap();
        assert_eq!(t.to_csv(), "algo,value\n\"a,b\",1.5\nhmca,nan\n");
        assert!(t.push(vec!["x".into()]).is_err());
        let text = t.to_text();
        assert_eq!(text.lines().count(), 3);
        assert!(
            text.lines()
                .all(|l| l.ends_with("value") || l.ends_with("1.5") || l.ends_with("nan"))
        );
        assert_eq!(pm(1.0, 0.25, 2), "1.00 ± 0.25");
    }
}
