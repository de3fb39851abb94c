//! The curve of a run: the complex's counts after each observation the
//! server stored, with the requests, bytes, Betti numbers and sim ticks
//! beside them. The server serves it (`GET /complex/curve`, as JSON or CSV),
//! `lcx up` writes it as `curve.csv`, and `lcx bench` reads those files back
//! by column name with [`Curve::from_csv`].

use serde::{Deserialize, Serialize};

/// `GET /complex/curve`: counts after each observation.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Curve {
    /// Number of observations (the x-axis runs 1..=observations).
    pub observations: u64,
    /// `counts[i]` = [c0, c1, c2] after observation `i + 1`.
    pub counts: Vec<[u64; 3]>,
    /// `requests[i]` = observation requests the server had received when
    /// observation `i + 1` was committed (resends and batches included).
    #[serde(default)]
    pub requests: Vec<u64>,
    /// `bytes[i]` = request body bytes received by then.
    #[serde(default)]
    pub bytes: Vec<u64>,
    /// `b0[i]` = connected pieces of the complex after observation `i + 1`
    /// (empty from a server that keeps no Betti numbers).
    #[serde(default)]
    pub b0: Vec<u64>,
    /// `b1[i]` = its holes (independent 1-cycles not filled by triangles).
    #[serde(default)]
    pub b1: Vec<u64>,
    /// `ticks[i]` = the sim tick observation `i + 1` was made at, as its
    /// sender reported it (`null` where it did not).
    #[serde(default)]
    pub ticks: Vec<Option<u64>>,
}

/// The columns of the CSV form, in the order [`Curve::to_csv`] writes them.
pub const CSV_COLUMNS: [&str; 9] = [
    "observation",
    "c0",
    "c1",
    "c2",
    "requests",
    "bytes",
    "b0",
    "b1",
    "tick",
];

