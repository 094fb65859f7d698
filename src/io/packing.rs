//! Packing files: CSV `id,x,y,z,r,material` in metres (SPEC §6); material by name.

use std::fmt::Write as _;
use std::path::Path;

use glam::DVec3;

use crate::config::MAX_PARTICLES;
use crate::error::{Error, Result};

/// The required header line.
pub const HEADER: &str = "id,x,y,z,r,material";

/// One sphere of a packing.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedSphere {
    pub id: u32,
    pub pos: DVec3,
    pub radius_m: f64,
    pub material: String,
}

/// Formats spheres as packing CSV (full f64 precision: a written packing reads back
/// bit for bit).
pub fn to_csv(spheres: &[PackedSphere]) -> String {
    let mut s = String::with_capacity(64 * spheres.len() + 32);
    s.push_str(HEADER);
    s.push('\n');
    for p in spheres {
        let _ = writeln!(
            s,
            "{},{:e},{:e},{:e},{:e},{}",
            p.id, p.pos.x, p.pos.y, p.pos.z, p.radius_m, p.material
        );
    }
    s
}

/// Writes a packing CSV atomically.
pub fn write_packing(path: &Path, spheres: &[PackedSphere]) -> Result<()> {
    super::write_atomic(path, to_csv(spheres).as_bytes())
}

/// Longest line a packing may have (bytes): a written line is about 110 bytes plus the
/// material name; anything longer is not a packing row.
pub const MAX_LINE_BYTES: usize = 1024;

/// Largest packing file (bytes): [`MAX_PARTICLES`] lines of [`MAX_LINE_BYTES`], refused
/// before it is read.
pub const MAX_FILE_BYTES: u64 = MAX_PARTICLES * MAX_LINE_BYTES as u64;

/// Parses packing CSV text; `origin` names it in errors. Ids must be unique; the spheres
/// come back sorted by id. At most [`MAX_PARTICLES`] spheres.
pub fn parse_packing(text: &str, origin: &str) -> Result<Vec<PackedSphere>> {
    parse_lines(text.lines().map(Ok), origin, MAX_PARTICLES)
}

/// Feeds lines (each `Ok(line)`, or the `Err` that says why a line could not be read) to
/// the CSV reader as one stream, a line at a time, so that the reader's line numbers are
/// the file's and a line that could not be read stops it there.
struct LineStream<I> {
    lines: I,
    buf: Vec<u8>,
    at: usize,
}

