//! The recording's RRD footer, written after the run.
//!
//! Rerun's footer is an index of every chunk (its manifest); the encoder builds it in
//! memory for the whole life of the stream and writes it at the end, so a recording sink
//! that writes it grows without bound over a long run (rerun#12623). The recorder
//! therefore streams without a footer, and once the loop is over this pass copies the
//! file message by message through an encoder that does build one (memory: the index
//! only, about a KiB per chunk, for the moment of the copy), then renames the copy over
//! the original. `rerun rrd verify` requires the footer; a file whose run was killed
//! before this pass holds every row written but no footer (`rerun rrd optimize` adds one).

use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use re_build_info::CrateVersion;
use re_log_encoding::{DecoderApp, Encoder, EncodingOptions};

/// The temporary copy; removed on every path unless renamed over the original.
struct Part(PathBuf);

impl Drop for Part {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Rewrites `path` with a footer. On failure the original is left as it was (complete,
/// without footer) and no temporary file remains.
pub fn add(path: &Path) -> Result<(), String> {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".footer-part");
    let part = Part(path.with_file_name(name));
    let input = std::fs::File::open(path).map_err(|e| format!("footer: open {}: {e}", path.display()))?;
    let output = std::fs::File::create(&part.0).map_err(|e| format!("footer: create {}: {e}", part.0.display()))?;
    let mut encoder =
        Encoder::new_eager(CrateVersion::LOCAL, EncodingOptions::PROTOBUF_COMPRESSED, BufWriter::new(output))
            .map_err(|e| format!("footer: {e}"))?;
    for msg in DecoderApp::decode_lazy(BufReader::new(input)) {
        let msg = msg.map_err(|e| format!("footer: read back {}: {e}", path.display()))?;
        encoder.append(&msg).map_err(|e| format!("footer: {e}"))?;
    }
    encoder.finish().map_err(|e| format!("footer: {e}"))?;
    let mut w = encoder.into_inner().map_err(|e| format!("footer: {e}"))?;
    w.flush().map_err(|e| format!("footer: write {}: {e}", part.0.display()))?;
    let file = w.into_inner().map_err(|e| format!("footer: write {}: {}", part.0.display(), e.error()))?;
    file.sync_all().map_err(|e| format!("footer: sync {}: {e}", part.0.display()))?;
    std::fs::rename(&part.0, path).map_err(|e| format!("footer: rename over {}: {e}", path.display()))?;
    Ok(())
}
