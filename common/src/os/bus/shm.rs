//! The shared-memory transport (iceoryx2, one host): the run's isolation prefix, one set
//! of QoS for every service, and the port builders. Every process builds its ports
//! through here, so open-or-create never fails on mismatched QoS.
//!
//! Each receiver has one *inbox* that all of its senders notify after a `send()`: a
//! subscriber has no file descriptor, so this is what a blocked process waits on
//! (notifications coalesce; the receiver drains its subscribers after every wake-up).
//! The inbox is a futex word in the run's shared memory ([`super::futex`]), not an
//! iceoryx2 event service: on one CPU the event's Unix datagrams made a ping-pong 11 µs
//! where the futex takes 3. The iceoryx2 event wait stays here ([`wait_event`]) for the
//! bench's floor, which measures the two side by side.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use super::futex::FutexInbox;
use super::{err, prefix, BusError, Payload};

/// The transport: inter-process, ports are not `Send` (create each on its own thread).
pub type Svc = ipc::Service;

/// The iceoryx2 config of a run: its own prefix, so runs never see each other, and
/// this user's root (`user_dir`), so users never share iceoryx2's directories.
pub fn config(run_id: &str) -> Result<Config, BusError> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix(run_id).as_bytes()).map_err(|e| err("run prefix", e))?;
    let root = crate::os::user_dir::iceoryx2_root();
    crate::os::user_dir::ensure(&root).map_err(|e| err(&format!("create {}", root.display()), e))?;
    let path = Path::new(root.to_string_lossy().as_bytes()).map_err(|e| err("iceoryx2 root", e))?;
    cfg.global.set_root_path(&path);
    Ok(cfg)
}

/// A node of this run. Signal handling is left to the process (iceoryx2 would otherwise
/// replace its handlers on the first wait).
pub fn node(cfg: &Config, name: &str) -> Result<Node<Svc>, BusError> {
    set_log_level_from_env_or(LogLevel::Error);
    let node_name = NodeName::new(name).map_err(|e| err("node name", e))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| err("create node", e))?;
    owner_only(cfg.global.prefix.as_bytes());
    Ok(node)
}

/// iceoryx2 makes its node-counter segment (`*.global_mgmt`) writable by everyone, for
/// processes of any user sharing a prefix; a run's prefix is one user's (it holds the
/// uid), so the run keeps it to its owner, like every other file of the run.
fn owner_only(prefix: &[u8]) {
    use std::os::unix::ffi::OsStrExt;
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let Ok(entries) = std::fs::read_dir("/dev/shm") else { return };
    for e in entries.flatten() {
        let name = e.file_name();
        let name = name.as_bytes();
        if name.starts_with(prefix) && name.ends_with(b".global_mgmt") {
            let mine = e.metadata().is_ok_and(|m| m.uid() == crate::os::user_dir::uid() && m.mode() & 0o077 != 0);
            if mine {
                let _ = std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o600));
            }
        }
    }
}

fn service_name(name: &str) -> Result<ServiceName, BusError> {
    ServiceName::new(name).map_err(|e| err(name, e))
}

/// An open pub-sub service of payload `T`.
pub type PubSub<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>;

/// The one publish-subscribe QoS: no history, safe overflow on (a dead subscriber with a
/// full buffer must never block the publisher), room for a restarted controller, and
/// `hold` samples per subscriber (the run's [`super::hold_for`]).
pub fn pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
    hold: usize,
) -> Result<PubSub<T>, BusError> {
    let open = || {
        node.service_builder(&service_name(name)?)
            .publish_subscribe::<T>()
            .max_publishers(4)
            .max_subscribers(6)
            .max_nodes(8)
            .history_size(0)
            .subscriber_max_buffer_size(hold)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| err(name, e))
    };
    retry_after_cleanup(node, open)
}

