//! A minimal CSV reader for model input: a header row, comma-separated
//! fields, optional double quotes (`"a,b"`, `""` for a literal quote inside
//! quotes). Fields are kept as trimmed text; the design builder decides
//! which columns are numbers.
//!
//! Limits: no newlines inside quoted fields, no other separators, no
//! comment lines. Blank lines are skipped.

use super::error::LmmError;

/// Columns of text, all of the same length, in header order.
#[derive(Debug, Clone, PartialEq)]
pub struct DataFrame {
    names: Vec<String>,
    columns: Vec<Vec<String>>,
}

impl DataFrame {
    /// Builds a frame from named columns; every column must have the same
    /// length and names must be unique.
    pub fn from_columns(columns: Vec<(String, Vec<String>)>) -> Result<Self, LmmError> {
        let n = columns.first().map(|c| c.1.len()).unwrap_or(0);
        let mut names = Vec::with_capacity(columns.len());
        let mut data = Vec::with_capacity(columns.len());
        for (name, values) in columns {
            if names.contains(&name) {
                return Err(LmmError::Csv {
                    line: 1,
                    reason: format!("duplicate column {name:?}"),
                });
            }
            if values.len() != n {
                return Err(LmmError::Csv {
                    line: 1,
                    reason: format!("column {name:?} has {} values, expected {n}", values.len()),
                });
            }
            names.push(name);
            data.push(values);
        }
        Ok(DataFrame {
            names,
            columns: data,
        })
    }

    /// Column names in header order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Number of data rows.
    pub fn n_rows(&self) -> usize {
        self.columns.first().map(Vec::len).unwrap_or(0)
    }

    /// The values of a column, or None if there is no such column.
    pub fn column(&self, name: &str) -> Option<&[String]> {
        self.names
            .iter()
            .position(|n| n == name)
            .and_then(|i| self.columns.get(i))
            .map(Vec::as_slice)
    }

    /// The column, or [`LmmError::UnknownColumn`].
    pub fn require(&self, name: &str) -> Result<&[String], LmmError> {
        self.column(name).ok_or_else(|| LmmError::UnknownColumn {
            name: name.to_string(),
            available: self.names.clone(),
        })
    }
}

/// Splits one CSV line into trimmed fields.
fn split_line(line: &str, line_number: usize) -> Result<Vec<String>, LmmError> {
    let mut fields = Vec::new();
    let mut field = String::new();
    let mut chars = line.chars().peekable();
    let mut in_quotes = false;
    let mut was_quoted = false;
    while let Some(c) = chars.next() {
        if in_quotes {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    field.push('"');
                    chars.next();
                } else {
                    in_quotes = false;
                }
            } else {
                field.push(c);
            }
        } else if c == '"' {
            if !field.trim().is_empty() || was_quoted {
                return Err(LmmError::Csv {
                    line: line_number,
                    reason: "quote in the middle of an unquoted field".into(),
                });
            }
            field.clear();
            in_quotes = true;
            was_quoted = true;
        } else if c == ',' {
            fields.push(if was_quoted {
                std::mem::take(&mut field)
            } else {
                field.trim().to_string()
            });
            field.clear();
            was_quoted = false;
        } else if was_quoted {
            if !c.is_whitespace() {
                return Err(LmmError::Csv {
                    line: line_number,
                    reason: "text after a closing quote".into(),
                });
            }
        } else {
            field.push(c);
        }
    }
    if in_quotes {
        return Err(LmmError::Csv {
            line: line_number,
            reason: "unterminated quoted field".into(),
        });
    }
    fields.push(if was_quoted {
        field
    } else {
        field.trim().to_string()
    });
    Ok(fields)
}

/// Reads CSV text with a header row into a [`DataFrame`].
///
/// Errors name the 1-based line: an empty file, an empty or duplicate
/// column name, a row with a different number of fields than the header,
/// a malformed quote.
pub fn read_csv(text: &str) -> Result<DataFrame, LmmError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (header_index, header_line) = lines.next().ok_or(LmmError::Csv {
        line: 1,
        reason: "no header row".into(),
    })?;
    let header = split_line(header_line, header_index + 1)?;
    for (i, name) in header.iter().enumerate() {
        if name.is_empty() {
            return Err(LmmError::Csv {
                line: header_index + 1,
                reason: format!("column {} has an empty name", i + 1),
            });
        }
    }
    let mut columns: Vec<Vec<String>> = vec![Vec::new(); header.len()];
    for (index, line) in lines {
        let fields = split_line(line, index + 1)?;
        if fields.len() != header.len() {
            return Err(LmmError::Csv {
                line: index + 1,
                reason: format!("{} fields, header has {}", fields.len(), header.len()),
            });
        }
        for (column, field) in columns.iter_mut().zip(fields) {
            column.push(field);
        }
    }
    let first_line = header_index + 1;
    DataFrame::from_columns(header.into_iter().zip(columns).collect()).map_err(|e| match e {
        LmmError::Csv { reason, .. } => LmmError::Csv {
            line: first_line,
            reason,
        },
        other => other,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_quoted_fields_and_crlf() {
        let df = read_csv("a, \"b,c\" ,d\r\n1,\"x \"\"q\"\"\",  3 \r\n\r\n4,y,5\n").unwrap();
        assert_eq!(df.names(), &["a", "b,c", "d"]);
        assert_eq!(df.n_rows(), 2);
        assert_eq!(df.column("b,c").unwrap(), &["x \"q\"", "y"]);
        assert_eq!(df.column("d").unwrap(), &["3", "5"]);
        assert!(df.column("z").is_none());
    }

    #[test]
    fn malformed_csv_names_the_line() {
        assert_eq!(
            read_csv("").unwrap_err(),
            LmmError::Csv {
                line: 1,
                reason: "no header row".into()
            }
        );
        match read_csv("a,b\n1,2\n3\n") {
            Err(LmmError::Csv { line: 3, .. }) => {}
            other => panic!("{other:?}"),
        }
        match read_csv("a,a\n1,2\n") {
            Err(LmmError::Csv { line: 1, reason }) => assert!(reason.contains("duplicate")),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            read_csv("a,b\n\"1,2\n"),
            Err(LmmError::Csv { line: 2, .. })
        ));
        assert!(matches!(
            read_csv("a,\n1,2\n"),
            Err(LmmError::Csv { line: 1, .. })
        ));
        assert!(matches!(
            read_csv("a,b\n1\"x\",2\n"),
            Err(LmmError::Csv { line: 2, .. })
        ));
    }
}
