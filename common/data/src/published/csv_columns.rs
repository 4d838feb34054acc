//! Numeric columns of a CSV file, chosen by header name or by position, with errors that name
//! the file, the line and the column.

use std::path::Path;

use crate::dataset_files::{DataError, file_error};

/// Which column to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Column<'a> {
    /// The column with this header.
    Named(&'a str),
    /// The column at this position (from 0), whatever its header says.
    At(usize),
}

/// The chosen columns of a CSV file, as finite numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct NumericColumns {
    /// `values[c][r]`: chosen column `c`, data row `r`.
    pub values: Vec<Vec<f64>>,
    /// The file's header.
    pub header: Vec<String>,
}

impl NumericColumns {
    /// The file line of data row `row` (the header is line 1).
    pub fn line_of(row: usize) -> usize {
        row + 2
    }
}

/// Reads `columns` of the CSV file at `path` (one header row, then data rows of as many fields
/// as the header). Refuses a missing column, a short or long row (a truncated file), a field
/// that is not a number and a non-finite number, naming the line; a file with no data rows too.
pub fn read_numeric_columns(path: &Path, columns: &[Column<'_>]) -> Result<NumericColumns, DataError> {
    let file = common::input_file::open(path).map_err(|e| file_error(path, e))?;
    let mut reader = csv::ReaderBuilder::new().has_headers(true).from_reader(file);
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| file_error(path, e))?
        .iter()
        .map(|h| h.trim().to_owned())
        .collect();
    let indices = columns
        .iter()
        .map(|column| match *column {
            Column::Named(name) => header.iter().position(|h| h == name).ok_or_else(|| {
                file_error(
                    path,
                    format!("no column `{name}` in the header (it has: {})", header.join(",")),
                )
            }),
            Column::At(i) if i < header.len() => Ok(i),
            Column::At(i) => Err(file_error(
                path,
                format!(
                    "{} columns in the header, expected at least {}",
                    header.len(),
                    i + 1
                ),
            )),
        })
        .collect::<Result<Vec<_>, _>>()?;
    let name_of = |c: usize| match columns[c] {
        Column::Named(name) => format!("`{name}`"),
        Column::At(i) => format!("{}", i + 1),
    };
    let mut values = vec![Vec::new(); columns.len()];
    let mut record = csv::StringRecord::new();
    let mut row = 0;
    loop {
        let line = NumericColumns::line_of(row);
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                let reason = match e.kind() {
                    csv::ErrorKind::UnequalLengths {
                        len, expected_len, ..
                    } => format!(
                        "line {line}: {len} fields, the header has {expected_len} (a truncated or malformed file)"
                    ),
                    _ => format!("line {line}: {e}"),
                };
                return Err(file_error(path, reason));
            }
        }
        for (c, &i) in indices.iter().enumerate() {
            let field = record[i].trim();
            let value: f64 = field.parse().map_err(|_| {
                file_error(
                    path,
                    format!("line {line}, column {}: `{field}` is not a number", name_of(c)),
                )
            })?;
            // The readings become 32-bit floats: 1e39 is finite only in f64.
            if !(value.is_finite() && value.abs() <= f64::from(f32::MAX)) {
                return Err(file_error(
                    path,
                    format!(
                        "line {line}, column {}: {field} (expected a finite number, at most {:e} in magnitude)",
                        name_of(c),
                        f32::MAX
                    ),
                ));
            }
            values[c].push(value);
        }
        row += 1;
    }
    if row == 0 {
        return Err(file_error(path, "no data rows after the header"));
    }
    Ok(NumericColumns { values, header })
}

/// Checks that `times` (column `name` of `path`) strictly increase, naming the first line
/// where they do not.
pub fn check_increasing(path: &Path, name: &str, times: &[f64]) -> Result<(), DataError> {
    match times.windows(2).position(|pair| pair[1] <= pair[0]) {
        None => Ok(()),
        Some(i) => Err(file_error(
            path,
            format!(
                "line {}: `{name}` goes from {} to {} (expected strictly increasing timestamps)",
                NumericColumns::line_of(i + 1),
                times[i],
                times[i + 1]
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let path = std::env::temp_dir().join(format!("csv-columns-{name}-{}.csv", std::process::id()));
        std::fs::write(&path, text).unwrap();
        path
    }

    fn error(name: &str, text: &str, columns: &[Column<'_>]) -> String {
        let path = write(name, text);
        let message = read_numeric_columns(&path, columns).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(message.contains(&path.display().to_string()), "{message}");
        message
    }

    #[test]
    fn reads_columns_by_name_and_position() {
        let path = write("ok", "t, a,b\n0.0,1.5,x\n0.5,-2,y\n");
        let table = read_numeric_columns(&path, &[Column::Named("a"), Column::At(0)]).unwrap();
        assert_eq!(table.values, vec![vec![1.5, -2.0], vec![0.0, 0.5]]);
        assert_eq!(table.header, ["t", "a", "b"]);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn bad_files_name_the_line_and_the_column() {
        let named = [Column::Named("t"), Column::Named("a")];
        assert!(error("missing", "t,b\n1,2\n", &named).contains("no column `a` in the header (it has: t,b)"));
        assert!(error("short", "t,a\n1,2\n3\n", &named).contains("line 3: 1 fields, the header has 2"));
        assert!(error("text", "t,a\n1,2\n3,x\n", &named).contains("line 3, column `a`: `x` is not a number"));
        assert!(
            error("nan", "t,a\n1,NaN\n", &named)
                .contains("line 2, column `a`: NaN (expected a finite number")
        );
        // Finite in f64, infinite as the 32-bit reading it becomes.
        assert!(
            error("f32", "t,a\n1,2\n2,1e39\n", &named)
                .contains("line 3, column `a`: 1e39 (expected a finite number")
        );
        assert!(error("empty", "t,a\n", &named).contains("no data rows"));
        assert!(
            error("narrow", "t,a\n1,2\n", &[Column::At(4)])
                .contains("2 columns in the header, expected at least 5")
        );
    }

    #[test]
    fn backwards_time_is_named_by_line() {
        let path = Path::new("run.csv");
        check_increasing(path, "time", &[0.0, 0.1, 0.2]).unwrap();
        let message = check_increasing(path, "time", &[0.0, 0.1, 0.05])
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("line 4: `time` goes from 0.1 to 0.05"),
            "{message}"
        );
    }
}
