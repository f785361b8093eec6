//! `common`: everything the cmm-loop processes must agree on.
//!
//! The paper's model ([`model`]), trajectories, the three adaptive laws ([`control`]),
//! bounded disturbances, the RK4 integrator, the simulated machine, the single-process
//! reference loop ([`sim`]), the experiment configuration, and the trace and metrics
//! every run writes.

pub mod bus;
pub mod clock;
pub mod config;
pub mod control;
pub mod cpu_claim;
pub mod disturbance;
pub mod divergence;
pub mod error;
pub mod exit;
pub mod integrate;
pub mod live;
pub mod machine;
pub mod metrics;
pub mod model;
pub mod msg;
pub mod plant_policy;
pub mod rt;
pub mod run_claim;
pub mod sensor;
pub mod signals;
pub mod sim;
pub mod summary;
pub mod timing_faults;
pub mod trace;
pub mod trajectory;
pub mod user_dir;
pub mod version;

pub use nalgebra;
