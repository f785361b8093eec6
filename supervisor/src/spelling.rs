//! How values are spelled on the command line, in files and in one-line descriptions.

use common::config::Experiment;

/// The name a value has on the command line and in files (its serde name).
pub fn kebab<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|j| j.as_str().map(str::to_owned)).unwrap_or_default()
}

/// One line naming the experiment.
pub fn exp_line(exp: &Experiment) -> String {
    format!(
        "{} law, D = {}, {} profile, {} Hz for {} s",
        kebab(&exp.controller),
        exp.disturbance,
        kebab(&exp.profile),
        exp.rate,
        exp.duration
    )
}
