//! Time-series CSV: a header and rows of numbers, written atomically.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::Result;

/// A table of named numeric columns.
#[derive(Debug, Clone, Default)]
pub struct Series {
    pub columns: Vec<&'static str>,
    pub rows: Vec<Vec<f64>>,
}

impl Series {
    /// An empty series with these columns.
    pub fn new(columns: &[&'static str]) -> Self {
        Series {
            columns: columns.to_vec(),
            rows: Vec::new(),
        }
    }

    /// Appends a row (must have one value per column).
    pub fn push(&mut self, row: Vec<f64>) {
        debug_assert_eq!(row.len(), self.columns.len());
        self.rows.push(row);
    }

    /// Values of one column.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.columns.iter().position(|c| *c == name)?;
        Some(self.rows.iter().map(|r| r[k]).collect())
    }

    /// CSV text, with `comment` lines (e.g. scalings) first, each prefixed by `# `.
    pub fn to_csv(&self, comment: &[String]) -> String {
        let mut s = String::new();
        for c in comment {
            let _ = writeln!(s, "# {c}");
        }
        s.push_str(&self.columns.join(","));
        s.push('\n');
        for r in &self.rows {
            let line: Vec<String> = r.iter().map(|v| format!("{v:e}")).collect();
            s.push_str(&line.join(","));
            s.push('\n');
        }
        s
    }

    /// Writes the CSV atomically.
    pub fn write(&self, path: &Path, comment: &[String]) -> Result<()> {
        super::write_atomic(path, self.to_csv(comment).as_bytes())
    }
}
