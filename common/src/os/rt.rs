//! `--rt`, in one place: what a loop process asks for (CPU placement by role and wait
//! strategy, `SCHED_FIFO` at [`FIFO_PRIORITY`], `mlockall`, 1 ns timer slack), applying
//! it, and the bits that report what was granted.

use crate::options::{Setup, WaitMode};

/// Real-time settings actually granted to a process (bit set, carried in the samples).
pub const RT_AFFINITY: u32 = 1;
/// `SCHED_FIFO` granted.
pub const RT_FIFO: u32 = 1 << 1;
/// `mlockall` granted.
pub const RT_MLOCK: u32 = 1 << 2;
/// Timer slack of 1 ns granted.
pub const RT_TIMERSLACK: u32 = 1 << 3;
/// The CPU kept from idling (`--keep-awake`, the plant's).
pub const RT_KEEP_AWAKE: u32 = 1 << 4;

/// The `SCHED_FIFO` priority of the loop processes (and of cyclictest in the bench, so
/// the two are compared at the same priority). Below the kernel's threaded IRQs (50 is
/// their default; 80 is above them, which is what a hard loop wants on a quiet host).
pub const FIFO_PRIORITY: i32 = 80;

/// The two loop processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// `plant`.
    Plant,
    /// `controller`.
    Controller,
    /// The supervisor's disturbance injector thread.
    Injector,
}

/// What a process asks for with `--rt`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RtRequest {
    /// Pin to this CPU.
    pub cpu: Option<usize>,
    /// `SCHED_FIFO` priority (1..=99).
    pub fifo_priority: Option<i32>,
    /// Lock all pages (no page faults in the loop).
    pub mlock: bool,
    /// ... and every page mapped later (`MCL_FUTURE`). Not for the injector: it shares
    /// the supervisor process, whose main thread keeps allocating (trace, ledger,
    /// recorder), and with `MCL_FUTURE` each new mapping waits for per-CPU kernel work
    /// that a spinning SCHED_FIFO thread on that CPU starves (seen here: the main
    /// thread stuck in uninterruptible sleep).
    pub mlock_future: bool,
    /// Timer slack 1 ns (the default 50 µs slack would delay every wake-up).
    pub min_timer_slack: bool,
}

impl RtRequest {
    /// What `role` asks for with the wait strategy `wait` on a host with `n_cpus`.
    ///
    /// CPU placement follows the wait strategy. Event-driven, plant and controller take
    /// turns (one always waits for the other), so both go on the last CPU: a wake-up on
    /// the same core is a few µs, across the cores of an idle VM an IPI to a halted vCPU.
    /// The disturbance injector answers the same states, so event-driven it joins them.
    /// Spinning, each needs a core of its own: the plant on the last CPU, the controller
    /// on the one before, the injector (spinning too) on the one before that when there
    /// are three or more; on two CPUs it shares the plant's CPU and waits event-driven
    /// ([`injector_wait`]) one priority above it, so the plant wakes it without crossing
    /// CPUs and the controller's CPU stays the controller's (beside the controller it
    /// missed answers: docs/REALTIME.md). CPU 0 is left to the supervisor's other threads
    /// and the rest of the machine where there are more than two (or three, spinning).
    ///
    /// `cpus` are the CPUs the process may use (its affinity mask, ascending): "last"
    /// is the highest of them, so `taskset -c 0,5-7 supervisor --rt` puts the loop on
    /// 5–7 (docs/REALTIME.md).
    pub fn for_role(role: Role, wait: WaitMode, cpus: &[usize]) -> RtRequest {
        let n_cpus = cpus.len().max(1);
        let last = n_cpus - 1;
        let (index, priority) = match (wait, role) {
            (WaitMode::Event, _) | (WaitMode::Spin, Role::Plant) => (last, FIFO_PRIORITY),
            (WaitMode::Spin, Role::Controller) => (last.saturating_sub(1), FIFO_PRIORITY),
            (WaitMode::Spin, Role::Injector) if n_cpus >= 3 => (last - 2, FIFO_PRIORITY),
            (WaitMode::Spin, Role::Injector) => (last, FIFO_PRIORITY + 1),
        };
        let cpu = cpus.get(index).copied().unwrap_or(index);
        let mlock_future = role != Role::Injector;
        RtRequest { cpu: Some(cpu), fifo_priority: Some(priority), mlock: true, mlock_future, min_timer_slack: true }
    }
}

