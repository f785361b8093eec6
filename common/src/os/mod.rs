//! The OS layer: what touches the host. The transports (`bus`: iceoryx2 shared memory,
//! futex inboxes, Zenoh), the clock, real-time setup (`rt`), signals, the claims on run
//! ids and CPUs, and this user's private directory. The pure core (model, laws, `sim`,
//! policies, configuration, messages) never imports from here.

pub mod bus;
pub mod clock;
pub mod cpu_claim;
pub mod rt;
pub mod run_claim;
pub mod signals;
pub mod user_dir;
