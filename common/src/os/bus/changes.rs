//! The changes of a running loop as a reader of the states takes them (controller,
//! injector): a state carries the newest change the plant scheduled (`tuning_epoch`,
//! `tuning_tick`), and the change itself comes on `cmm/tune/applied`, sent by the plant
//! before that state. A change is announced at least a tick before it is in force, so a
//! reader takes it once it has answered the state's own tick ([`Changes::announced`]),
//! off that answer's deadline; only when the announcing states never reached it (a
//! state lost on the network) is a change already due, and it is taken before the
//! answer ([`Changes::due`]), so no tick runs without it.

use std::time::Duration;

use crate::config::Experiment;
use crate::error::Error;
use crate::msg::Tune;
use crate::os::clock::now_ns;
use crate::tuning::{Applied, Change, Tuned};

use super::{Endpoint, Inlet};

/// Longest wait for a change a state announces: the plant sends it before that state,
/// so it is here at once over shared memory and right behind it over Zenoh.
const CHANGE_WAIT_NS: u64 = 2_000_000_000;

/// A reader's changes: the inlet, and what is in force at each tick.
pub struct Changes {
    inlet: Inlet<Tune>,
    /// What is in force, and what is scheduled.
    pub tuned: Tuned,
}

impl Changes {
    /// Subscribes to the changes of `exp`'s run; `before` are the changes it made
    /// before this reader started (a restarted controller).
    pub fn open(bus: &Endpoint, exp: &Experiment, before: &[Applied]) -> Result<Changes, Error> {
        let mut tuned = Tuned::new(exp);
        for a in before {
            tuned.schedule(a.epoch, a.tick, &a.change)?;
        }
        Ok(Changes { inlet: bus.inlet::<Tune>(super::TUNE_APPLIED)?, tuned })
    }

    /// Before answering `State_k`: takes the changes it announces if the newest is
    /// already in force at `k` (the states that announced it earlier were lost).
    pub fn due(&mut self, state: &crate::msg::State, bus: &Endpoint) -> Result<(), Error> {
        if state.tuning_epoch > self.tuned.epoch() && state.tuning_tick <= state.tick {
            self.catch_up(state.tuning_epoch, bus)?;
        }
        Ok(())
    }

    /// After answering `State_k` (with the tick ahead still to answer, for the
    /// injector): takes every change it announces.
    pub fn announced(&mut self, state: &crate::msg::State, bus: &Endpoint) -> Result<(), Error> {
        self.catch_up(state.tuning_epoch, bus)
    }

    /// Takes every change up to `epoch` (the newest a state announced); nothing when
    /// it has them all.
    fn catch_up(&mut self, epoch: u64, bus: &Endpoint) -> Result<(), Error> {
        let give_up = now_ns() + CHANGE_WAIT_NS;
        while self.tuned.epoch() < epoch {
            match self.inlet.receive()? {
                Some(t) if t.epoch <= self.tuned.epoch() => {}
                Some(t) => {
                    self.tuned.schedule(t.epoch, t.tick, &Change::from_wire(&t)?)?;
                }
                None if now_ns() > give_up => {
                    return Err(Error::Internal(format!(
                        "a state announced change {epoch}, which never came (have {})",
                        self.tuned.epoch()
                    )));
                }
                None => bus.wait(Duration::from_micros(100))?,
            }
        }
        Ok(())
    }
}
