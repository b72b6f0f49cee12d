//! Demonstrations and the demonstration CSV format.
//!
//! The format: a header row whose first column is `t` (seconds,
//! strictly increasing) followed by one column per degree of freedom (`x,y,z` for a Cartesian
//! position in metres). Any sample rate; rows need not be evenly spaced. Blank lines and lines
//! starting with `#` are ignored. Every malformed input is a [`LearnError::Demo`] naming the file,
//! the line and the reason; nothing panics.
//!
//! ```
//! use reprise_learn::Demonstration;
//! let csv = "t,x,y\n0.0,0.1,0.2\n0.01,0.1,0.21\n0.02,0.1,0.22\n0.03,0.1,0.23\n0.04,0.1,0.24\n\
//!            0.05,0.1,0.25\n0.06,0.1,0.26\n0.07,0.1,0.27\n0.08,0.1,0.28\n0.09,0.1,0.29\n";
//! let d = Demonstration::from_csv_bytes("take1.csv", csv.as_bytes()).unwrap();
//! assert_eq!(d.dof_names, ["x", "y"]);
//! assert_eq!(d.len(), 10);
//! ```

use crate::error::{LearnError, Location, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Fewest samples a demonstration may have (the smoothing filter needs a window).
pub const MIN_ROWS: usize = 10;
/// Largest demonstration file read, bytes (256 MiB: about 1.5 h of three DOF at 1 kHz).
pub const MAX_CSV_BYTES: u64 = 256 << 20;
/// Longest field accepted, bytes (a number needs at most about 25).
pub const MAX_FIELD_BYTES: usize = 64;
/// Largest piece of input an error message quotes, characters.
pub const MAX_QUOTED_CHARS: usize = 40;

/// Why a file with metadata `meta` is not read as an input of at most `max_bytes` (`what`
/// names the kind of input), or `None`. A directory, FIFO or device is refused before reading:
/// reading it would fail late, block forever or never end.
pub(crate) fn input_file_problem(
    meta: &std::fs::Metadata,
    max_bytes: u64,
    what: &str,
) -> Option<String> {
    if !meta.is_file() {
        Some("not a regular file".into())
    } else if meta.len() > max_bytes {
        Some(format!(
            "{} bytes is more than {what} may have ({max_bytes})",
            meta.len()
        ))
    } else {
        None
    }
}

/// `s` as an error message quotes it: whole if at most [`MAX_QUOTED_CHARS`] characters, else
/// its first ones, `…` and its length, so that no input can make an error message large.
pub fn truncated(s: &str) -> String {
    truncated_to(s, MAX_QUOTED_CHARS)
}

/// [`truncated`] with a limit of `max_chars` characters.
pub fn truncated_to(s: &str, max_chars: usize) -> String {
    match s.char_indices().nth(max_chars) {
        None => s.to_string(),
        Some((cut, _)) => format!("{}… ({} bytes)", &s[..cut], s.len()),
    }
}

/// One demonstration: time stamps and one position column per DOF.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Demonstration {
    /// Where it came from (file path or a caller-given name).
    pub name: String,
    /// Names of the DOF columns, in file order (the `t` column excluded).
    pub dof_names: Vec<String>,
    /// Sample times, s, strictly increasing.
    pub t_s: Vec<f64>,
    /// `columns[d][i]`: position of DOF `d` at sample `i`, in the file's units (SI: m).
    pub columns: Vec<Vec<f64>>,
    /// blake3 hash (hex) of the bytes the demonstration was read from; empty if built in memory.
    pub content_hash: String,
}

fn demo_err(file: &Path, line: usize, reason: impl Into<String>) -> LearnError {
    LearnError::Demo {
        at: Location {
            file: file.to_path_buf(),
            line,
        },
        reason: reason.into(),
    }
}