impl RtRequest {
    /// This request's CPU placement alone.
    pub fn placement_only(self) -> RtRequest {
        RtRequest { cpu: self.cpu, fifo_priority: None, mlock: false, mlock_future: false, min_timer_slack: false }
    }
}

#[cfg(test)]
impl RtRequest {
    fn with_cpu(self, cpu: usize) -> RtRequest {
        RtRequest { cpu: Some(cpu), ..self }
    }
}

/// How the disturbance injector waits for `wait` on a host with `n_cpus`: spinning only
/// where it gets a core of its own (three or more CPUs), event-driven otherwise.
pub fn injector_wait(wait: WaitMode, n_cpus: usize) -> WaitMode {
    match wait {
        WaitMode::Spin if n_cpus >= 3 => WaitMode::Spin,
        _ => WaitMode::Event,
    }
}

/// What `role` of a run with `live` asks for, on a host where it may use `cpus`
/// (`None` when `live` sets nothing up): its request for the run's wait strategy, as
/// much of it as `live.rt_setup()` says, on the run's claimed CPU when it has one
/// (event waits: `live.loop_cpu`).
pub fn request(live: &crate::options::LiveOptions, role: Role, cpus: &[usize]) -> Option<RtRequest> {
    let setup = live.rt_setup();
    if setup == Setup::Off {
        return None;
    }
    let mut request = RtRequest::for_role(role, live.wait, cpus);
    if let (WaitMode::Event, Some(cpu)) = (live.wait, live.loop_cpu) {
        request.cpu = Some(cpu);
    }
    Some(if setup == Setup::Placement { request.placement_only() } else { request })
}

/// The CPUs the loop participants of a run with `live` are placed on, on a host where
/// they may use `cpus` (empty when `live` places nothing).
pub fn loop_cpus(live: &crate::options::LiveOptions, cpus: &[usize]) -> Vec<usize> {
    let mut taken: Vec<usize> = [Role::Plant, Role::Controller, Role::Injector]
        .into_iter()
        .filter_map(|role| request(live, role, cpus).and_then(|r| r.cpu))
        .collect();
    taken.sort_unstable();
    taken.dedup();
    taken
}

/// Whether a loop process sets up real time before it opens its bus (iceoryx2, which
/// starts no thread: set up after the bus, spinning runs missed more: docs/REALTIME.md), or
/// after it (Zenoh). Zenoh starts its runtime's threads when the session opens, and a
/// thread inherits its creator's CPU mask and SCHED_FIFO: a spinning participant would
/// starve the threads that deliver its input. For Zenoh this moves the calling thread
/// off the loop's CPUs first ([`keep_calling_thread_off`]), so the transport's threads
/// inherit an ordinary mask without them; the setup after the bus applies to the
/// calling thread alone (affinity and policy are per thread; `mlockall` covers what is
/// mapped).
pub fn setup_before_the_bus(live: &crate::options::LiveOptions) -> bool {
    if live.transport == crate::os::bus::Transport::Iceoryx2 {
        return true;
    }
    keep_calling_thread_off(live);
    false
}

/// Sets the calling process up for `role` as `live` says (`--rt`, `--pin`); returns
/// the `RT_*` bits actually granted (0 when off).
pub fn setup(live: &crate::options::LiveOptions, role: Role) -> u32 {
    if live.rt_setup() == Setup::Off {
        return 0;
    }
    request(live, role, &allowed_cpus()).map_or(0, |r| apply(&r))
}