/// Why a text is not a curve in the CSV form.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CurveCsvError {
    #[error("no header line")]
    NoHeader,
    #[error("the header has no `{0}` column")]
    MissingColumn(&'static str),
    #[error("line {line}: {cells} cells where the header has {columns}")]
    Width {
        line: usize,
        cells: usize,
        columns: usize,
    },
    #[error("line {line}: `{value}` in column `{column}` is not a count")]
    NotACount {
        line: usize,
        column: &'static str,
        value: String,
    },
    #[error("line {line}: observation {found} where {expected} comes next")]
    OutOfOrder {
        line: usize,
        found: u64,
        expected: u64,
    },
    #[error("line {line}: column `{column}` is empty after rows that have it")]
    Gap { line: usize, column: &'static str },
}

impl Curve {
    /// The header line of [`Curve::to_csv`].
    pub const CSV_HEADER: &'static str = "observation,c0,c1,c2,requests,bytes,b0,b1,tick";

    /// The curve as CSV: [`Curve::CSV_HEADER`], then one row per
    /// observation. A missing requests or bytes value is 0; a missing b0,
    /// b1 (a server without homology) or tick (not reported) is an empty
    /// cell. The server's `?format=csv` and `lcx up`'s `curve.csv` both
    /// write this.
    pub fn to_csv(&self) -> String {
        use std::fmt::Write as _;
        let mut out = String::with_capacity(32 * (self.counts.len() + 1));
        out.push_str(Self::CSV_HEADER);
        out.push('\n');
        let cell = |v: Option<&u64>| v.map(u64::to_string).unwrap_or_default();
        for (i, c) in self.counts.iter().enumerate() {
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{},{},{}",
                i + 1,
                c[0],
                c[1],
                c[2],
                self.requests.get(i).copied().unwrap_or(0),
                self.bytes.get(i).copied().unwrap_or(0),
                cell(self.b0.get(i)),
                cell(self.b1.get(i)),
                cell(self.ticks.get(i).and_then(Option::as_ref))
            );
        }
        out
    }

    /// Reads the CSV form back, by column name: lines starting with `#`
    /// are comments, the first other line is the header, and every row
    /// after it is observation 1, 2, ... in turn. `c0`, `c1` and `c2` are
    /// required; a missing `requests` or `bytes` column reads as empty, and
    /// so do `b0` and `b1` when their cells are empty (a server without
    /// homology). Columns the header names beyond [`CSV_COLUMNS`] are
    /// ignored.
    pub fn from_csv(text: &str) -> Result<Self, CurveCsvError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
            .filter(|(_, l)| !l.starts_with('#') && !l.is_empty());
        let (_, header) = lines.next().ok_or(CurveCsvError::NoHeader)?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let index = |name: &str| names.iter().position(|n| *n == name);
        let columns = Columns {
            width: names.len(),
            at: CSV_COLUMNS.map(index),
        };
        for required in ["c0", "c1", "c2"] {
            if index(required).is_none() {
                return Err(CurveCsvError::MissingColumn(required));
            }
        }
        let mut curve = Curve::default();
        let mut b_ended = [false; 2];
        for (line, text) in lines {
            let row = columns.parse_row(line, text)?;
            let expected = curve.counts.len() as u64 + 1;
            if let Some(found) = row[0].filter(|&o| o != expected) {
                return Err(CurveCsvError::OutOfOrder {
                    line,
                    found,
                    expected,
                });
            }
            curve.counts.push([
                row[1].unwrap_or(0),
                row[2].unwrap_or(0),
                row[3].unwrap_or(0),
            ]);
            curve.requests.extend(row[4]);
            curve.bytes.extend(row[5]);
            for (k, (column, ended)) in [&mut curve.b0, &mut curve.b1]
                .into_iter()
                .zip(&mut b_ended)
                .enumerate()
            {
                match row[6 + k] {
                    Some(_) if *ended => {
                        return Err(CurveCsvError::Gap {
                            line,
                            column: CSV_COLUMNS[6 + k],
                        });
                    }
                    Some(v) => column.push(v),
                    None => *ended = true,
                }
            }
            curve.ticks.push(row[8]);
        }
        curve.observations = curve.counts.len() as u64;
        Ok(curve)
    }

    /// The first `n` observations (all of them when there are fewer): what
    /// a run reports at its target, whatever arrived after it.
    pub fn truncated(&self, n: u64) -> Curve {
        fn cut<T: Clone>(v: &[T], n: u64) -> Vec<T> {
            v[..v.len().min(n as usize)].to_vec()
        }
        Curve {
            observations: self.observations.min(n),
            counts: cut(&self.counts, n),
            requests: cut(&self.requests, n),
            bytes: cut(&self.bytes, n),
            b0: cut(&self.b0, n),
            b1: cut(&self.b1, n),
            ticks: cut(&self.ticks, n),
        }
    }

    /// The counts after observation `n` (after the last one when fewer
    /// arrived; zeros for an empty curve).
    pub fn counts_at(&self, n: u64) -> [u64; 3] {
        let i = (n as usize).min(self.counts.len());
        i.checked_sub(1).map_or([0; 3], |i| self.counts[i])
    }

    /// The tick observation `n` was made at (the last one's when fewer
    /// arrived; `None` when unknown).
    pub fn tick_at(&self, n: u64) -> Option<u64> {
        let i = (n as usize).min(self.ticks.len()).checked_sub(1)?;
        self.ticks[i]
    }
}

/// Where each of [`CSV_COLUMNS`] sits in a file's rows.
struct Columns {
    width: usize,
    at: [Option<usize>; 9],
}