/// The one event QoS.
pub fn event(
    node: &Node<Svc>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, BusError> {
    let open = || {
        node.service_builder(&service_name(name)?)
            .event()
            .max_notifiers(4)
            .max_listeners(2)
            .max_nodes(8)
            .open_or_create()
            .map_err(|e| err(name, e))
    };
    retry_after_cleanup(node, open)
}

/// A service left corrupted by a crashed process (`ServiceInCorruptedState`) is not
/// retried by `open_or_create`: sweep the dead nodes' resources and try again a few
/// times, backing off.
fn retry_after_cleanup<R>(node: &Node<Svc>, mut open: impl FnMut() -> Result<R, BusError>) -> Result<R, BusError> {
    let mut last = None;
    for attempt in 0..5 {
        match open() {
            Ok(r) => return Ok(r),
            Err(e) => {
                last = Some(e);
                sweep_dead_nodes(node.config());
                std::thread::sleep(std::time::Duration::from_millis(10 << attempt));
            }
        }
    }
    Err(last.expect("five attempts were made"))
}

/// Removes what dead nodes of this run left behind.
pub fn sweep_dead_nodes(cfg: &Config) {
    let _ = Node::<Svc>::list(cfg, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// A publisher on `name`.
fn publisher<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
    hold: usize,
) -> Result<Publisher<Svc, T, ()>, BusError> {
    pubsub::<T>(node, name, hold)?.publisher_builder().max_loaned_samples(2).create().map_err(|e| err(name, e))
}

/// A subscriber on `name` with the full buffer.
fn subscriber<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
    hold: usize,
) -> Result<Subscriber<Svc, T, ()>, BusError> {
    // Named after its node, so the order its samples are handed out in can be listed.
    let port = PortName::new(node.name().as_str()).map_err(|e| err(name, e))?;
    pubsub::<T>(node, name, hold)?.subscriber_builder().buffer_size(hold).name(&port).create().map_err(|e| err(name, e))
}

/// A notifier of the inbox `name`.
pub fn notifier(node: &Node<Svc>, name: &str) -> Result<Notifier<Svc>, BusError> {
    event(node, name)?.notifier_builder().create().map_err(|e| err(name, e))
}

/// The listener of the inbox `name`.
pub fn listener(node: &Node<Svc>, name: &str) -> Result<Listener<Svc>, BusError> {
    event(node, name)?.listener_builder().create().map_err(|e| err(name, e))
}

/// Blocks on an iceoryx2 event listener until it is notified or `timeout` passes: how
/// the loop waited before its inboxes were futex words, kept for the bench's floor
/// (`supervisor bench`, "floor: iceoryx2 ping-pong").
///
/// Notifications are consumed *before* blocking, and a pending one returns at once:
/// iceoryx2's event coalesces (a notifier whose event id is still marked pending sends
/// no datagram), so a mark left set after its datagram was read would make every later
/// notification silent, and a `ppoll` on the socket would sleep its whole timeout each
/// tick. Seen here: a lockstep run with two notifiers on the plant's inbox fell to one
/// tick per 10 ms after some 10^4 ticks. Consuming first resets the marks; anything
/// pending means "drain your inlets", and after that every notification sends a
/// datagram, which the `ppoll` sees. The `ppoll` has a nanosecond timeout: iceoryx2's
/// own `timed_wait` rounds timeouts up to kernel ticks (ms), which would turn every
/// deadline miss into a multi-millisecond overrun of the plant. A signal interrupting
/// the wait is a normal wake-up (the caller checks its stop flag).
#[inline]
pub fn wait_event(inbox: &Listener<Svc>, timeout: Duration) -> Result<(), BusError> {
    let mut pending = false;
    match inbox.try_wait(|_| pending = true) {
        Ok(_) | Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {}
        Err(e) => return Err(err("inbox wait", e)),
    }
    if pending {
        return Ok(());
    }
    // SAFETY: the descriptor stays valid for the lifetime of the listener we borrow.
    let fd = unsafe { inbox.file_descriptor().native_handle() };
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let ts =
        libc::timespec { tv_sec: timeout.as_secs() as libc::time_t, tv_nsec: timeout.subsec_nanos() as libc::c_long };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
    unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    Ok(())
}

/// One process's presence on shared memory: its node and its inbox.
pub struct Port {
    node: Node<Svc>,
    run_id: String,
    inbox: FutexInbox,
    hold: usize,
}

/// The futex inbox `name` of run `run_id`.
fn futex_inbox(run_id: &str, name: &str) -> Result<FutexInbox, BusError> {
    FutexInbox::open(run_id, name).map_err(|e| err(&format!("inbox {name}"), e))
}

impl Port {
    /// Joins run `run_id` as node `name`, listening on the inbox `inbox`; every
    /// subscriber of the run holds `hold` samples.
    pub fn open(run_id: &str, name: &str, inbox: &str, hold: usize) -> Result<Port, BusError> {
        let node = node(&config(run_id)?, name)?;
        let inbox = futex_inbox(run_id, inbox)?;
        Ok(Port { node, run_id: run_id.to_owned(), inbox, hold })
    }

    /// A publisher on `service` notifying the inboxes `notify`.
    pub fn outlet<T: Payload>(&self, service: &str, notify: &[&str]) -> Result<ShmOutlet<T>, BusError> {
        let publisher = publisher::<T>(&self.node, service, super::hold_of::<T>(self.hold))?;
        let notifiers = notify.iter().map(|n| futex_inbox(&self.run_id, n)).collect::<Result<Vec<_>, _>>()?;
        Ok(ShmOutlet { publisher, notifiers })
    }

    /// A subscriber on `service` with the full buffer.
    pub fn inlet<T: Payload>(&self, service: &str) -> Result<ShmInlet<T>, BusError> {
        Ok(ShmInlet { subscriber: subscriber::<T>(&self.node, service, super::hold_of::<T>(self.hold))? })
    }

    /// Blocks on the inbox until notified or `timeout` (returns at once if notified
    /// since the last wait: [`FutexInbox::wait`]).
    #[inline]
    pub fn wait(&self, timeout: Duration) -> Result<(), BusError> {
        let _ = self.inbox.wait(timeout);
        Ok(())
    }

    /// Number of subscribers of the pub-sub service `service`.
    pub fn subscribers<T: Payload>(&self, service: &str) -> Result<usize, BusError> {
        subscribers::<T>(&self.node, service, super::hold_of::<T>(self.hold))
    }

    /// Number of publishers of the pub-sub service `service`.
    pub fn publishers<T: Payload>(&self, service: &str) -> Result<usize, BusError> {
        publishers::<T>(&self.node, service, super::hold_of::<T>(self.hold))
    }

    /// The pub-sub service `service`, open for as long as the handle lives.
    pub fn service<T: Payload>(&self, service: &str) -> Result<PubSub<T>, BusError> {
        pubsub::<T>(&self.node, service, super::hold_of::<T>(self.hold))
    }

    /// The subscribers of `service` (their nodes' names), first served first.
    pub fn readers<T: Payload>(&self, service: &str) -> Result<Vec<String>, BusError> {
        readers::<T>(&self.node, service, super::hold_of::<T>(self.hold))
    }
}

/// A publisher with the inboxes of its receivers.
pub struct ShmOutlet<T: Payload> {
    publisher: Publisher<Svc, T, ()>,
    notifiers: Vec<FutexInbox>,
}

impl<T: Payload> ShmOutlet<T> {
    /// The number of inboxes it notifies.
    pub fn inboxes(&self) -> usize {
        self.notifiers.len()
    }

    /// Notifies the inboxes `range` (a wake-up deferred from the send).
    #[inline]
    pub fn notify(&self, range: std::ops::Range<usize>) {
        for inbox in self.notifiers.get(range).unwrap_or_default() {
            inbox.notify();
        }
    }

    /// Publishes `value` and notifies the first `n` inboxes.
    #[inline]
    pub fn send_notifying(&self, value: T, n: usize) -> Result<(), BusError> {
        let sample = self.publisher.loan_uninit().map_err(|e| err("loan", e))?;
        sample.write_payload(value).send().map_err(|e| err("send", e))?;
        for inbox in self.notifiers.iter().take(n) {
            inbox.notify();
        }
        Ok(())
    }
}

/// A subscriber whose samples are copied out (the shared-memory sample is released at
/// once).
pub struct ShmInlet<T: Payload> {
    subscriber: Subscriber<Svc, T, ()>,
}

impl<T: Payload> ShmInlet<T> {
    /// The oldest waiting sample, if any.
    #[inline]
    pub fn receive(&self) -> Result<Option<T>, BusError> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Ok(Some(*s.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(err("receive", e)),
        }
    }
}

/// Number of subscribers of a pub-sub service / listeners of an event service: how the
/// plant knows everyone is connected before tick 0.
fn subscribers<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
    hold: usize,
) -> Result<usize, BusError> {
    Ok(pubsub::<T>(node, name, hold)?.dynamic_config().number_of_subscribers())
}

