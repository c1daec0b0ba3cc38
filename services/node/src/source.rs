//! Where a node's observations `(u_i(t), d_i(t))` come from.
//!
//! - **synthetic**: the simulator's own per-node random streams (the core draws them), so a
//!   node knows `w_o` and reports its MSD;
//! - **samples**: an external process publishes [`Sample`]s on `diffusion/<net>/node/<k>/samples`
//!   and the node iterates as they arrive (bounded queue; when full, samples are dropped and
//!   counted: a sensor that outruns its node loses the newest samples, never the node);
//! - **csv**: a file replayed row by row, header `u1,...,um,d`.

use std::path::{Path, PathBuf};

use diffusion_proto::Sample;
use thiserror::Error;

/// Which data source a node uses.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum SourceSpec {
    #[default]
    Synthetic,
    /// Samples published on `node/<k>/samples`.
    Samples,
    /// A CSV file replayed once.
    Csv(PathBuf),
}

/// Why a data source could not be opened.
#[derive(Debug, Error)]
pub enum SourceError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Csv { path: PathBuf, message: String },
}

/// One observation of an external source.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub u: Vec<f64>,
    pub d: f64,
}

impl From<Sample> for Observation {
    fn from(s: Sample) -> Self {
        Self { u: s.u, d: s.d }
    }
}

/// Reads a CSV source with `m`-dimensional regressors: header `u1,...,um,d`, then one
/// observation per row. Every value must be a finite number.
pub fn load_csv(path: &Path, m: usize) -> Result<Vec<Observation>, SourceError> {
    let err = |message: String| SourceError::Csv {
        path: path.to_path_buf(),
        message,
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| match e.into_kind() {
            csv::ErrorKind::Io(source) => SourceError::Io {
                path: path.to_path_buf(),
                source,
            },
            other => err(format!("{other:?}")),
        })?;
    let expected: Vec<String> = (1..=m)
        .map(|j| format!("u{j}"))
        .chain(std::iter::once("d".to_string()))
        .collect();
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| err(e.to_string()))?
        .iter()
        .map(str::to_string)
        .collect();
    if header != expected {
        return Err(err(format!(
            "header is `{}`, expected `{}` (the scenario has m = {m})",
            header.join(","),
            expected.join(",")
        )));
    }
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let line = i + 2;
        let record = record.map_err(|e| err(format!("line {line}: {e}")))?;
        let mut values = Vec::with_capacity(m + 1);
        for field in record.iter() {
            let x: f64 = field
                .parse()
                .map_err(|_| err(format!("line {line}: `{field}` is not a number")))?;
            if !x.is_finite() {
                return Err(err(format!("line {line}: `{field}` is not finite")));
            }
            values.push(x);
        }
        let d = values.pop().unwrap_or_default();
        rows.push(Observation { u: values, d });
    }
    if rows.is_empty() {
        return Err(err("no observations after the header".into()));
    }
    Ok(rows)
}

/// The path of node `id`'s CSV file: `{k}` in the configured path is the 1-based node id.
pub fn csv_path_for(pattern: &Path, id: usize) -> PathBuf {
    PathBuf::from(pattern.to_string_lossy().replace("{k}", &id.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("diffusion-source-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn csv_rows_are_observations() {
        let path = write("ok.csv", "u1,u2,d\n0.5,-1,0.25\n 1e-3 , 2 , -3\n");
        let rows = load_csv(&path, 2).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1].u, vec![1e-3, 2.0]);
        assert_eq!(rows[1].d, -3.0);
    }

    #[test]
    fn bad_csv_files_are_clear_errors() {
        for (name, text, needle) in [
            ("header.csv", "a,b,d\n1,2,3\n", "header"),
            ("short.csv", "u1,u2,d\n1,2\n", "line 2"),
            ("word.csv", "u1,u2,d\n1,x,3\n", "`x` is not a number"),
            ("nan.csv", "u1,u2,d\n1,NaN,3\n", "not finite"),
            ("empty.csv", "u1,u2,d\n", "no observations"),
        ] {
            let message = load_csv(&write(name, text), 2).unwrap_err().to_string();
            assert!(message.contains(needle), "{name}: {message}");
        }
        let missing = load_csv(Path::new("/nonexistent/x.csv"), 2).unwrap_err();
        assert!(matches!(missing, SourceError::Io { .. }), "{missing}");
    }

    #[test]
    fn csv_paths_take_the_node_id() {
        assert_eq!(
            csv_path_for(Path::new("data/node-{k}.csv"), 7),
            PathBuf::from("data/node-7.csv")
        );
    }
}
