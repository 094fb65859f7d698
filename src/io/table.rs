//! Reading back the CSV tables tabletdem writes (`# ` comment lines, then a header and
//! rows), through the `csv` crate.

use std::path::Path;

use crate::error::{Error, Result};

/// A CSV table as text: its header and rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// Parses CSV text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Table> {
        let mut reader = csv::ReaderBuilder::new()
            .comment(Some(b'#'))
            .has_headers(true)
            .from_reader(text.as_bytes());
        let bad = |e: csv::Error| Error::invalid(origin, "CSV", e.to_string());
        let header = reader
            .headers()
            .map_err(bad)?
            .iter()
            .map(String::from)
            .collect();
        let rows = reader
            .records()
            .map(|r| r.map(|r| r.iter().map(String::from).collect()).map_err(bad))
            .collect::<Result<Vec<Vec<String>>>>()?;
        Ok(Table { header, rows })
    }

    /// Reads a CSV file.
    pub fn read(path: &Path) -> Result<Table> {
        let text = super::read_text(path, "read")?;
        Table::parse(&text, &path.display().to_string())
    }

    /// The numbers of column `name` (NaN where a cell is not a number), if it exists.
    pub fn numbers(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.header.iter().position(|c| c == name)?;
        Some(
            self.rows
                .iter()
                .map(|r| r.get(k).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN))
                .collect(),
        )
    }

    /// The CSV text of the table.
    pub fn to_csv(&self) -> Result<String> {
        let mut w = csv::Writer::from_writer(Vec::new());
        let fail = |e: csv::Error| Error::Run(format!("writing a table: {e}"));
        w.write_record(&self.header).map_err(fail)?;
        for r in &self.rows {
            w.write_record(r).map_err(fail)?;
        }
        let bytes = w
            .into_inner()
            .map_err(|e| Error::Run(format!("writing a table: {e}")))?;
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }

    /// The table as a Markdown table.
    pub fn to_markdown(&self) -> String {
        let line = |cells: &[String]| format!("| {} |\n", cells.join(" | "));
        let mut s = line(&self.header);
        s.push_str(&line(&vec!["---".to_string(); self.header.len()]));
        for r in &self.rows {
            s.push_str(&line(r));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_commented_series_reads_back_and_round_trips() {
        let t = Table::parse(
            "# a comment\n# another\nt_s,phase,x\n0,loading,1e-3\n1,free,x\n",
            "t",
        )
        .unwrap();
        assert_eq!(t.header, ["t_s", "phase", "x"]);
        assert_eq!(t.numbers("t_s").unwrap(), [0.0, 1.0]);
        let x = t.numbers("x").unwrap();
        assert_eq!(x[0], 1e-3);
        assert!(x[1].is_nan());
        assert!(t.numbers("nope").is_none());
        let again = Table::parse(&t.to_csv().unwrap(), "again").unwrap();
        assert_eq!(again, t);
        assert!(t
            .to_markdown()
            .starts_with("| t_s | phase | x |\n| --- | --- | --- |\n"));
        let e = Table::parse("a,b\n1,2,3\n", "bad.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.csv"), "{e}");
    }
}
