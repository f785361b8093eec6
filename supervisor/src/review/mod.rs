//! Reviewing runs: the Rerun recording and its layout (`recording`, `blueprint`, sized
//! by `geometry`, coloured by `palette`), the
//! link to a live viewer, the `.rrd` footer, `compare` (runs overlaid in one), and the
//! docs' figures drawn from runs (`figures`).

pub mod blueprint;
pub mod compare;
pub mod figures;
pub mod geometry;
pub mod palette;
pub mod recording;
pub mod replay;
pub mod rrd_footer;
pub mod rrd_reader;
pub mod viewer_link;
