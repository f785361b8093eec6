//! What `supervisor tune` and a live supervisor say to each other over the run's tune
//! socket: one request (a JSON line), then replies (JSON lines) until the change took
//! effect, was refused, or the run ended. The socket lives in this user's directory
//! (`/tmp/cmm-loop-<uid>/tune/<run id>.sock`, 0700), and the supervisor also checks the
//! peer's uid: only the run's own user tunes it, whatever the transport of the loop.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use common::tuning::Change;

/// Where the tune socket of run `run_id` of this user is.
pub fn socket_path(run_id: &str) -> PathBuf {
    common::os::user_dir::base().join("tune").join(format!("{run_id}.sock"))
}

/// `supervisor tune`'s request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Request {
    /// The change and its tick.
    pub change: Change,
}

/// The supervisor's replies, in order: `Refused`, or `Scheduled` then `Applied` or
/// `Ended`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Reply {
    /// Not sent to the plant: the one-line reason (an invalid value names its flag).
    Refused {
        /// The message.
        error: String,
    },
    /// The plant took the change and fixed its tick.
    Scheduled {
        /// The run's change number.
        epoch: u64,
        /// From this tick on.
        tick: u64,
        /// The tick asked for (`None`: the next).
        requested: Option<u64>,
        /// The newest tick the supervisor had seen when it sent the request.
        seen: u64,
    },
    /// The tick ran with the change: its row is closed, with the change in force.
    Applied {
        /// The run's change number.
        epoch: u64,
        /// The first tick with it.
        tick: u64,
        /// Its time [s].
        t: f64,
    },
    /// The run ended before the change took effect.
    Ended {
        /// Why, in one line.
        reason: String,
    },
}