/// The CPU an event-driven loop is placed on (`--rt`, `--pin`) when no other run holds
/// it (the first of [`crate::os::cpu_claim::candidates`], which a test keeps equal to this):
/// where the bench puts the floors it compares with such a loop.
pub fn event_loop_cpu() -> usize {
    let cpus = allowed_cpus();
    RtRequest::for_role(Role::Plant, WaitMode::Event, &cpus).cpu.unwrap_or(0)
}

/// Binds the calling thread to `cpu`; whether the kernel took it.
fn bind_calling_thread(cpu: usize) -> bool {
    bind_calling_thread_to(&[cpu])
}

/// Binds the calling thread to the CPUs `cpus`; whether the kernel took it.
fn bind_calling_thread_to(cpus: &[usize]) -> bool {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; we pass its own size, pid 0 is
    // the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &cpu in cpus {
            libc::CPU_SET(cpu, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// The CPUs of `cpus` but the loop's `taken`, where the threads that are not loop
/// participants go; `None` when the loop takes none of them (nothing to keep off) or
/// all of them (nowhere else to go).
pub fn off_the_loop(cpus: &[usize], taken: &[usize]) -> Option<Vec<usize>> {
    let rest: Vec<usize> = cpus.iter().copied().filter(|c| !taken.contains(c)).collect();
    (!rest.is_empty() && rest.len() < cpus.len()).then_some(rest)
}

/// Moves the calling thread (and every thread and process it starts from now on) off
/// the CPUs a run with `live` places its loop on ([`loop_cpus`]), onto the rest of its
/// mask; whether it moved. The supervisor's main thread does this before it starts
/// anything: the trace, the recorder, the status line and the supervision then never
/// run where the plant, the controller and the injector run (under a non-preemptible
/// kernel, `PREEMPT_NONE`, this VM's, a SCHED_FIFO thread woken while such a thread is
/// in a system call, a trace write, waits until it leaves the kernel). A Zenoh loop
/// process does it before it opens its bus ([`setup_before_the_bus`]). Children and
/// the injector thread place themselves on the loop's CPUs afterwards.
pub fn keep_calling_thread_off(live: &crate::options::LiveOptions) -> bool {
    let cpus = allowed_cpus();
    off_the_loop(&cpus, &loop_cpus(live, &cpus)).is_some_and(|rest| bind_calling_thread_to(&rest))
}

/// CPUs this machine is configured with (at most `CPU_SETSIZE`, what a CPU set holds).
pub fn configured_cpus() -> usize {
    // SAFETY: sysconf reads a constant of the system; no memory is passed.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    usize::try_from(n).unwrap_or(1).clamp(1, libc::CPU_SETSIZE as usize)
}

/// The CPUs this process may run on (its affinity mask), ascending.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; sched_getaffinity fills it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is the calling thread; the size is that of the set we pass.
    let ok = unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } == 0;
    let n = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    if !ok {
        return (0..n).collect();
    }
    // SAFETY: CPU_ISSET reads the set we own, for indices below CPU_SETSIZE.
    (0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect()
}

/// Applies `req` to the calling thread/process; returns the `RT_*` bits actually granted
/// (an unprivileged process typically gets affinity and timer slack only).
pub fn apply(req: &RtRequest) -> u32 {
    let mut granted = 0;
    // SAFETY: the libc calls below take plain values or pointers to locals.
    unsafe {
        if req.cpu.is_some_and(bind_calling_thread) {
            granted |= RT_AFFINITY;
        }
        if req.min_timer_slack && libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) == 0 {
            granted |= RT_TIMERSLACK;
        }
        let future = if req.mlock_future { libc::MCL_FUTURE } else { 0 };
        if req.mlock && libc::mlockall(libc::MCL_CURRENT | future) == 0 {
            granted |= RT_MLOCK;
        }
        if let Some(prio) = req.fifo_priority {
            let param = libc::sched_param { sched_priority: prio };
            if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
                granted |= RT_FIFO;
            }
        }
    }
    granted
}

