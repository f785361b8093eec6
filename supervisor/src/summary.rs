//! The machine-readable summary of a run (`--summary FILE.json`).

use std::path::Path;

/// Writes `json` to `path`, pretty-printed.
pub fn write(path: &Path, json: &serde_json::Value) -> Result<(), String> {
    let text = serde_json::to_string_pretty(json).expect("summary serialises");
    std::fs::write(path, text + "\n").map_err(|e| format!("--summary {}: {e}", path.display()))
}
