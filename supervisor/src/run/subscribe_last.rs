//! The supervisor's readers of the loop subscribe last. Over shared memory iceoryx2
//! hands a sample to its subscribers one after another, in the order of their slots,
//! and a subscriber takes the first free slot: a reader that subscribed before the
//! controller gets every state before it does, and one before the plant every control.
//! The supervisor reads once a tick or less, so it waits for the loop's own subscribers
//! (and, with `D > 0`, for the injector's) before it subscribes. `supervisor bench`'s
//! `--floor-reader-last` measures what the order costs.
//!
//! The wait is bounded and gives up without an error: a child that left or never
//! connected, or a stop request, is reported by the supervision that follows, as when
//! the supervisor subscribed first.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use common::error::Error;
use common::msg::{Control, State};
use common::os::bus::{self, Endpoint, Payload};
use common::os::clock::now_ns;

use super::children::Proc;

/// How often the counts are looked at while waiting.
const POLL: Duration = Duration::from_millis(1);

/// Why [`wait_for`] stopped waiting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// Every subscriber waited for is there.
    Subscribed,
    /// Given up: `give_up` said so (a child left, a stop request).
    GaveUp,
    /// Given up: the deadline passed.
    TimedOut,
}

/// Waits until `service` has at least `n` subscribers, `give_up` returns true, or
/// `deadline_ns` passes. An error of `give_up` is returned as it is.
pub fn wait_for<T: Payload>(
    endpoint: &Endpoint,
    service: &str,
    n: usize,
    deadline_ns: u64,
    mut give_up: impl FnMut() -> Result<bool, Error>,
) -> Result<Waited, Error> {
    loop {
        if endpoint.subscribers::<T>(service)? >= n {
            return Ok(Waited::Subscribed);
        }
        if give_up()? {
            return Ok(Waited::GaveUp);
        }
        if now_ns() > deadline_ns {
            return Ok(Waited::TimedOut);
        }
        std::thread::sleep(POLL);
    }
}

/// Waits for the controller's state subscriber and the plant's control subscriber
/// (local children over shared memory: the caller's to know), while both children
/// live and no stop is requested, until `deadline_ns`.
pub fn after_the_loop(
    endpoint: &Endpoint,
    plant: &mut Option<Proc>,
    controller: &mut Option<Proc>,
    stop: &AtomicBool,
    deadline_ns: u64,
) -> Result<Waited, Error> {
    let mut gone = || {
        let left = [&mut *plant, &mut *controller].into_iter().flatten().any(|p| p.poll().is_some());
        Ok(left || stop.load(Ordering::SeqCst))
    };
    match wait_for::<State>(endpoint, bus::STATE, 1, deadline_ns, &mut gone)? {
        Waited::Subscribed => wait_for::<Control>(endpoint, bus::CONTROL, 1, deadline_ns, gone),
        other => Ok(other),
    }
}
