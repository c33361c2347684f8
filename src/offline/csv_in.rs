//! Traverses from CSV, as field crews keep them in spreadsheets (API.md
//! "Traverses"): one traverse (`station,time,lat,lon`, for
//! `POST .../traverses` with `Content-Type: text/csv`) or a whole survey
//! (`traverse,direction,origin,station,time,lat,lon`, for `isnet post
//! SURVEY.csv`).
//!
//! Read with the `csv` crate the way a spreadsheet writes: a UTF-8 byte
//! order mark is dropped, CRLF or LF line ends, quoted fields (which may hold
//! commas), header names matched without regard to case or surrounding
//! blanks, columns in any order, extra columns ignored, blank rows (all
//! fields empty, as spreadsheets leave at the end) skipped, and blanks around
//! values trimmed. Anything else that does not read fails with the line and
//! column it is on; what reads goes to the same validation as JSON.

use crate::core::{
    model::{Direction, Origin},
    survey::{PointInput, TraverseInput},
};
use thiserror::Error;

/// The columns of a single traverse.
pub const TRAVERSE_COLUMNS: [&str; 4] = ["station", "time", "lat", "lon"];

/// The columns of a whole survey; `direction` and `origin` may be empty.
pub const SURVEY_COLUMNS: [&str; 7] = [
    "traverse",
    "direction",
    "origin",
    "station",
    "time",
    "lat",
    "lon",
];

/// Why a CSV body does not read. Lines and columns count from 1, as a
/// spreadsheet numbers them.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CsvError {
    /// Nothing but blanks (or a byte order mark).
    #[error("line 1: the CSV is empty; it needs a header line {expected}")]
    Empty {
        /// The header expected.
        expected: String,
    },
    /// The header lacks a column.
    #[error("line 1: the header has no `{column}` column (it needs {expected})")]
    MissingColumn {
        /// The missing column.
        column: &'static str,
        /// The header expected.
        expected: String,
    },
    /// The header names a column twice.
    #[error("line 1, column {column}: `{name}` appears twice in the header")]
    DuplicateColumn {
        /// The column of the second one.
        column: usize,
        /// Its name.
        name: String,
    },
    /// The text does not read as CSV (bad UTF-8, a quote left open).
    #[error("line {line}: {reason}")]
    Malformed {
        /// Where.
        line: u64,
        /// What the reader says.
        reason: String,
    },
    /// A field does not hold what its column needs.
    #[error("line {line}, column {column} (`{name}`): {reason}")]
    BadValue {
        /// Line of the record.
        line: u64,
        /// Column of the field.
        column: usize,
        /// The column's name.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
}

impl CsvError {
    /// The line the error is on.
    pub fn line(&self) -> u64 {
        match self {
            Self::Empty { .. } | Self::MissingColumn { .. } | Self::DuplicateColumn { .. } => 1,
            Self::Malformed { line, .. } | Self::BadValue { line, .. } => *line,
        }
    }

    /// The column the error is in, if it is in one.
    pub fn column(&self) -> Option<usize> {
        match self {
            Self::DuplicateColumn { column, .. } | Self::BadValue { column, .. } => Some(*column),
            _ => None,
        }
    }
}

/// A data row: its line and the fields of the wanted columns, in the
/// order the columns were asked for.
struct Row {
    line: u64,
    fields: Vec<String>,
}

/// The line a record starts on, counted from the bytes: after a CRLF the
/// `csv` reader's own count starts the next record on the line before (its
/// offset points at the `\n`), so this skips line ends first.
struct LineCounter<'a> {
    bytes: &'a [u8],
    at: usize,
    line: u64,
}

impl<'a> LineCounter<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            at: 0,
            line: 1,
        }
    }

    /// The line of the first character at or after byte `offset` that is
    /// not a line end; offsets must not decrease.
    fn line_at(&mut self, offset: usize) -> u64 {
        let mut start = offset.min(self.bytes.len());
        while start < self.bytes.len() && matches!(self.bytes[start], b'\r' | b'\n') {
            start += 1;
        }
        let from = self.at.min(start);
        self.line += self.bytes[from..start]
            .iter()
            .filter(|&&b| b == b'\n')
            .count() as u64;
        self.at = start;
        self.line
    }
}

