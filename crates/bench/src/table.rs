//! The benchmarks' CSV files, written by the `csv` crate from each benchmark's
//! `#[derive(Serialize)]` row type: the header is the row type's field names, quoting is
//! RFC 4180's (renderer names such as "llvmpipe (LLVM 15.0.6, 256 bits) (Gl, Cpu)" hold commas).
//! Figures keep the digits the CSVs have always had through [`fixed`] and [`scientific`].

use std::path::Path;

use anyhow::{Context, Result};
use serde::{Serialize, Serializer};

/// Writes `rows` to `path` (its folder made when missing), a header first.
pub(crate) fn write<R: Serialize>(path: &Path, rows: impl IntoIterator<Item = R>) -> Result<()> {
    if let Some(folder) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(folder)
            .with_context(|| format!("creating {}", folder.display()))?;
    }
    let file =
        std::fs::File::create(path).with_context(|| format!("writing {}", path.display()))?;
    let mut writer = csv::Writer::from_writer(file);
    for row in rows {
        writer.serialize(row).with_context(|| format!("writing {}", path.display()))?;
    }
    writer.flush().with_context(|| format!("writing {}", path.display()))
}

/// Appends `rows` to `path`, with a header only when the file is new.
pub(crate) fn append<R: Serialize>(path: &Path, rows: impl IntoIterator<Item = R>) -> Result<()> {
    let new = !path.exists();
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    let mut writer = csv::WriterBuilder::new().has_headers(new).from_writer(file);
    for row in rows {
        writer.serialize(row).with_context(|| format!("writing {}", path.display()))?;
    }
    writer.flush().with_context(|| format!("writing {}", path.display()))
}

/// A figure with `DIGITS` decimals (`{:.DIGITS$}`).
pub(crate) fn fixed<const DIGITS: usize, S: Serializer>(
    value: &f64,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serializer.collect_str(&format_args!("{:.*}", DIGITS, value))
}

/// An optional figure with `DIGITS` decimals, or an empty field.
pub(crate) fn fixed_or_empty<const DIGITS: usize, S: Serializer>(
    value: &Option<f64>,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    match value {
        Some(value) => fixed::<DIGITS, S>(value, serializer),
        None => serializer.serialize_str(""),
    }
}

/// An optional value as `Display` writes it, or an empty field.
pub(crate) fn shown_or_empty<T: std::fmt::Display, S: Serializer>(
    value: &Option<T>,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    match value {
        Some(value) => serializer.collect_str(value),
        None => serializer.serialize_str(""),
    }
}

/// A figure in scientific notation with `DIGITS` decimals (`{:.DIGITS$e}`).
pub(crate) fn scientific<const DIGITS: usize, S: Serializer>(
    value: &f64,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serializer.collect_str(&format_args!("{:.*e}", DIGITS, value))
}

/// A value as `Display` writes it (`16`, not `16.0`).
pub(crate) fn shown<T: std::fmt::Display, S: Serializer>(
    value: &T,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serializer.collect_str(value)
}

#[cfg(test)]
mod tests {
    use serde::Serialize;

    #[derive(Serialize)]
    struct Row<'a> {
        name: &'a str,
        #[serde(serialize_with = "super::fixed::<2, _>")]
        ms: f64,
        #[serde(serialize_with = "super::scientific::<3, _>")]
        error: f64,
        #[serde(serialize_with = "super::shown")]
        parameter: f64,
        target: Option<u64>,
    }

    #[test]
    fn a_csv_is_its_header_then_a_row_each_quoted_where_needed_in_a_folder_made_for_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("new/run.csv");
        let rows = [
            Row { name: "plain", ms: 1.0, error: 0.000123456, parameter: 16.0, target: Some(5) },
            Row { name: "llvmpipe (Gl, Cpu)", ms: 2.5, error: 2.0, parameter: 0.5, target: None },
        ];
        super::write(&path, rows).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "name,ms,error,parameter,target\nplain,1.00,1.235e-4,16,5\n\"llvmpipe (Gl, Cpu)\",2.50,2.000e0,0.5,\n"
        );
    }

    #[test]
    fn appending_writes_the_header_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.csv");
        for ms in [1.0, 2.0] {
            let row = Row { name: "a", ms, error: 1.0, parameter: 1.0, target: None };
            super::append(&path, [row]).unwrap();
        }
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().filter(|line| line.starts_with("name,")).count(), 1);
        assert_eq!(text.lines().count(), 3);
    }
}