impl Columns {
    /// One row's values in the order of [`CSV_COLUMNS`]; `None` for an
    /// empty cell or a column the file lacks.
    fn parse_row(&self, line: usize, text: &str) -> Result<[Option<u64>; 9], CurveCsvError> {
        let cells: Vec<&str> = text.split(',').map(str::trim).collect();
        if cells.len() != self.width {
            return Err(CurveCsvError::Width {
                line,
                cells: cells.len(),
                columns: self.width,
            });
        }
        let mut row = [None; 9];
        for (k, slot) in row.iter_mut().enumerate() {
            let Some(cell) = self.at[k].map(|i| cells[i]).filter(|c| !c.is_empty()) else {
                continue;
            };
            *slot = Some(cell.parse().map_err(|_| CurveCsvError::NotACount {
                line,
                column: CSV_COLUMNS[k],
                value: cell.to_owned(),
            })?);
        }
        Ok(row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Curve {
        Curve {
            observations: 3,
            counts: vec![[3, 3, 1], [5, 8, 3], [6, 10, 4]],
            requests: vec![1, 2, 2],
            bytes: vec![80, 170, 170],
            b0: vec![1, 1, 2],
            b1: vec![0, 1, 1],
            ticks: vec![Some(4), None, Some(9)],
        }
    }

    #[test]
    fn the_header_names_the_columns_in_order() {
        assert_eq!(Curve::CSV_HEADER, CSV_COLUMNS.join(","));
    }

    #[test]
    fn the_csv_reads_back_to_the_same_curve() {
        let curve = sample();
        let text = format!(
            "# lcx curve: drive=unity encoder=gridsensor\n{}",
            curve.to_csv()
        );
        assert_eq!(Curve::from_csv(&text), Ok(curve));
    }

    #[test]
    fn columns_are_found_by_name_in_any_order() {
        let text = "tick,c2,c1,c0,observation\n7,1,3,3,1\n,2,5,4,2\n";
        let curve = Curve::from_csv(text).unwrap();
        assert_eq!(curve.counts, vec![[3, 3, 1], [4, 5, 2]]);
        assert_eq!(curve.ticks, vec![Some(7), None]);
        assert!(curve.b0.is_empty() && curve.requests.is_empty());
        assert_eq!(curve.observations, 2);
    }

    #[test]
    fn a_curve_without_homology_has_no_betti_columns() {
        let mut curve = sample();
        curve.b0.clear();
        curve.b1.clear();
        assert_eq!(Curve::from_csv(&curve.to_csv()), Ok(curve));
    }

    #[test]
    fn malformed_files_are_refused_with_the_line() {
        use CurveCsvError::*;
        assert_eq!(Curve::from_csv("# only a comment\n"), Err(NoHeader));
        assert_eq!(
            Curve::from_csv("observation,c0,c1\n1,2,3\n"),
            Err(MissingColumn("c2"))
        );
        let head = Curve::CSV_HEADER;
        assert!(matches!(
            Curve::from_csv(&format!("{head}\n1,2,3\n")),
            Err(Width { line: 2, .. })
        ));
        assert!(matches!(
            Curve::from_csv(&format!("{head}\n1,x,0,0,0,0,,,\n")),
            Err(NotACount {
                line: 2,
                column: "c0",
                ..
            })
        ));
        assert!(matches!(
            Curve::from_csv(&format!("{head}\n2,1,0,0,0,0,,,\n")),
            Err(OutOfOrder {
                found: 2,
                expected: 1,
                ..
            })
        ));
        assert!(matches!(
            Curve::from_csv(&format!("{head}\n1,1,0,0,0,0,,,\n2,1,0,0,0,0,1,0,\n")),
            Err(Gap {
                line: 3,
                column: "b0"
            })
        ));
    }

    #[test]
    fn truncation_and_lookups_stop_at_the_last_observation() {
        let curve = sample();
        let cut = curve.truncated(2);
        assert_eq!(cut.observations, 2);
        assert_eq!(cut.counts, curve.counts[..2]);
        assert_eq!(cut.ticks, vec![Some(4), None]);
        assert_eq!(curve.truncated(10), curve);
        assert_eq!(curve.counts_at(2), [5, 8, 3]);
        assert_eq!(curve.counts_at(99), [6, 10, 4]);
        assert_eq!(Curve::default().counts_at(5), [0; 3]);
        assert_eq!(curve.tick_at(1), Some(4));
        assert_eq!(curve.tick_at(2), None);
        assert_eq!(curve.tick_at(50), Some(9));
        assert_eq!(Curve::default().tick_at(1), None);
    }
}
