//! The floor once more with another event mechanism: iceoryx2's default `ipc::Service`
//! notifies through a Unix datagram per `notify` (`UnixDatagramShmCountingBitSet`); this
//! module composes a service type exactly like `iceoryx2::service::ipc` but with
//! `SemaphoreShmCountingBitSet` (a semaphore in shared memory), and runs the same
//! ping-pong over it, so the bench can say which wake-up is cheaper here. A semaphore
//! has no file descriptor, so both sides wait with the listener's own `timed_wait`.
//!
//! What the bench shows (BENCHMARKS.md): in iceoryx2 0.10 a semaphore's `timed_wait` on
//! the monotonic clock is an *adaptive wait* (it polls `try_wait`, spinning, then
//! yielding, then sleeping in growing steps: `iceoryx2_bb_posix::semaphore`), not a
//! blocking `sem_timedwait`. So its round trip is fast because it polls, and it costs
//! the CPU a poller costs; the leader's CPU share is measured beside its latency.

use core::fmt::Debug;
use std::time::Duration;

use common::error::Error;
use common::msg::{Control, State};
use common::os::clock::{now_ns, thread_cpu_ns};
use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;

/// `ipc::Service` with a shared-memory semaphore as its event.
#[derive(Debug, Clone)]
pub struct SemIpc {}

impl iceoryx2::service::Service for SemIpc {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> = dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::SemaphoreShmCountingBitSet;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<SemIpc> for SemIpc {}

const PING: &str = "cmm/bench/sem/ping";
const PONG: &str = "cmm/bench/sem/pong";
const INBOX_LEADER: &str = "cmm/bench/sem/inbox/leader";
const INBOX_ECHO: &str = "cmm/bench/sem/inbox/echo";
const STOP: u64 = u64::MAX;

fn e(what: &str, x: impl Debug) -> Error {
    Error::Internal(format!("iceoryx2 (semaphore event): {what}: {x:?}"))
}

/// The two ends' ports: publisher, subscriber, notifier of the peer, own listener.
struct Ends<Out: Debug + ZeroCopySend + 'static, In: Debug + ZeroCopySend + 'static> {
    _node: Node<SemIpc>,
    out: iceoryx2::port::publisher::Publisher<SemIpc, Out, ()>,
    inp: iceoryx2::port::subscriber::Subscriber<SemIpc, In, ()>,
    peer: iceoryx2::port::notifier::Notifier<SemIpc>,
    inbox: iceoryx2::port::listener::Listener<SemIpc>,
}

fn service_name(n: &str) -> Result<ServiceName, Error> {
    ServiceName::new(n).map_err(|x| e(n, x))
}

/// The floor's publish-subscribe service `name` for `T` (no history, safe overflow).
fn pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<SemIpc>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<SemIpc, T, ()>, Error> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .history_size(0)
        .subscriber_max_buffer_size(16)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|x| e(name, x))
}

fn open<Out: Debug + ZeroCopySend + Copy + 'static, In: Debug + ZeroCopySend + Copy + 'static>(
    run_id: &str,
    name: &str,
    out: &str,
    inp: &str,
    peer: &str,
    own: &str,
) -> Result<Ends<Out, In>, Error> {
    let cfg = common::os::bus::config(run_id)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(name).map_err(|x| e("node name", x))?)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<SemIpc>()
        .map_err(|x| e("node", x))?;
    let out_svc = pubsub::<Out>(&node, out)?;
    let in_svc = pubsub::<In>(&node, inp)?;
    let event = |n: &str| node.service_builder(&service_name(n)?).event().open_or_create().map_err(|x| e(n, x));
    let (peer_svc, own_svc) = (event(peer)?, event(own)?);
    Ok(Ends {
        out: out_svc.publisher_builder().create().map_err(|x| e("publisher", x))?,
        inp: in_svc.subscriber_builder().create().map_err(|x| e("subscriber", x))?,
        peer: peer_svc.notifier_builder().create().map_err(|x| e("notifier", x))?,
        inbox: own_svc.listener_builder().create().map_err(|x| e("listener", x))?,
        _node: node,
    })
}

impl<Out: Debug + ZeroCopySend + Copy + 'static, In: Debug + ZeroCopySend + Copy + 'static> Ends<Out, In> {
    fn send(&self, v: Out) -> Result<(), Error> {
        self.out.send_copy(v).map_err(|x| e("send", x))?;
        self.peer.notify().map_err(|x| e("notify", x))?;
        Ok(())
    }

    /// The next sample: drain, else consume pending notifications, else block.
    fn next(&self) -> Result<In, Error> {
        loop {
            if let Some(s) = self.inp.receive().map_err(|x| e("receive", x))? {
                return Ok(*s.payload());
            }
            let mut pending = false;
            self.inbox.try_wait(|_| pending = true).map_err(|x| e("try_wait", x))?;
            if !pending {
                self.inbox.timed_wait(|_| {}, Duration::from_millis(100)).map_err(|x| e("timed_wait", x))?;
            }
        }
    }
}

/// The leader: `n` round trips after `warmup`: the round-trip times in ns, and the share
/// of one core the leader used while waiting for them.
pub fn lead(run_id: &str, n: u64, warmup: u64) -> Result<(Histogram<u64>, f64), Error> {
    let ends = open::<State, Control>(run_id, "bench-sem-leader", PING, PONG, INBOX_ECHO, INBOX_LEADER)?;
    let exe = std::env::current_exe().map_err(|x| Error::io("find own executable", x))?;
    let mut echo = std::process::Command::new(&exe)
        .args(["bench-peer", "pingpong-semaphore", "--run-id", run_id])
        .spawn()
        .map_err(|source| Error::Spawn { program: exe.display().to_string(), source })?;
    // Until the echo's subscriber is up (its first answer comes back).
    let mut h = super::histogram();
    loop {
        ends.send(crate::bench::pingpong::state_with_tick(u64::MAX - 1))?;
        std::thread::sleep(Duration::from_millis(5));
        if ends.inp.receive().map_err(|x| e("receive", x))?.is_some() {
            break;
        }
    }
    let (wall0, cpu0) = (now_ns(), thread_cpu_ns());
    for i in 0..warmup + n {
        let t0 = now_ns();
        ends.send(crate::bench::pingpong::state_with_tick(i))?;
        let c = ends.next()?;
        let rtt = now_ns() - t0;
        if c.tick != i {
            return Err(Error::Internal(format!("semaphore ping-pong out of order: sent {i}, got {}", c.tick)));
        }
        if i >= warmup {
            h.saturating_record(rtt.max(1));
        }
    }
    let cpu_share = (thread_cpu_ns() - cpu0) as f64 / (now_ns() - wall0).max(1) as f64;
    ends.send(crate::bench::pingpong::state_with_tick(STOP))?;
    let _ = echo.wait();
    Ok((h, cpu_share))
}

/// The echo peer (`supervisor bench-peer pingpong-semaphore`).
pub fn echo(run_id: &str) -> Result<(), Error> {
    common::os::signals::install_child_handlers();
    let ends = open::<Control, State>(run_id, "bench-sem-echo", PONG, PING, INBOX_LEADER, INBOX_ECHO)?;
    let mut reply = Control::default();
    loop {
        let s = ends.next()?;
        if s.tick == STOP || common::os::signals::stop_requested() {
            return Ok(());
        }
        reply.tick = s.tick;
        ends.send(reply)?;
    }
}