/// The subscribers of a pub-sub service by name, in the order a publisher hands each
/// sample to them: by slot (a new subscriber takes the first free one).
fn readers<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
    hold: usize,
) -> Result<Vec<String>, BusError> {
    let mut names = Vec::new();
    pubsub::<T>(node, name, hold)?.dynamic_config().list_subscribers(|s| {
        names.push(s.subscriber_name.as_str().to_owned());
        CallbackProgression::Continue
    });
    Ok(names)
}

/// Number of publishers of a pub-sub service.
fn publishers<T: Debug + ZeroCopySend + 'static>(node: &Node<Svc>, name: &str, hold: usize) -> Result<usize, BusError> {
    Ok(pubsub::<T>(node, name, hold)?.dynamic_config().number_of_publishers())
}

/// The directories that hold files of a run: `/dev/shm`, this user's iceoryx2 root, its
/// `services`, and each node's directory under `nodes` (named by the node's id, its
/// files by the run's prefix: a killed process leaves its directory behind).
fn run_file_dirs() -> Vec<std::path::PathBuf> {
    let root = crate::os::user_dir::iceoryx2_root();
    let mut dirs = vec![std::path::PathBuf::from("/dev/shm"), root.clone(), root.join("services"), root.join("nodes")];
    if let Ok(nodes) = std::fs::read_dir(root.join("nodes")) {
        dirs.extend(nodes.flatten().map(|e| e.path()).filter(|p| p.is_dir()));
    }
    dirs
}