fn expected(columns: &[&str]) -> String {
    format!("`{}`", columns.join(","))
}

/// Reads `bytes` as a table with (at least) `columns`, skipping blank rows:
/// the rows, and the file column (0-based) of each wanted column.
fn read_rows(bytes: &[u8], columns: &[&'static str]) -> Result<(Vec<Row>, Vec<usize>), CsvError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let malformed = |e: csv::Error| CsvError::Malformed {
        line: e
            .position()
            .map_or(1, |p| LineCounter::new(bytes).line_at(p.byte() as usize)),
        reason: match e.kind() {
            csv::ErrorKind::Utf8 { .. } => "the text is not UTF-8".into(),
            _ => e.to_string(),
        },
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let header = reader.headers().map_err(malformed)?.clone();
    if header.iter().all(str::is_empty) {
        return Err(CsvError::Empty {
            expected: expected(columns),
        });
    }
    let names: Vec<String> = header.iter().map(str::to_ascii_lowercase).collect();
    for (k, name) in names.iter().enumerate() {
        if !name.is_empty() && names[..k].contains(name) {
            return Err(CsvError::DuplicateColumn {
                column: k + 1,
                name: header[k].to_string(),
            });
        }
    }
    let index: Vec<usize> = columns
        .iter()
        .map(|&c| {
            names
                .iter()
                .position(|n| n == c)
                .ok_or(CsvError::MissingColumn {
                    column: c,
                    expected: expected(columns),
                })
        })
        .collect::<Result<_, _>>()?;
    let mut rows = Vec::new();
    let mut lines = LineCounter::new(bytes);
    for record in reader.records() {
        let record = record.map_err(malformed)?;
        if record.iter().all(str::is_empty) {
            continue;
        }
        let line = lines.line_at(record.position().map_or(0, |p| p.byte() as usize));
        let fields = index
            .iter()
            .map(|&i| record.get(i).unwrap_or("").to_string())
            .collect();
        rows.push(Row { line, fields });
    }
    Ok((rows, index))
}

fn bad(row: &Row, column: usize, name: &'static str, reason: String) -> CsvError {
    CsvError::BadValue {
        line: row.line,
        column: column + 1,
        name,
        reason,
    }
}

/// The field of `row` under wanted column `k` (named `name`, at file column
/// `at`), non-empty.
fn text(row: &Row, k: usize, at: usize, name: &'static str) -> Result<String, CsvError> {
    let v = &row.fields[k];
    if v.is_empty() {
        return Err(bad(row, at, name, "the field is empty".into()));
    }
    Ok(v.clone())
}

fn number(row: &Row, k: usize, at: usize, name: &'static str) -> Result<f64, CsvError> {
    let v = text(row, k, at, name)?;
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(bad(
            row,
            at,
            name,
            format!("`{v}` is not a decimal number (degrees, with a point as the decimal mark)"),
        )),
    }
}

/// `NS` or `EW`, in any case.
pub fn parse_direction(text: &str) -> Option<Direction> {
    match text.to_ascii_uppercase().as_str() {
        "NS" => Some(Direction::NS),
        "EW" => Some(Direction::EW),
        _ => None,
    }
}

/// `control` or `smoothed`, in any case.
pub fn parse_origin(text: &str) -> Option<Origin> {
    match text.to_ascii_lowercase().as_str() {
        "control" => Some(Origin::Control),
        "smoothed" => Some(Origin::Smoothed),
        _ => None,
    }
}

/// The points of a row whose wanted columns `first..first + 4` are
/// station, time, lat, lon; `columns` maps them to file columns.
fn point(row: &Row, first: usize, columns: &[usize]) -> Result<PointInput, CsvError> {
    Ok(PointInput {
        station: text(row, first, columns[first], "station")?,
        time: text(row, first + 1, columns[first + 1], "time")?,
        lat: number(row, first + 2, columns[first + 2], "lat")?,
        lon: number(row, first + 3, columns[first + 3], "lon")?,
    })
}

/// One traverse's points from CSV (`station,time,lat,lon`), with the line
/// of each point.
pub fn parse_points(bytes: &[u8]) -> Result<(Vec<PointInput>, Vec<u64>), CsvError> {
    let (rows, columns) = read_rows(bytes, &TRAVERSE_COLUMNS)?;
    let points = rows
        .iter()
        .map(|r| point(r, 0, &columns))
        .collect::<Result<_, _>>()?;
    Ok((points, rows.iter().map(|r| r.line).collect()))
}