/// The calling thread bound to one CPU until this is dropped, when its previous
/// affinity mask comes back. Processes it spawns meanwhile inherit the binding, which
/// is how the bench puts a leader and its peer on one CPU without telling the peer.
pub struct PinnedThread {
    saved: libc::cpu_set_t,
}

impl PinnedThread {
    /// Binds the calling thread to `cpu`; `None` if the kernel refuses.
    pub fn to(cpu: usize) -> Option<PinnedThread> {
        // SAFETY: a zeroed cpu_set_t is a valid (empty) set.
        let mut saved: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        // SAFETY: sched_getaffinity fills the set we own, of the size we pass, for the
        // calling thread (pid 0).
        let read = unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut saved) } == 0;
        (read && bind_calling_thread(cpu)).then_some(PinnedThread { saved })
    }
}

impl Drop for PinnedThread {
    fn drop(&mut self) {
        // SAFETY: restores the mask read in `to`, for the calling thread.
        unsafe {
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.saved);
        }
    }
}

/// A thread that keeps the calling thread's CPU from idling (`--keep-awake`): it spins
/// at `SCHED_IDLE`, the lowest policy there is, on the CPU it inherits from its creator
/// (a placed loop participant), so any other thread that wakes there preempts it at
/// once. What it buys: an idle CPU halts, and on a VM a halted vCPU is a thread of the
/// host that must be woken before a timer or wake-up reaches the guest; a CPU that never
/// halts takes them directly (what `idle=poll` or disabling C-states does for a whole
/// host, here for the loop's CPU alone). What it costs: that CPU, fully, as the host
/// sees it. Stopped and joined on drop.
pub struct KeepAwake {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl KeepAwake {
    /// Starts the spinner on the CPUs the calling thread may use (one, once placed).
    /// `None` if the thread cannot be made or refused `SCHED_IDLE`.
    pub fn start() -> Option<KeepAwake> {
        use std::sync::atomic::{AtomicBool, Ordering};
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("keep-awake".into())
            .spawn(move || {
                let param = libc::sched_param { sched_priority: 0 };
                // SAFETY: plain values for the calling thread (pid 0).
                let idle = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } == 0;
                let _ = ready_tx.send(idle);
                if !idle {
                    return;
                }
                while !flag.load(Ordering::Relaxed) {
                    std::hint::spin_loop();
                }
            })
            .ok()?;
        let mut awake = KeepAwake { stop, thread: Some(thread) };
        match ready_rx.recv() {
            Ok(true) => Some(awake),
            _ => {
                awake.finish();
                None
            }
        }
    }

