//! Source catalogues as astronomers keep them — a CSV file with named columns, or SoFiA-2's
//! plain-text catalogue — read as tables of text, rows numbered by their line in the file. This
//! module knows nothing of cubes or WCS: `handlers/catalogue.rs` places the rows through the
//! cube's WCS. A row is never dropped silently: what cannot be read is reported with its line.

/// A column: its name as written (lower case, the unit split off) and its unit (`""` when none).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Column {
    pub(crate) name: String,
    pub(crate) unit: String,
}

/// A catalogue's columns and rows (each row's fields in the columns' order, its line 1-based).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Table {
    pub(crate) format: &'static str,
    pub(crate) columns: Vec<Column>,
    pub(crate) rows: Vec<(usize, Vec<String>)>,
    /// The text had rows past the [`MAX_ROWS`] kept.
    pub(crate) more_rows: bool,
}

/// The most rows read from one catalogue: the first ones are kept, and the reply says so.
pub(crate) const MAX_ROWS: usize = 100_000;

/// Reads `text` as SoFiA-2's text catalogue when it says so on its first line ("# SoFiA"), else as
/// CSV with a header row (`#` lines before it are comments). A unit may follow a CSV column's
/// name in brackets or parentheses: `freq [GHz]`, `v_rad (km/s)`.
pub(crate) fn parse(text: &str) -> Result<Table, String> {
    let first = text.lines().map(str::trim).find(|line| !line.is_empty()).unwrap_or("");
    let mut table = if first.starts_with("# SoFiA") { sofia(text)? } else { csv_table(text)? };
    // Each reader stops one row past the most kept, to know there were more.
    if table.rows.len() > MAX_ROWS {
        table.rows.truncate(MAX_ROWS);
        table.more_rows = true;
    }
    Ok(table)
}

fn column(raw: &str) -> Column {
    let raw = raw.trim();
    for (open, close) in [('[', ']'), ('(', ')')] {
        if let (Some(start), true) = (raw.find(open), raw.ends_with(close)) {
            return Column {
                name: raw[..start].trim().to_lowercase(),
                unit: raw[start + 1..raw.len() - 1].trim().to_string(),
            };
        }
    }
    Column { name: raw.to_lowercase(), unit: String::new() }
}

fn csv_table(text: &str) -> Result<Table, String> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .comment(Some(b'#'))
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut records = reader.records();
    let header = match records.next() {
        Some(Ok(header)) => header,
        Some(Err(error)) => return Err(format!("the header row: {error}")),
        None => return Err("no header row: a CSV catalogue names its columns first".into()),
    };
    let columns: Vec<Column> = header.iter().map(column).collect();
    let mut rows = Vec::new();
    // Newlines counted so far, up to byte `counted_to` (records come in file order).
    let (mut counted_to, mut newlines) = (0usize, 0usize);
    for record in records {
        let record = record.map_err(|error| format!("{error}"))?;
        // The line from the record's byte offset, past the blank and comment lines the reader
        // skipped before it (its own line count leaves blank lines out).
        let mut start = record.position().map_or(0, |p| p.byte() as usize).min(text.len());
        while let Some(rest) = text.get(start..) {
            let end = rest.find('\n').map_or(rest.len(), |n| n + 1);
            let this = rest[..end].trim();
            if end == 0 || !(this.is_empty() || this.starts_with('#')) {
                break;
            }
            start += end;
        }
        let start = start.min(text.len()).max(counted_to);
        newlines += text.as_bytes()[counted_to..start].iter().filter(|&&b| b == b'\n').count();
        counted_to = start;
        let line = 1 + newlines;
        rows.push((line, record.iter().map(str::to_string).collect()));
        if rows.len() > MAX_ROWS {
            break;
        }
    }
    Ok(Table { format: "csv", columns, rows, more_rows: false })
}