/// A traverse of a survey CSV with the lines its points are on.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyTraverse {
    /// The traverse as it will be posted.
    pub traverse: TraverseInput,
    /// The line of each point, for messages about them.
    pub lines: Vec<u64>,
}

/// A whole survey from CSV (`traverse,direction,origin,station,time,lat,lon`):
/// the traverses in the order they first appear, each with its points in
/// the order of their rows. `direction` and `origin` may be empty; where
/// given they must agree on every row of a traverse.
pub fn parse_survey(bytes: &[u8]) -> Result<Vec<SurveyTraverse>, CsvError> {
    let (rows, columns) = read_rows(bytes, &SURVEY_COLUMNS)?;
    let mut out: Vec<SurveyTraverse> = Vec::new();
    let mut index = std::collections::HashMap::new();
    for row in &rows {
        let id = text(row, 0, columns[0], "traverse")?;
        let direction = match row.fields[1].as_str() {
            "" => None,
            d => Some(parse_direction(d).ok_or_else(|| {
                bad(
                    row,
                    columns[1],
                    "direction",
                    format!("`{d}` is neither NS nor EW"),
                )
            })?),
        };
        let origin = match row.fields[2].as_str() {
            "" => None,
            o => Some(parse_origin(o).ok_or_else(|| {
                bad(
                    row,
                    columns[2],
                    "origin",
                    format!("`{o}` is neither control nor smoothed"),
                )
            })?),
        };
        let p = point(row, 3, &columns)?;
        let k = *index.entry(id.clone()).or_insert_with(|| {
            out.push(SurveyTraverse {
                traverse: TraverseInput {
                    id: id.clone(),
                    direction: None,
                    origin: None,
                    points: Vec::new(),
                },
                lines: Vec::new(),
            });
            out.len() - 1
        });
        let t = &mut out[k].traverse;
        if let Some(d) = direction {
            match t.direction {
                Some(seen) if seen != d => {
                    return Err(bad(
                        row,
                        columns[1],
                        "direction",
                        format!("traverse {id} is {seen:?} on an earlier line"),
                    ));
                }
                _ => t.direction = Some(d),
            }
        }
        if let Some(o) = origin {
            match t.origin {
                Some(seen) if seen != o => {
                    return Err(bad(
                        row,
                        columns[2],
                        "origin",
                        format!("traverse {id} has origin {seen:?} on an earlier line"),
                    ));
                }
                _ => t.origin = Some(o),
            }
        }
        t.points.push(p);
        out[k].lines.push(row.line);
    }
    Ok(out)
}

/// The point a validation message is about: the engine names points by
/// their index (`point 3: time ... does not come after ...`), which a CSV
/// maps to a line.
pub fn point_index(message: &str) -> Option<usize> {
    let (_, rest) = message.split_once("point ")?;
    let (n, _) = rest.split_once(':')?;
    n.parse().ok()
}

/// A traverse as CSV (`station,time,lat,lon`), floats in their shortest
/// round-trip form: what a crew would post, and what the tests post.
pub fn traverse_csv(points: &[PointInput]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    for p in points {
        w.serialize(p).expect("writing to memory");
    }
    String::from_utf8(w.into_inner().expect("writing to memory")).expect("UTF-8 fields")
}

