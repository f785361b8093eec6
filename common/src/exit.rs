//! The exit codes of the three binaries, one type for all of them, so that what a child
//! reports and what the supervisor concludes from it can never disagree
//! (docs/DESIGN.md, "Failure behaviour" has the table users read).

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[repr(u8)]
pub enum Exit {
    /// Done, or stopped on request (Ctrl-C / SIGTERM).
    Success = 0,
    /// An internal or I/O error (bus, files, spawning).
    Internal = 1,
    /// Bad input: a flag, a TOML field, a spec; nothing was started.
    BadInput = 2,
    /// The plant died or failed.
    PlantDied = 3,
    /// The controller died or failed.
    ControllerDied = 4,
    /// A child stopped sending samples (hung).
    Hung = 5,
    /// Lockstep: an input never came within `--watchdog-ms`.
    Watchdog = 6,
    /// A child whose supervisor is gone stopped actuating and left.
    Orphaned = 7,
    /// Realtime: the plant fell further behind its schedule than `--max-lag-ms`: this
    /// machine cannot keep the rate asked for.
    RateNotKept = 8,
    /// The run diverged: state non-finite or beyond the travel or
    /// `divergence::STATE_BOUND`, or estimates non-finite or beyond
    /// `divergence::EstimateBound`. Outputs are complete up to that tick.
    Diverged = 9,
    /// The run completed but the supervisor did not see every state (it fell further
    /// behind than the bus holds): the summary lists the lost ticks, the trace marks
    /// them, the metrics leave them out.
    SamplesLost = 10,
    /// `supervisor tune`: the change took effect later than the tick asked for, or the
    /// run ended before it took effect. `supervisor replay`: the run replayed differs
    /// from its recording (the first tick and field are printed).
    NotAsRecorded = 11,
}

impl Exit {
    /// Every code, for tables and tests.
    pub const ALL: [Exit; 12] = [
        Exit::Success,
        Exit::Internal,
        Exit::BadInput,
        Exit::PlantDied,
        Exit::ControllerDied,
        Exit::Hung,
        Exit::Watchdog,
        Exit::Orphaned,
        Exit::RateNotKept,
        Exit::Diverged,
        Exit::SamplesLost,
        Exit::NotAsRecorded,
    ];

    /// The process exit status.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The `Exit` a child's exit status stands for, if it is one of ours.
    pub fn from_code(code: i32) -> Option<Exit> {
        Exit::ALL.into_iter().find(|e| i32::from(e.code()) == code)
    }

    /// Ends this process with this code.
    pub fn exit(self) -> ! {
        std::process::exit(i32::from(self.code()))
    }
}

impl From<Exit> for std::process::ExitCode {
    fn from(e: Exit) -> Self {
        std::process::ExitCode::from(e.code())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_distinct_and_round_trip() {
        for e in Exit::ALL {
            assert_eq!(Exit::from_code(i32::from(e.code())), Some(e));
        }
        let mut codes: Vec<u8> = Exit::ALL.iter().map(|e| e.code()).collect();
        codes.dedup();
        assert_eq!(codes.len(), Exit::ALL.len());
        assert_eq!(Exit::from_code(42), None);
        assert_eq!(Exit::from_code(-1), None);
    }
}