/// Splits a SoFiA row: blank-separated fields, a double-quoted field (a source's name) whole.
fn fields(line: &str) -> Result<Vec<String>, String> {
    let mut out = Vec::new();
    let mut chars = line.trim().chars().peekable();
    while let Some(&c) = chars.peek() {
        if c.is_whitespace() {
            chars.next();
        } else if c == '"' {
            chars.next();
            let field: String = chars.by_ref().take_while(|&c| c != '"').collect();
            out.push(field);
        } else {
            let mut field = String::new();
            while let Some(&c) = chars.peek() {
                if c.is_whitespace() {
                    break;
                }
                field.push(c);
                chars.next();
            }
            out.push(field);
        }
    }
    if line.matches('"').count() % 2 == 1 {
        return Err("an unclosed quote".into());
    }
    Ok(out)
}

/// SoFiA-2's text catalogue: `#` header lines, among them the column names (the line that starts
/// with `name`) and, on the next, their units (`-` for none); then one blank-separated row per
/// source, names in double quotes.
fn sofia(text: &str) -> Result<Table, String> {
    let mut columns: Option<Vec<Column>> = None;
    let mut names_line: Option<Vec<String>> = None;
    let mut rows = Vec::new();
    for (index, line) in text.lines().enumerate() {
        let number = index + 1;
        let trimmed = line.trim();
        if let Some(comment) = trimmed.strip_prefix('#') {
            let tokens: Vec<String> = comment.split_whitespace().map(str::to_string).collect();
            if let Some(names) = names_line.take() {
                if tokens.len() != names.len() {
                    return Err(format!(
                        "line {number}: {} units for {} columns",
                        tokens.len(),
                        names.len()
                    ));
                }
                columns = Some(
                    names
                        .iter()
                        .zip(&tokens)
                        .map(|(name, unit)| Column {
                            name: name.to_lowercase(),
                            unit: if unit == "-" { String::new() } else { unit.clone() },
                        })
                        .collect(),
                );
            } else if columns.is_none() && tokens.first().is_some_and(|t| t == "name") {
                names_line = Some(tokens);
            }
            continue;
        }
        if trimmed.is_empty() {
            continue;
        }
        if columns.is_none() {
            return Err(format!("line {number}: a row before the column names and units"));
        }
        rows.push((number, fields(line).map_err(|why| format!("line {number}: {why}"))?));
        if rows.len() > MAX_ROWS {
            break;
        }
    }
    let columns = columns.ok_or("no column names and units (the '# name …' header lines)")?;
    Ok(Table { format: "sofia", columns, rows, more_rows: false })
}

/// An angle in degrees from a catalogue's field: a number in `unit` (`deg`, the default, or
/// `rad`), or sexagesimal (`12:34:56.7`, `12h34m56.7s`, `-30d12m05s`, `-30°12′05″`) in hours when
/// `hours`, else degrees.
pub(crate) fn angle(field: &str, unit: &str, hours: bool) -> Result<f64, String> {
    let field = field.trim();
    let sexagesimal = field.contains(':') || field.chars().any(|c| "hdms°′″'\"".contains(c));
    if !sexagesimal {
        let value: f64 = field.parse().map_err(|_| format!("{field:?} is not a number"))?;
        let value = match unit.to_lowercase().as_str() {
            "" | "deg" | "degree" | "degrees" => value,
            "rad" => value.to_degrees(),
            other => return Err(format!("unknown angle unit {other:?} (deg or rad)")),
        };
        return finite(value);
    }
    let negative = field.starts_with('-') || field.starts_with('−');
    let parts: Vec<f64> = field
        .trim_start_matches(['-', '+', '−'])
        .split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .filter(|part| !part.is_empty())
        .map(|part| part.parse::<f64>().map_err(|_| format!("{field:?}: {part:?} is not a number")))
        .collect::<Result<_, _>>()?;
    if parts.is_empty() || parts.len() > 3 || parts[1..].iter().any(|&p| p >= 60.0) {
        return Err(format!("{field:?} is not sexagesimal (h:m:s or d:m:s)"));
    }
    let value = parts.iter().zip([1.0, 60.0, 3600.0]).map(|(p, d)| p / d).sum::<f64>();
    let value = if negative { -value } else { value };
    finite(if hours { value * 15.0 } else { value })
}