impl Demonstration {
    /// Builds a demonstration from arrays, checking the same rules as the CSV reader (line 0 in
    /// errors: the data did not come from a file).
    pub fn new(
        name: impl Into<String>,
        dof_names: Vec<String>,
        t_s: Vec<f64>,
        columns: Vec<Vec<f64>>,
    ) -> Result<Self> {
        let name = name.into();
        let file = PathBuf::from(&name);
        if dof_names.is_empty() || dof_names.len() != columns.len() {
            return Err(demo_err(
                &file,
                0,
                format!(
                    "{} DOF names for {} columns (need at least one DOF)",
                    dof_names.len(),
                    columns.len()
                ),
            ));
        }
        if t_s.len() < MIN_ROWS {
            return Err(demo_err(
                &file,
                0,
                format!("too few samples: {} (need at least {MIN_ROWS})", t_s.len()),
            ));
        }
        for (d, c) in columns.iter().enumerate() {
            if c.len() != t_s.len() {
                return Err(demo_err(
                    &file,
                    0,
                    format!(
                        "column `{}` has {} samples, `t` has {}",
                        dof_names[d],
                        c.len(),
                        t_s.len()
                    ),
                ));
            }
            if let Some(i) = c.iter().position(|v| !v.is_finite()) {
                return Err(demo_err(
                    &file,
                    0,
                    format!("sample {i} of `{}` is not finite", dof_names[d]),
                ));
            }
        }
        for i in 0..t_s.len() {
            if !t_s[i].is_finite() {
                return Err(demo_err(
                    &file,
                    0,
                    format!("time of sample {i} is not finite"),
                ));
            }
            if i > 0 && t_s[i] <= t_s[i - 1] {
                return Err(demo_err(
                    &file,
                    0,
                    format!("time does not increase at sample {i}"),
                ));
            }
        }
        Ok(Self {
            name,
            dof_names,
            t_s,
            columns,
            content_hash: String::new(),
        })
    }

    /// Reads a demonstration CSV file.
    pub fn from_csv_path(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let meta = std::fs::metadata(path).map_err(|source| LearnError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        if let Some(why) = input_file_problem(&meta, MAX_CSV_BYTES, "a demonstration") {
            return Err(demo_err(path, 0, why));
        }
        let bytes = std::fs::read(path).map_err(|source| LearnError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_csv_bytes(path, &bytes)
    }

    /// Parses demonstration CSV from memory; `file` names the source in errors.
    pub fn from_csv_bytes(file: impl AsRef<Path>, bytes: &[u8]) -> Result<Self> {
        let file = file.as_ref();
        if bytes.len() as u64 > MAX_CSV_BYTES {
            return Err(demo_err(
                file,
                0,
                format!(
                    "{} bytes is more than a demonstration may have ({MAX_CSV_BYTES})",
                    bytes.len()
                ),
            ));
        }
        let text = match std::str::from_utf8(bytes) {
            Ok(t) => t,
            Err(e) => {
                let line = 1 + bytes[..e.valid_up_to()]
                    .iter()
                    .filter(|&&b| b == b'\n')
                    .count();
                return Err(demo_err(file, line, "not UTF-8 text: is this a CSV file?"));
            }
        };
        let mut lines = text
            .split('\n')
            .enumerate()
            .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l).trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));

