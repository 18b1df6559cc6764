//! plume's own JSON files (evaluation parts, sweeps, sweep runs' manifests): written
//! atomically, and read back only when their `format` field names what the reader expects.

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Context, Result, ensure};

/// Writes `value` as JSON to `path` (one line, newline-terminated), atomically.
pub fn write(path: &Path, value: &impl Serialize) -> Result<()> {
    let mut json = serde_json::to_vec(value)?;
    json.push(b'\n');
    plume_host::fs::write_atomic(path, &json)?;
    Ok(())
}

/// Reads the JSON file `path`, a `what` (for messages) whose `format` field must be `format`.
/// The format is checked first, so that another file is named for what it is rather than for a
/// field it lacks; the value is then parsed straight from the bytes (through a
/// `serde_json::Value`, 128-bit integers would be rounded to floating point).
pub fn read<T: DeserializeOwned>(path: &Path, format: &str, what: &str) -> Result<T> {
    #[derive(serde::Deserialize)]
    struct Format {
        format: Option<String>,
    }
    let bytes = plume_host::fs::read_bounded(path)?;
    let found = serde_json::from_slice::<Format>(&bytes)
        .with_context(|| format!("{} is not a {what} (not JSON)", path.display()))?
        .format;
    ensure!(
        found.as_deref() == Some(format),
        "{} is not a {what} of this plume (format {}, expected {format})",
        path.display(),
        found.as_deref().unwrap_or("missing")
    );
    serde_json::from_slice(&bytes).with_context(|| format!("reading the {what} {}", path.display()))
}
