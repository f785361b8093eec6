//! `common`: everything the cmm-loop processes must agree on, in three layers.
//!
//! - The pure core: the paper's model ([`model`]), trajectories, the three adaptive laws
//!   ([`control`]), bounded disturbances, the RK4 integrator, the simulated machine and
//!   its sensor, the plant's safety policy, the single-process reference loop ([`sim`]),
//!   divergence checks, metrics, the experiment configuration and the trace. Plain
//!   values in, plain values out.
//! - The OS layer ([`os`]): transports, clock, real-time setup, signals, claims.
//! - The vocabulary both use and every process shares: the bus messages ([`msg`]), the
//!   live options ([`options`]), the child spec ([`spec`]), the run summary
//!   ([`summary`]), errors and exit codes, the build identity.

// The pure core.
pub mod config;
pub mod control;
pub mod disturbance;
pub mod divergence;
pub mod identifiability;
pub mod integrate;
pub mod machine;
pub mod metrics;
pub mod model;
pub mod nap;
pub mod observer;
pub mod plant_policy;
pub mod replay;
pub mod sensor;
pub mod sim;
pub mod timing_faults;
pub mod trace;
pub mod trajectory;
pub mod tuning;

// The OS layer.
pub mod os;

// The shared vocabulary.
pub mod command_line;
pub mod error;
pub mod exit;
pub mod msg;
pub mod options;
pub mod spec;
pub mod summary;
pub mod version;

pub use nalgebra;