/// Removes every file of the run `run_id` from `/dev/shm` and this user's iceoryx2
/// root (each prefix would otherwise leave a management file behind forever), and the
/// node directories that held only the run's files.
pub fn remove_run_files(run_id: &str) {
    let p = prefix(run_id);
    let nodes = crate::os::user_dir::iceoryx2_root().join("nodes");
    for dir in run_file_dirs() {
        // A node directory goes only if it held this run's files and nothing else: one
        // of another run, even one being created (empty for a moment), is not touched.
        if remove_prefixed(&dir, &p) > 0 && dir.parent() == Some(nodes.as_path()) {
            let _ = std::fs::remove_dir(&dir);
        }
    }
}

/// Paths of the run `run_id`'s files anywhere [`remove_run_files`] looks (for tests).
pub fn leftover_files(run_id: &str) -> Vec<std::path::PathBuf> {
    let p = prefix(run_id);
    let prefixed = |dir: std::path::PathBuf| -> Vec<std::path::PathBuf> {
        std::fs::read_dir(dir)
            .map(|rd| {
                rd.flatten().filter(|e| e.file_name().to_string_lossy().starts_with(&p)).map(|e| e.path()).collect()
            })
            .unwrap_or_default()
    };
    run_file_dirs().into_iter().flat_map(prefixed).collect()
}

/// Removes the entries of `dir` named with `prefix`; how many there were.
fn remove_prefixed(dir: &std::path::Path, prefix: &str) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    let mut n = 0;
    for e in entries.flatten() {
        if e.file_name().to_string_lossy().starts_with(prefix) {
            let path = e.path();
            let _ = if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
            n += 1;
        }
    }
    n
}

/// Files of the run `run_id` still present in `/dev/shm` (for tests and the summary).
pub fn leftover_shm(run_id: &str) -> Vec<String> {
    let p = prefix(run_id);
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).filter(|n| n.starts_with(&p)).collect()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::super::{Endpoint, Route};
    use crate::msg::State;
    use crate::options::WaitMode;

    /// What the supervisor's subscription order rests on: a sample is handed to the
    /// subscribers by slot, and a new subscriber takes the first free slot, whoever
    /// came before it; `readers_in_order` lists them so, by their nodes' names.
    #[test]
    fn readers_are_listed_by_slot_and_a_new_one_takes_the_first_free() {
        let run = format!("slots{}", std::process::id());
        let route = Route::shm(&run);
        let open = |name: &str| Endpoint::open(&route, name, &format!("inbox/{name}"), WaitMode::Event).unwrap();
        let (a, b, c) = (open("alpha"), open("beta"), open("gamma"));
        let held = a.hold::<State>("t/state").unwrap();
        assert_eq!(a.readers_in_order::<State>("t/state").unwrap(), Some(vec![]));
        let from_b = b.inlet::<State>("t/state").unwrap();
        let from_a = a.inlet::<State>("t/state").unwrap();
        assert_eq!(c.readers_in_order::<State>("t/state").unwrap(), Some(vec!["beta".into(), "alpha".into()]));
        drop(from_b);
        let from_c = c.inlet::<State>("t/state").unwrap();
        assert_eq!(a.readers_in_order::<State>("t/state").unwrap(), Some(vec!["gamma".into(), "alpha".into()]));
        drop((from_a, from_c, held, a, b, c));
        super::remove_run_files(&run);
        assert!(super::leftover_files(&run).is_empty(), "{:?}", super::leftover_files(&run));
    }
}
