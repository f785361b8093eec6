//! Reading a recording back with rerun's own decoder: its chunks in file order, the
//! per-tick scalars of a chunk, a static text document. `compare` and `replay` read
//! recordings through here.

use std::path::Path;

use common::error::Error;
use re_log_encoding::DecoderApp;
use re_sdk::log::{Chunk, LogMsg};
use re_sdk_types::archetypes::{Scalars, TextDocument};

use crate::review::recording::{SIM_TIME, TICK};

/// Calls `f` with every chunk of the recording store of `path`, in file order; a
/// message that does not decode ends the read with `bad`'s error.
pub fn for_each_chunk(
    path: &Path,
    bad: impl Fn() -> Error,
    mut f: impl FnMut(Chunk) -> Result<(), Error>,
) -> Result<(), Error> {
    let file = std::fs::File::open(path).map_err(|_| bad())?;
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
        let LogMsg::ArrowMsg(store, arrow) = msg.map_err(|_| bad())? else { continue };
        if store.kind() == re_sdk::StoreKind::Recording {
            f(Chunk::from_arrow_msg(&arrow).map_err(|_| bad())?)?;
        }
    }
    Ok(())
}

/// The per-tick scalars of a chunk: `tick`, `sim_time` [ns] and the values of each row.
pub fn columns(chunk: &Chunk) -> (Vec<i64>, Vec<i64>, Vec<Vec<f64>>) {
    let scalars = Scalars::descriptor_scalars().component;
    (
        chunk.iter_indices(&TICK.into()).map(|(t, _)| t.as_i64()).collect(),
        chunk.iter_indices(&SIM_TIME.into()).map(|(t, _)| t.as_i64()).collect(),
        chunk.iter_slices::<f64>(scalars).map(|v| v.to_vec()).collect(),
    )
}

/// The text of a chunk of a static text document (its first row).
pub fn text(chunk: &Chunk) -> Option<String> {
    let component = TextDocument::descriptor_text().component;
    chunk.component_mono::<re_sdk_types::components::Text>(component, 0).and_then(Result::ok).map(|t| t.to_string())
}