/// A frequency in Hz or a velocity in m/s from a field in `unit` (Hz, kHz, MHz, GHz; m/s, km/s).
pub(crate) fn spectral(field: &str, unit: &str, velocity: bool) -> Result<f64, String> {
    let value: f64 =
        field.trim().parse().map_err(|_| format!("{:?} is not a number", field.trim()))?;
    let scale = match (velocity, unit.to_lowercase().replace(' ', "").as_str()) {
        (false, "" | "hz") => 1.0,
        (false, "khz") => 1e3,
        (false, "mhz") => 1e6,
        (false, "ghz") => 1e9,
        // A velocity without a unit is in km/s, as catalogues print them.
        (true, "" | "km/s" | "kms-1" | "km*s-1") => 1e3,
        (true, "m/s" | "ms-1" | "m*s-1") => 1.0,
        (false, other) => {
            return Err(format!("unknown frequency unit {other:?} (Hz, kHz, MHz, GHz)"))
        }
        (true, other) => return Err(format!("unknown velocity unit {other:?} (m/s, km/s)")),
    };
    finite(value * scale)
}

fn finite(value: f64) -> Result<f64, String> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err("not a finite number".into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_columns_carry_units_and_rows_their_lines() {
        let table = parse("# my sources\nname,RA [deg],Dec,freq (GHz)\nA,150.1,2.2,1.4195\n\n\"B, north\",150.2,2.3,1.42\n").unwrap();
        assert_eq!(table.format, "csv");
        assert_eq!(table.columns[1], Column { name: "ra".into(), unit: "deg".into() });
        assert_eq!(table.columns[3], Column { name: "freq".into(), unit: "GHz".into() });
        assert_eq!(table.rows[0].0, 3);
        assert_eq!(
            table.rows[1],
            (5, vec!["B, north".into(), "150.2".into(), "2.3".into(), "1.42".into()])
        );
    }

    #[test]
    fn sofia_catalogues_read_names_units_and_quoted_names() {
        let text = "# SoFiA source catalogue\n# Creator: SoFiA 2.5.1\n#\n#   1  2  3  4\n#   name  id  ra  freq\n#   -  -  deg  Hz\n#\n  \"SoFiA J1 +2\"  1  150.1  1.42e9\n";
        let table = parse(text).unwrap();
        assert_eq!(table.format, "sofia");
        assert_eq!(table.columns[3], Column { name: "freq".into(), unit: "Hz".into() });
        assert_eq!(table.columns[0].unit, "");
        assert_eq!(
            table.rows,
            vec![(8, vec!["SoFiA J1 +2".into(), "1".into(), "150.1".into(), "1.42e9".into()])]
        );
        assert!(parse("# SoFiA\n#  name ra\n#  - deg deg\n").unwrap_err().contains("units"));
        assert!(parse("# SoFiA\n 1 2\n").unwrap_err().contains("before the column names"));
    }

    #[test]
    fn angles_and_spectral_values_read_in_their_units() {
        assert_eq!(angle("12:00:00", "", true).unwrap(), 180.0);
        assert_eq!(angle("12h30m00s", "", true).unwrap(), 187.5);
        assert_eq!(angle("-30:30:00", "", false).unwrap(), -30.5);
        assert_eq!(angle("-00d30m00s", "", false).unwrap(), -0.5);
        assert!((angle("1", "rad", false).unwrap() - 57.29577951308232).abs() < 1e-12);
        assert!(angle("12:61:00", "", true).is_err());
        assert!(angle("nan", "", false).is_err());
        assert!(angle("3", "arcmin", false).unwrap_err().contains("unknown angle unit"));
        assert_eq!(spectral("1.42", "GHz", false).unwrap(), 1.42e9);
        assert_eq!(spectral("150", "", true).unwrap(), 1.5e5);
        assert_eq!(spectral("150", "m/s", true).unwrap(), 150.0);
        assert!(spectral("1", "furlong", true).unwrap_err().contains("unknown velocity unit"));
    }
}
