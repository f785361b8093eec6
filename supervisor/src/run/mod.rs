//! The main job: a run of the loop, live (`live`: plant and controller as processes,
//! supervised) or in one process (`sim`), its flags, outputs and report.

pub mod args;
pub mod child;
pub mod children;
pub mod injector;
pub mod ledger;
pub mod live;
pub mod outputs;
pub mod progress;
pub mod report;
pub mod run_guard;
pub mod sim;
pub mod status;
pub mod subscribe_last;
pub mod supervision;
pub mod tune_server;