    fn finish(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for KeepAwake {
    fn drop(&mut self) {
        self.finish();
    }
}

/// Human-readable `RT_*` bits.
pub fn describe(bits: u32) -> String {
    let names: Vec<&str> = [
        (RT_AFFINITY, "affinity"),
        (RT_FIFO, "SCHED_FIFO"),
        (RT_MLOCK, "mlockall"),
        (RT_TIMERSLACK, "timerslack=1ns"),
        (RT_KEEP_AWAKE, "kept awake"),
    ]
    .iter()
    .filter(|(b, _)| bits & b != 0)
    .map(|(_, n)| *n)
    .collect();
    if names.is_empty() {
        "none".to_owned()
    } else {
        names.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_driven_loops_share_a_core_and_spinners_get_one_each() {
        for n in [2, 4, 8] {
            let cpus: Vec<usize> = (0..n).collect();
            let p = RtRequest::for_role(Role::Plant, WaitMode::Event, &cpus);
            let c = RtRequest::for_role(Role::Controller, WaitMode::Event, &cpus);
            assert_eq!((p.cpu, c.cpu), (Some(n - 1), Some(n - 1)));
            let p = RtRequest::for_role(Role::Plant, WaitMode::Spin, &cpus);
            let c = RtRequest::for_role(Role::Controller, WaitMode::Spin, &cpus);
            assert_eq!((p.cpu, c.cpu), (Some(n - 1), Some(n - 2)));
            assert_eq!(p.fifo_priority, Some(FIFO_PRIORITY));
        }
        assert_eq!(RtRequest::for_role(Role::Controller, WaitMode::Spin, &[0]).cpu, Some(0));
    }

    /// `--pin` is `--rt`'s placement and nothing else: the same CPU for every role and
    /// wait, no priority, no memory lock, no timer slack (each of which needs privileges
    /// or changes more than where the thread runs).
    #[test]
    fn pin_is_the_placement_of_rt_alone() {
        let cpus = [0, 1, 2, 3];
        for role in [Role::Plant, Role::Controller, Role::Injector] {
            for wait in [WaitMode::Event, WaitMode::Spin] {
                let full = RtRequest::for_role(role, wait, &cpus);
                let pin = full.placement_only();
                assert_eq!(pin.cpu, full.cpu);
                assert_eq!(
                    pin,
                    RtRequest {
                        cpu: full.cpu,
                        fifo_priority: None,
                        mlock: false,
                        mlock_future: false,
                        min_timer_slack: false
                    }
                );
            }
        }
        let live = |rt, pin| crate::options::LiveOptions { rt, pin, ..Default::default() };
        assert_eq!(live(false, false).rt_setup(), Setup::Off);
        assert_eq!(live(false, true).rt_setup(), Setup::Placement);
        assert_eq!(live(true, false).rt_setup(), Setup::Full);
        assert_eq!(live(true, true).rt_setup(), Setup::Full);
        assert_eq!(setup(&live(false, false), Role::Plant), 0);
    }

    #[test]
    fn the_supervisors_threads_go_on_every_cpu_but_the_loops() {
        assert_eq!(off_the_loop(&[0, 1], &[1]), Some(vec![0]));
        assert_eq!(off_the_loop(&[0, 1, 2, 3], &[2]), Some(vec![0, 1, 3]));
        assert_eq!(off_the_loop(&[0, 1, 2, 3], &[1, 2, 3]), Some(vec![0]), "spinning: off every loop CPU");
        assert_eq!(off_the_loop(&[3], &[3]), None, "one CPU: nowhere else to go");
        assert_eq!(off_the_loop(&[0, 1], &[0, 1]), None, "the loop takes every CPU");
        assert_eq!(off_the_loop(&[0, 1], &[5]), None, "a loop CPU outside the mask: nothing to keep off");
        assert_eq!(off_the_loop(&[0, 1], &[]), None, "no placement: nothing to keep off");
    }

    /// A claimed loop CPU places every participant of an event-driven run there (with
    /// `--pin`: affinity alone; with `--rt`: everything) and changes nothing for
    /// spinning, whose participants need a CPU each.
    #[test]
    fn a_claimed_cpu_places_event_driven_participants_only() {
        let cpus = [0, 1, 2, 3];
        let live =
            |rt, pin, wait| crate::options::LiveOptions { rt, pin, wait, loop_cpu: Some(2), ..Default::default() };
        for role in [Role::Plant, Role::Controller, Role::Injector] {
            let pinned = request(&live(false, true, WaitMode::Event), role, &cpus).unwrap();
            assert_eq!(pinned, RtRequest::for_role(role, WaitMode::Event, &cpus).placement_only().with_cpu(2));
            let full = request(&live(true, false, WaitMode::Event), role, &cpus).unwrap();
            assert_eq!(full, RtRequest::for_role(role, WaitMode::Event, &cpus).with_cpu(2));
            let spin = request(&live(true, false, WaitMode::Spin), role, &cpus).unwrap();
            assert_eq!(spin, RtRequest::for_role(role, WaitMode::Spin, &cpus), "spinning ignores the claim");
            assert_eq!(request(&live(false, false, WaitMode::Event), role, &cpus), None);
        }
    }

    /// The binding holds while the guard lives, and the previous mask comes back on drop.
    #[test]
    fn a_pinned_thread_gets_its_mask_back() {
        std::thread::spawn(|| {
            let before = allowed_cpus();
            let cpu = *before.last().unwrap();
            {
                let _pin = PinnedThread::to(cpu).expect("affinity to an allowed CPU");
                assert_eq!(allowed_cpus(), vec![cpu]);
            }
            assert_eq!(allowed_cpus(), before);
        })
        .join()
        .unwrap();
    }

    /// The spinner runs at SCHED_IDLE on the creator's CPU, and stops on drop.
    #[test]
    fn keep_awake_spins_at_idle_policy_on_the_creators_cpu_until_dropped() {
        std::thread::spawn(|| {
            let cpu = *allowed_cpus().last().unwrap();
            let _pin = PinnedThread::to(cpu).unwrap();
            let awake = KeepAwake::start().expect("SCHED_IDLE needs no privileges");
            let tid = {
                // The spinner is the process's thread named keep-awake.
                let tasks = std::fs::read_dir("/proc/self/task").unwrap();
                tasks
                    .flatten()
                    .find(|t| std::fs::read_to_string(t.path().join("comm")).is_ok_and(|c| c.trim() == "keep-awake"))
                    .map(|t| t.file_name().to_string_lossy().parse::<i32>().unwrap())
                    .expect("a keep-awake thread")
            };
            // SAFETY: reads the policy of a thread of this process.
            assert_eq!(unsafe { libc::sched_getscheduler(tid) }, libc::SCHED_IDLE);
            let status = std::fs::read_to_string(format!("/proc/self/task/{tid}/status")).unwrap();
            let allowed = status.lines().find(|l| l.starts_with("Cpus_allowed_list:")).unwrap();
            assert_eq!(allowed.split_whitespace().last().unwrap(), cpu.to_string(), "{allowed}");
            drop(awake);
            assert!(!std::path::Path::new(&format!("/proc/self/task/{tid}")).exists(), "joined on drop");
        })
        .join()
        .unwrap();
    }

    #[test]
    fn placement_stays_inside_the_affinity_mask() {
        // `taskset -c 0,5-7`: the loop goes on the isolated 5-7, never on 1-4.
        let cpus = [0, 5, 6, 7];
        let at = |r, w| RtRequest::for_role(r, w, &cpus).cpu.unwrap();
        assert_eq!(at(Role::Plant, WaitMode::Spin), 7);
        assert_eq!(at(Role::Controller, WaitMode::Spin), 6);
        assert_eq!(at(Role::Injector, WaitMode::Spin), 5);
        assert_eq!(at(Role::Injector, WaitMode::Event), 7);
        assert!(!allowed_cpus().is_empty());
    }

    #[test]
    fn the_injector_joins_the_loop_event_driven_and_gets_its_own_core_spinning_where_there_is_one() {
        assert_eq!(RtRequest::for_role(Role::Injector, WaitMode::Event, &[0, 1]).cpu, Some(1));
        let i = RtRequest::for_role(Role::Injector, WaitMode::Spin, &[0, 1, 2, 3]);
        assert_eq!((i.cpu, i.fifo_priority), (Some(1), Some(FIFO_PRIORITY)));
        let i = RtRequest::for_role(Role::Injector, WaitMode::Spin, &[0, 1]);
        let p = RtRequest::for_role(Role::Plant, WaitMode::Spin, &[0, 1]);
        let c = RtRequest::for_role(Role::Controller, WaitMode::Spin, &[0, 1]);
        assert_eq!(i.cpu, p.cpu, "two CPUs: beside the plant, which wakes it");
        assert_ne!(i.cpu, c.cpu, "... leaving the spinning controller its CPU");
        assert!(i.fifo_priority > p.fifo_priority, "... above the plant, since it blocks");
        assert_eq!(injector_wait(WaitMode::Spin, 2), WaitMode::Event, "... not spinning");
        assert_eq!(injector_wait(WaitMode::Spin, 3), WaitMode::Spin);
        assert_eq!(injector_wait(WaitMode::Event, 8), WaitMode::Event);
    }

    #[test]
    fn describe_names_each_granted_bit() {
        assert_eq!(describe(0), "none");
        assert_eq!(describe(RT_AFFINITY | RT_MLOCK), "affinity, mlockall");
    }
}
