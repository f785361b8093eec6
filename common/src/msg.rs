//! The samples the processes exchange over iceoryx2. Every payload is `#[repr(C)]`,
//! `ZeroCopySend`, and carries a versioned type name, so a stale binary fails to connect
//! instead of misreading. They are also `bytemuck::Pod` (checked at compile time: no
//! padding, every bit pattern valid), so a byte view of them needs no `unsafe`. Stamps
//! are `CLOCK_MONOTONIC` nanoseconds (comparable across processes on one host); a stamp
//! of 0 means "not measured".

use iceoryx2::prelude::*;

/// Plant flag: the plant is in its safe state (actuator force zero).
pub const FLAG_SAFE_STATE: u32 = 1;
/// Plant flag: the control sample for the previous tick missed its deadline.
pub const FLAG_MISS: u32 = 1 << 1;
/// Plant flag: the disturbance sample for the previous tick missed its deadline.
pub const FLAG_DISTURBANCE_MISS: u32 = 1 << 2;
/// Plant flag: the previous tick started more than one period late (the host did not
/// run the plant in time).
pub const FLAG_OVERRUN: u32 = 1 << 3;
/// Plant flag: the run is over; this sample only closes the previous tick.
pub const FLAG_FINAL: u32 = 1 << 4;

/// `State_k`: the plant at `t_k`, and what happened over the previous tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("cmm::State/v4")]
pub struct State {
    /// `k`.
    pub tick: u64,
    /// `t_k = k·T` [s].
    pub t: f64,
    /// `q_k`.
    pub q: [f64; 3],
    /// `q'_k`.
    pub dq: [f64; 3],
    /// `q''` at `t_k⁻` (inputs of the previous step held).
    pub ddq: [f64; 3],
    /// The control force applied over `[t_{k−1}, t_k)`.
    pub applied_tau: [f64; 3],
    /// The disturbance applied over `[t_{k−1}, t_k)`.
    pub applied_d: [f64; 3],
    /// Tick of the control sample that was applied over `[t_{k−1}, t_k)` (`u64::MAX`:
    /// none yet, or the safe state).
    pub applied_control_tick: u64,
    /// Tick of the disturbance sample applied over `[t_{k−1}, t_k)` (`u64::MAX`: none).
    pub applied_disturbance_tick: u64,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// `rt::RT_*` bits granted to the plant.
    pub rt_granted: u32,
    /// When this sample was published.
    pub publish_ns: u64,
    /// Previous tick: actual wake − deadline [ns] (realtime clock; 0 in lockstep).
    pub prev_wake_lateness_ns: i64,
    /// Previous tick: wake time [ns] (for the period jitter).
    pub prev_wake_ns: u64,
    /// Previous tick: `State` published → control held [ns] (0 on a miss).
    pub prev_sense_to_actuate_ns: u64,
    /// Previous tick: `State` published → disturbance held [ns] (0 if none/missed).
    pub prev_disturbance_latency_ns: u64,
    /// Deadline misses so far (control).
    pub misses: u64,
    /// Disturbance deadline misses so far.
    pub disturbance_misses: u64,
    /// Longest run of consecutive control misses so far.
    pub longest_miss_run: u64,
    /// Overruns so far (ticks started more than a period late).
    pub overruns: u64,
    /// Control samples rejected so far (non-finite or beyond the force limit).
    pub rejected: u64,
    /// Disturbance samples rejected so far (non-finite or beyond the bound D).
    pub rejected_disturbances: u64,
    /// The newest change the plant scheduled (`tuning.rs`; 0: none): before acting on
    /// this state a reader takes every `Tune` up to it from `cmm/tune/applied`.
    pub tuning_epoch: u64,
    /// The tick from which that change is in force.
    pub tuning_tick: u64,
}

/// `Control_k`: the controller's answer to `State_k`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("cmm::Control/v2")]
pub struct Control {
    /// The tick this answers.
    pub tick: u64,
    /// `u_k`.
    pub tau: [f64; 3],
    /// The sliding variable (IV.C: component 0).
    pub s: [f64; 3],
    /// The estimates used for `tau` (before this tick's update).
    pub estimates: [f64; 10],
    /// Time spent computing the law [ns].
    pub compute_ns: u64,
    /// When `State_k` was taken off the bus.
    pub receive_ns: u64,
    /// `State_k` published → taken off the bus here: the state's one-way latency.
    pub state_latency_ns: u64,
    /// When this sample was published (stamped just before sending).
    pub publish_ns: u64,
    /// `rt::RT_*` bits granted to the controller.
    pub rt_granted: u32,
    /// Padding, always 0 (keeps the layout explicit).
    pub reserved: u32,
}

/// `Disturbance_k`: the supervisor's `d_k = d(q_k, q'_k, t_k)`, `‖d_k‖₂ ≤ D`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("cmm::Disturbance/v1")]
pub struct Disturbance {
    /// The tick this belongs to.
    pub tick: u64,
    /// `d_k`.
    pub d: [f64; 3],
}

/// Longest change [`Tune`] carries, as JSON.
pub const TUNE_BYTES: usize = 1024;

/// A change of a running loop (`common::tuning::Change` as JSON, one definition): asked
/// of the plant by the supervisor (`tick`: the one asked, [`TUNE_NEXT`] for the next),
/// and announced by the plant to every reader with the tick it takes effect.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("cmm::Tune/v1")]
pub struct Tune {
    /// 1 for the run's first change, then 2, ...
    pub epoch: u64,
    /// The tick it is asked for, or from which it is in force.
    pub tick: u64,
    /// Bytes of `json` used.
    pub len: u64,
    /// The change, as JSON.
    pub json: [u8; TUNE_BYTES],
}

/// `Tune::tick` of a request for the next tick.
pub const TUNE_NEXT: u64 = u64::MAX;

impl Default for Tune {
    fn default() -> Self {
        bytemuck::Zeroable::zeroed()
    }
}
