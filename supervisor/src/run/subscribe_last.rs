//! The supervisor's readers of the loop subscribe last. Over shared memory iceoryx2
//! hands a sample to its subscribers one after another, in the order of their slots,
//! and a subscriber takes the first free slot: a reader that subscribed before the
//! controller gets every state before it does, and one before the plant every control.
//! The supervisor reads once a tick or less, so it waits for the loop's own subscribers,
//! then starts the injector (`D > 0`) and waits for its, and only then subscribes.
//! `supervisor bench --floor-reader-first` measures what the other order costs.
//!
//! The waits share one deadline and give up early when a child leaves, the injector
//! fails (its error is returned) or a stop is asked: supervision reports those as it
//! did when the supervisor subscribed first. A wait that runs out says so on stderr.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use common::error::Error;
use common::msg::{Control, State};
use common::os::bus::{self, Endpoint, Payload};
use common::os::clock::now_ns;

use super::children::Proc;
use super::injector::Injector;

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

/// The run's local children and stop flag, which end a wait early, and its deadline.
pub struct Loop<'a> {
    pub plant: &'a mut Option<Proc>,
    pub controller: &'a mut Option<Proc>,
    pub stop: &'a AtomicBool,
    pub deadline_ns: u64,
}

impl Loop<'_> {
    /// A child has left, or a stop was asked.
    fn ended(&mut self) -> bool {
        let left = [&mut *self.plant, &mut *self.controller].into_iter().flatten().any(|p| p.poll().is_some());
        left || self.stop.load(Ordering::SeqCst)
    }
}

/// Waits for the controller's state subscriber and the plant's control subscriber,
/// then starts the injector with `start_injector` and waits for its state subscriber;
/// returns the injector. The two services are held open meanwhile (`Endpoint::hold`).
pub fn after_the_loop(
    endpoint: &Endpoint,
    mut run: Loop<'_>,
    start_injector: impl FnOnce() -> Result<Option<Injector>, Error>,
) -> Result<Option<Injector>, Error> {
    let _held = (endpoint.hold::<State>(bus::STATE)?, endpoint.hold::<Control>(bus::CONTROL)?);
    let deadline = run.deadline_ns;
    let mut waited = wait_for::<State>(endpoint, bus::STATE, 1, deadline, || Ok(run.ended()))?;
    if waited == Waited::Subscribed {
        waited = wait_for::<Control>(endpoint, bus::CONTROL, 1, deadline, || Ok(run.ended()))?;
    }
    ran_out(waited, "the controller's state and the plant's control subscribers");
    let before = endpoint.subscribers::<State>(bus::STATE)?;
    let mut injector = start_injector()?;
    if let (Waited::Subscribed, Some(inj)) = (waited, injector.as_mut()) {
        let waited = wait_for::<State>(endpoint, bus::STATE, before + 1, deadline, || match inj.failed() {
            Some(e) => Err(e),
            None => Ok(run.ended()),
        })?;
        ran_out(waited, "the injector's state subscriber");
    }
    Ok(injector)
}

/// Says on stderr that a wait ran out, and what for.
fn ran_out(waited: Waited, what: &str) {
    if waited == Waited::TimedOut {
        eprintln!("note: {what} did not come in time: the supervisor subscribes now, and may be served before them");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::options::WaitMode;
    use common::os::bus::Route;

    /// A wait ends as soon as its subscriber is there, when `give_up` says so (an error
    /// of it is returned), or at its deadline, whichever comes first.
    #[test]
    fn a_wait_ends_on_the_subscriber_on_give_up_or_at_its_deadline() {
        let run = format!("sublast{}", std::process::id());
        let route = Route::shm(&run);
        let sup = Endpoint::open(&route, "supervisor", "inbox/s", WaitMode::Event).unwrap();
        let held = sup.hold::<State>(bus::STATE).unwrap();
        let far = now_ns() + 60_000_000_000;
        let mut asked = 0;
        let gave_up = wait_for::<State>(&sup, bus::STATE, 1, far, || {
            asked += 1;
            Ok(asked == 3)
        });
        assert_eq!((gave_up.unwrap(), asked), (Waited::GaveUp, 3));
        assert_eq!(wait_for::<State>(&sup, bus::STATE, 1, now_ns(), || Ok(false)).unwrap(), Waited::TimedOut);
        let failed = wait_for::<State>(&sup, bus::STATE, 1, far, || Err(Error::Internal("injector".into())));
        assert!(matches!(failed, Err(Error::Internal(m)) if m == "injector"));
        let ctl = Endpoint::open(&route, "controller", "inbox/c", WaitMode::Event).unwrap();
        let inlet = ctl.inlet::<State>(bus::STATE).unwrap();
        let waited =
            wait_for::<State>(&sup, bus::STATE, 1, far, || panic!("asked to give up with its subscriber there"));
        assert_eq!(waited.unwrap(), Waited::Subscribed);
        drop((inlet, ctl, held, sup));
        common::os::bus::remove_run_files(&run);
    }
}