/// A whole survey as CSV (`traverse,direction,origin,station,time,lat,lon`).
pub fn survey_csv(traverses: &[TraverseInput]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(SURVEY_COLUMNS).expect("writing to memory");
    let word = |v: serde_json::Value| v.as_str().unwrap_or_default().to_string();
    for t in traverses {
        let direction = t
            .direction
            .map(|d| word(serde_json::to_value(d).unwrap_or_default()))
            .unwrap_or_default();
        let origin = t
            .origin
            .map(|o| word(serde_json::to_value(o).unwrap_or_default()))
            .unwrap_or_default();
        for p in &t.points {
            // Rust's `Display` of a double is its shortest round-trip form.
            w.write_record([
                t.id.as_str(),
                &direction,
                &origin,
                &p.station,
                &p.time,
                &p.lat.to_string(),
                &p.lon.to_string(),
            ])
            .expect("writing to memory");
        }
    }
    String::from_utf8(w.into_inner().expect("writing to memory")).expect("UTF-8 fields")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spreadsheet_export_reads() {
        let text = "\u{feff}Lon, Station ,TIME,lat,note\r\n\
                    -98.5,A1,1980-06-10T14:00:00Z,49.25,\"first, by the road\"\r\n\
                    \"-98.25\",A2,1980-06-10T14:10:00Z, 49.5 ,\r\n\
                    ,,,,\r\n";
        let (points, lines) = parse_points(text.as_bytes()).unwrap();
        assert_eq!(lines, [2, 3]);
        assert_eq!(points[1].station, "A2");
        assert_eq!((points[1].lat, points[1].lon), (49.5, -98.25));
    }

    #[test]
    fn errors_name_the_line_and_column() {
        let e = parse_points(b"station,time,lat\nA,1980-06-10T14:00:00Z,49\n").unwrap_err();
        assert_eq!(
            e,
            CsvError::MissingColumn {
                column: "lon",
                expected: "`station,time,lat,lon`".into()
            }
        );
        let e = parse_points(b"station,time,lat,lon\nA,t,49,-98\nB,t,\"49,5\",-98\n").unwrap_err();
        assert_eq!((e.line(), e.column()), (3, Some(3)));
        assert!(e.to_string().contains("`49,5`"), "{e}");
        let e = parse_points(b"time,lat,station,lon\nt,49,B,\n").unwrap_err();
        assert_eq!((e.line(), e.column()), (2, Some(4)));
        assert!(matches!(
            parse_points(b"").unwrap_err(),
            CsvError::Empty { .. }
        ));
        assert!(matches!(
            parse_points(b"\xEF\xBB\xBF\r\n").unwrap_err(),
            CsvError::Empty { .. }
        ));
        let e = parse_points(b"station,time,lat,lon\nA,t,nan,-98\n").unwrap_err();
        assert_eq!(e.column(), Some(3));
    }

    #[test]
    fn a_survey_groups_rows_by_traverse_in_order_of_first_appearance() {
        let text = "traverse,direction,origin,station,time,lat,lon\n\
                    T2,,,A,1980-06-10T14:00:00Z,49,-98\n\
                    T1,ew,control,B,1980-06-10T14:00:00Z,49,-98\n\
                    T2,NS,,C,1980-06-10T14:10:00Z,49.1,-98\n\
                    T1,,,D,1980-06-10T14:10:00Z,49,-97.9\n";
        let s = parse_survey(text.as_bytes()).unwrap();
        let ids: Vec<&str> = s.iter().map(|t| t.traverse.id.as_str()).collect();
        assert_eq!(ids, ["T2", "T1"]);
        assert_eq!(s[0].traverse.direction, Some(Direction::NS));
        assert_eq!(s[0].traverse.origin, None);
        assert_eq!(s[1].traverse.direction, Some(Direction::EW));
        assert_eq!(s[1].traverse.origin, Some(Origin::Control));
        assert_eq!(s[1].lines, [3, 5]);
        let conflicting = format!("{text}T1,NS,,E,1980-06-10T14:20:00Z,49,-97.8\n");
        let e = parse_survey(conflicting.as_bytes()).unwrap_err();
        assert_eq!((e.line(), e.column()), (6, Some(2)));
    }

    #[test]
    fn written_csv_reads_back_to_the_same_traverses() {
        let text = "traverse,direction,origin,station,time,lat,lon\n\
                    T1,EW,smoothed,B,1980-06-10T14:00:00Z,49.000000123456789,-98.1\n\
                    T1,,,D,1980-06-10T14:10:00Z,49,-97.9\n";
        let s = parse_survey(text.as_bytes()).unwrap();
        let t: Vec<TraverseInput> = s.iter().map(|t| t.traverse.clone()).collect();
        let again = parse_survey(survey_csv(&t).as_bytes()).unwrap();
        assert_eq!(again, s);
        let (points, _) = parse_points(traverse_csv(&t[0].points).as_bytes()).unwrap();
        assert_eq!(points, t[0].points);
    }
}
