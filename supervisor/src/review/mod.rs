//! Reviewing runs: the Rerun recording and its layout (`recording`, `blueprint`), the
//! link to a live viewer, the `.rrd` footer, and `compare` (runs overlaid in one).

pub mod blueprint;
pub mod compare;
pub mod recording;
pub mod rrd_footer;
pub mod viewer_link;