impl<I, S> std::io::Read for LineStream<I>
where
    I: Iterator<Item = std::result::Result<S, String>>,
    S: AsRef<str>,
{
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        while self.at == self.buf.len() {
            match self.lines.next() {
                None => return Ok(0),
                Some(Err(why)) => return Err(std::io::Error::other(why)),
                Some(Ok(line)) => {
                    self.buf.clear();
                    self.buf.extend_from_slice(line.as_ref().as_bytes());
                    self.buf.push(b'\n');
                    self.at = 0;
                }
            }
        }
        let n = out.len().min(self.buf.len() - self.at);
        out[..n].copy_from_slice(&self.buf[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

/// Parses packing rows from `lines` (an `Err` is a line that could not be read, already
/// naming its line) through the `csv` crate (quoted fields allowed, fields trimmed, blank
/// lines skipped), refusing more than `max_spheres` spheres as soon as the count passes it.
fn parse_lines<S: AsRef<str>>(
    lines: impl Iterator<Item = std::result::Result<S, String>>,
    origin: &str,
    max_spheres: u64,
) -> Result<Vec<PackedSphere>> {
    let err = |message: String| Error::Packing {
        path: origin.to_string(),
        message,
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(LineStream {
            lines,
            buf: Vec::new(),
            at: 0,
        });
    let mut records = reader.records().filter(|r| match r {
        Ok(r) => !r.iter().all(str::is_empty),
        Err(_) => true,
    });
    // A line the stream could not read carries its own message; anything else is the
    // CSV reader's (e.g. an unclosed quote), with its line.
    let record = |r: std::result::Result<csv::StringRecord, csv::Error>| {
        r.map_err(|e| match e.kind() {
            csv::ErrorKind::Io(io) => err(io.to_string()),
            _ => err(format!(
                "line {}: not CSV: {e}",
                e.position().map_or(0, |p| p.line())
            )),
        })
    };
    match records.next() {
        Some(h) => {
            let h = record(h)?;
            let header: Vec<&str> = h.iter().collect();
            if header.join(",") != HEADER {
                return Err(err(format!(
                    "line 1: header {:?} must be {HEADER:?}",
                    short(&header.join(","))
                )));
            }
        }
        None => return Err(err(format!("empty file: expected the header {HEADER:?}"))),
    }
    let mut out = Vec::new();
    for r in records {
        let fields = record(r)?;
        let n = fields.position().map_or(0, |p| p.line());
        if out.len() as u64 >= max_spheres {
            return Err(err(format!(
                "line {n}: more than {max_spheres} spheres: a packing may hold at most \
                 {max_spheres} (the largest particle count of a run)"
            )));
        }
        if fields.len() != 6 {
            return Err(err(format!(
                "line {n}: {} fields, expected 6 ({HEADER})",
                fields.len()
            )));
        }
        let id: u32 = fields[0].parse().map_err(|_| {
            err(format!(
                "line {n}: id = {:?}: must be an integer 0..2³²",
                short(&fields[0])
            ))
        })?;
        let num = |i: usize, name: &str| -> Result<f64> {
            let v: f64 = fields[i].parse().map_err(|_| {
                err(format!(
                    "line {n}: {name} = {:?}: must be a number (m)",
                    short(&fields[i])
                ))
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(format!("line {n}: {name} = {v}: must be finite")))
            }
        };
        let pos = DVec3::new(num(1, "x")?, num(2, "y")?, num(3, "z")?);
        let r = num(4, "r")?;
        if r <= 0.0 {
            return Err(err(format!("line {n}: r = {r}: must be greater than 0")));
        }
        if fields[5].is_empty() {
            return Err(err(format!(
                "line {n}: material is empty: must name a material"
            )));
        }
        out.push(PackedSphere {
            id,
            pos,
            radius_m: r,
            material: fields[5].to_string(),
        });
    }
    if out.is_empty() {
        return Err(err("no spheres after the header".into()));
    }
    out.sort_by_key(|p| p.id);
    if let Some(w) = out.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(err(format!(
            "id {} appears twice: ids must be unique",
            w[0].id
        )));
    }
    Ok(out)
}

/// At most 80 characters of a field, for an error message.
fn short(field: &str) -> String {
    field.chars().take(80).collect()
}

/// Reads a packing CSV file line by line: a file larger than [`MAX_FILE_BYTES`] is refused
/// before it is read, a line longer than [`MAX_LINE_BYTES`] or not UTF-8 when it is met,
/// and more than [`MAX_PARTICLES`] spheres at the first one too many.
pub fn read_packing(path: &Path) -> Result<Vec<PackedSphere>> {
    use std::io::{BufRead, Read};
    let origin = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| Error::io("read packing", path, e))?;
    let size = file
        .metadata()
        .map_err(|e| Error::io("read packing", path, e))?
        .len();
    if size > MAX_FILE_BYTES {
        return Err(Error::Packing {
            path: origin,
            message: format!(
                "{:.1} GiB: a packing may be at most {:.1} GiB ({MAX_PARTICLES} spheres of at \
                 most {MAX_LINE_BYTES} bytes a line)",
                size as f64 / GIB,
                MAX_FILE_BYTES as f64 / GIB
            ),
        });
    }
    let mut reader = std::io::BufReader::new(file);
    let mut line_no = 0usize;
    // One line at a time, at most MAX_LINE_BYTES + 1 bytes of it.
    let lines = std::iter::from_fn(move || {
        line_no += 1;
        let mut buf = Vec::new();
        let limit = MAX_LINE_BYTES as u64 + 1;
        match (&mut reader).take(limit).read_until(b'\n', &mut buf) {
            Ok(0) => None,
            Ok(read) if read as u64 == limit && buf.last() != Some(&b'\n') => Some(Err(format!(
                "line {line_no}: longer than {MAX_LINE_BYTES} bytes: not a packing row"
            ))),
            Ok(_) => Some(
                String::from_utf8(buf)
                    .map(|mut s| {
                        if s.ends_with('\n') {
                            s.pop();
                        }
                        if s.ends_with('\r') {
                            s.pop();
                        }
                        s
                    })
                    .map_err(|_| format!("line {line_no}: not UTF-8 text")),
            ),
            Err(e) => Some(Err(format!("line {line_no}: cannot read: {e}"))),
        }
    });
    parse_lines(lines, &origin, MAX_PARTICLES)
}

const GIB: f64 = (1u64 << 30) as f64;
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact() {
        let s = vec![
            PackedSphere {
                id: 1,
                pos: DVec3::new(1.0 / 3.0 * 1e-3, -2e-4, 7.123456789012345e-4),
                radius_m: 3.9e-5,
                material: "PH101".into(),
            },
            PackedSphere {
                id: 0,
                pos: DVec3::new(0.0, 1e-4, 5e-5),
                radius_m: 2.7e-5,
                material: "CCS".into(),
            },
        ];
        let back = parse_packing(&to_csv(&s), "t").unwrap();
        assert_eq!(back[0], s[1]);
        assert_eq!(back[1], s[0]);
    }

    #[test]
    fn malformed_packings_are_refused_with_the_line() {
        let cases = [
            ("", "empty file"),
            ("id,x,y,z\n", "header"),
            ("id,x,y,z,r,material\n0,1,2,3\n", "line 2: 4 fields"),
            ("id,x,y,z,r,material\n0,1,2,3,-1,A\n", "r = -1"),
            ("id,x,y,z,r,material\n0,1,2,nan,1,A\n", "z = NaN"),
            ("id,x,y,z,r,material\nx,1,2,3,1,A\n", "id = \"x\""),
            (
                "id,x,y,z,r,material\n0,1,2,3,1,A\n0,1,2,3,1,A\n",
                "appears twice",
            ),
            ("id,x,y,z,r,material\n", "no spheres"),
        ];
        for (text, want) in cases {
            let e = parse_packing(text, "p.csv").unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
        // A CSV reader: a quoted field may hold a comma; spaces around fields are trimmed.
        let q = parse_packing("id,x,y,z,r,material\n0, 1,2,3,1,\"A, B\"\n", "p.csv").unwrap();
        assert_eq!((q[0].pos.x, q[0].material.as_str()), (1.0, "A, B"));
    }

    #[test]
    fn one_sphere_too_many_is_refused_at_its_line() {
        let text = "id,x,y,z,r,material\n0,1,2,3,1,A\n\n1,1,2,5,1,A\n2,1,2,7,1,A\n";
        let lines = || text.lines().map(Ok::<_, String>);
        assert_eq!(parse_lines(lines(), "p.csv", 3).unwrap().len(), 3);
        let e = parse_lines(lines(), "p.csv", 2).unwrap_err().to_string();
        assert!(
            e.contains("p.csv") && e.contains("line 5: more than 2 spheres"),
            "{e}"
        );
    }
}