        let (header_line, header) = lines
            .next()
            .ok_or_else(|| demo_err(file, 0, "empty file: expected a header row `t,<dof>...`"))?;
        let names: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        if names
            .first()
            .map(|s| s.parse::<f64>().is_ok())
            .unwrap_or(false)
        {
            return Err(demo_err(
                file,
                header_line,
                "missing header: the first row is numbers; add a header row like `t,x,y,z`",
            ));
        }
        if names.first().map(String::as_str) != Some("t") {
            return Err(demo_err(
                file,
                header_line,
                format!(
                    "the first header column must be `t` (time in seconds), found `{}`",
                    truncated(names.first().map(String::as_str).unwrap_or(""))
                ),
            ));
        }
        if names.len() < 2 {
            return Err(demo_err(file, header_line, "no DOF columns after `t`"));
        }
        for (i, n) in names.iter().enumerate() {
            if n.len() > MAX_FIELD_BYTES || n.chars().any(char::is_control) {
                return Err(demo_err(
                    file,
                    header_line,
                    format!(
                        "header column {} `{}` is not a name of at most {MAX_FIELD_BYTES} printable bytes",
                        i + 1,
                        truncated(n)
                    ),
                ));
            }
            if n.is_empty() {
                return Err(demo_err(
                    file,
                    header_line,
                    format!("header column {} is empty", i + 1),
                ));
            }
            if names[..i].contains(n) {
                return Err(demo_err(
                    file,
                    header_line,
                    format!("header column `{}` appears twice", truncated(n)),
                ));
            }
        }
        let dof = names.len() - 1;
        let mut t_s = Vec::new();
        let mut columns = vec![Vec::new(); dof];
        for (line, row) in lines {
            let mut n_fields = 0;
            for (j, field) in row.split(',').enumerate() {
                n_fields += 1;
                if j > dof {
                    continue;
                }
                let field = field.trim();
                if field.len() > MAX_FIELD_BYTES {
                    return Err(demo_err(
                        file,
                        line,
                        format!(
                            "column `{}`: `{}` is longer than a number may be ({MAX_FIELD_BYTES} bytes)",
                            names[j],
                            truncated(field)
                        ),
                    ));
                }
                let v: f64 = field.parse().map_err(|_| {
                    demo_err(
                        file,
                        line,
                        format!("column `{}`: `{field}` is not a number", names[j]),
                    )
                })?;
                if !v.is_finite() {
                    return Err(demo_err(
                        file,
                        line,
                        format!("column `{}`: {field} is not finite", names[j]),
                    ));
                }
                if j == 0 {
                    if let Some(&prev) = t_s.last() {
                        if v <= prev {
                            return Err(demo_err(
                                file,
                                line,
                                format!("time {v} s does not increase (previous row: {prev} s)"),
                            ));
                        }
                    }
                    t_s.push(v);
                } else {
                    columns[j - 1].push(v);
                }
            }
            if n_fields != dof + 1 {
                return Err(demo_err(
                    file,
                    line,
                    format!("ragged row: {n_fields} fields, the header has {}", dof + 1),
                ));
            }
        }
        if t_s.len() < MIN_ROWS {
            return Err(demo_err(
                file,
                0,
                format!("too few rows: {} (need at least {MIN_ROWS})", t_s.len()),
            ));
        }
        Ok(Self {
            name: file.display().to_string(),
            dof_names: names[1..].to_vec(),
            t_s,
            columns,
            content_hash: blake3::hash(bytes).to_hex().to_string(),
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there are no samples (never true for a validated demonstration).
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Number of DOF.
    pub fn dof(&self) -> usize {
        self.columns.len()
    }

    /// Duration from first to last sample, s.
    pub fn duration_s(&self) -> f64 {
        match (self.t_s.first(), self.t_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// Position of every DOF at sample `i` (None past the end).
    pub fn position(&self, i: usize) -> Option<Vec<f64>> {
        self.columns.iter().map(|c| c.get(i).copied()).collect()
    }

    /// Writes the demonstration as CSV (`t,<dof names>`), full precision.
    pub fn to_csv(&self) -> String {
        let mut s = String::with_capacity(self.len() * 16 * (self.dof() + 1));
        s.push('t');
        for n in &self.dof_names {
            s.push(',');
            s.push_str(n);
        }
        s.push('\n');
        for i in 0..self.len() {
            s.push_str(&format!("{}", self.t_s[i]));
            for c in &self.columns {
                s.push_str(&format!(",{}", c[i]));
            }
            s.push('\n');
        }
        s
    }
}

/// Reads several demonstration files and checks that they name the same DOF in the same order.
pub fn read_demonstrations<P: AsRef<Path>>(paths: &[P]) -> Result<Vec<Demonstration>> {
    let demos = paths
        .iter()
        .map(Demonstration::from_csv_path)
        .collect::<Result<Vec<_>>>()?;
    check_consistent(&demos)?;
    Ok(demos)
}

/// Checks that every demonstration has the first one's DOF names (and that there is at least one).
pub fn check_consistent(demos: &[Demonstration]) -> Result<()> {
    let first = demos
        .first()
        .ok_or_else(|| LearnError::Inconsistent("no demonstrations given".into()))?;
    for d in &demos[1..] {
        if d.dof_names != first.dof_names {
            return Err(LearnError::Inconsistent(format!(
                "{}: DOF columns [{}] differ from [{}] in {}",
                d.name,
                d.dof_names.join(","),
                first.dof_names.join(","),
                first.name
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good(rows: usize) -> String {
        let mut s = String::from("t,x,y,z\n");
        for i in 0..rows {
            s.push_str(&format!("{},{},0.5,-1\n", i as f64 * 0.01, i as f64));
        }
        s
    }

    fn err_of(text: &str) -> String {
        match Demonstration::from_csv_bytes("d.csv", text.as_bytes()) {
            Ok(_) => panic!("accepted bad input: {text:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn reads_a_well_formed_file_with_crlf_comments_and_uneven_rows() {
        let mut s = String::from("# recorded by hand\r\nt, x ,y\r\n");
        let mut t = 0.0;
        for i in 0..12 {
            t += if i % 2 == 0 { 0.001 } else { 0.003 };
            s.push_str(&format!("{t},{i},{}\r\n", -(i as f64)));
        }
        let d = Demonstration::from_csv_bytes("a.csv", s.as_bytes()).unwrap();
        assert_eq!(d.dof_names, ["x", "y"]);
        assert_eq!(d.len(), 12);
        assert_eq!(d.columns[1][3], -3.0);
        assert_eq!(d.content_hash.len(), 64);
        let back = Demonstration::from_csv_bytes("b.csv", d.to_csv().as_bytes()).unwrap();
        assert_eq!(back.columns, d.columns);
        assert_eq!(back.t_s, d.t_s);
    }

    #[test]
    fn every_malformation_names_line_and_reason() {
        assert!(err_of("").contains("empty file"));
        assert!(err_of("\n\n").contains("empty file"));
        assert!(err_of("0,1,2\n0.1,1,2\n").contains("d.csv:1: missing header"));
        assert!(err_of("time,x\n").contains("first header column must be `t`"));
        assert!(err_of("t\n0\n").contains("no DOF columns"));
        assert!(err_of("t,x,x\n").contains("appears twice"));
        let mut s = good(12);
        s.push_str("0.5,NaN,1,1\n");
        assert!(
            err_of(&s).contains("d.csv:14: column `x`: NaN is not finite"),
            "{}",
            err_of(&s)
        );
        let mut s = good(12);
        s.push_str("0.5,inf,1,1\n");
        assert!(err_of(&s).contains("d.csv:14"));
        let mut s = good(12);
        s.push_str("0.05,1,1,1\n");
        assert!(err_of(&s).contains("d.csv:14: time 0.05 s does not increase"));
        let mut s = good(12);
        s.push_str("0.5,1,1\n");
        assert!(err_of(&s).contains("d.csv:14: ragged row: 3 fields"));
        let mut s = good(12);
        s.push_str("0.5,1,1,1,1\n");
        assert!(err_of(&s).contains("ragged row: 5 fields"));
        let mut s = good(12);
        s.push_str("0.5,1,abc,1\n");
        assert!(err_of(&s).contains("d.csv:14: column `y`: `abc` is not a number"));
        assert!(err_of(&good(3)).contains("too few rows: 3"));
        let e = Demonstration::from_csv_bytes("d.csv", b"t,x\n\xff\xfe").unwrap_err();
        assert!(e.to_string().contains("d.csv:2: not UTF-8"));
    }

    #[test]
    fn dof_mismatch_between_files_is_an_error_naming_both() {
        let a = Demonstration::from_csv_bytes("a.csv", good(12).as_bytes()).unwrap();
        let b = Demonstration::from_csv_bytes(
            "b.csv",
            good(12).replacen("t,x,y,z", "t,x,z,y", 1).as_bytes(),
        )
        .unwrap();
        let e = check_consistent(&[a, b]).unwrap_err().to_string();
        assert!(e.contains("b.csv") && e.contains("a.csv"), "{e}");
        assert!(check_consistent(&[]).is_err());
    }

    #[test]
    fn a_huge_field_is_refused_without_being_echoed() {
        let big = "1".repeat(100 << 20);
        let csv = format!("t,x\n0,{big}\n");
        let e = err_of(&csv);
        assert!(
            e.contains("longer than a number may be"),
            "{}",
            truncated(&e)
        );
        assert!(e.len() < 300, "error of {} bytes", e.len());
        let e = err_of(&format!("t,{}\n0,1\n", "x".repeat(10_000)));
        assert!(
            e.contains("header column 2") && e.len() < 300,
            "{}",
            truncated(&e)
        );
    }

    #[test]
    fn a_file_that_is_too_large_or_not_regular_is_refused_before_reading() {
        let dir = std::env::temp_dir().join(format!("reprise-demo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = Demonstration::from_csv_path(&dir).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let big = dir.join("big.csv");
        let f = std::fs::File::create(&big).unwrap();
        f.set_len(MAX_CSV_BYTES + 1).unwrap();
        let e = Demonstration::from_csv_path(&big).unwrap_err().to_string();
        assert!(e.contains("more than a demonstration may have"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let e = Demonstration::from_csv_path("/nonexistent/take.csv").unwrap_err();
        assert!(e.to_string().contains("/nonexistent/take.csv"));
    }
}
