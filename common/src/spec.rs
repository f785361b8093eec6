//! The spec the supervisor hands to its children (`<role> --spec JSON`), so all three
//! processes run the same experiment with the same options and build.

use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, Experiment};
use crate::options::LiveOptions;

/// What a child process is started with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spec {
    /// The run id (iceoryx2 prefix).
    pub run_id: String,
    /// The experiment.
    pub experiment: Experiment,
    /// The live options.
    pub live: LiveOptions,
    /// A restarted controller resumes from these estimates (the last it published).
    pub resume_estimates: Option<[f64; crate::control::MAX_ESTIMATES]>,
    /// The supervisor's build ([`crate::version::build`]); a child of another build
    /// refuses the spec (absent in a spec of a build before this field: refused too).
    #[serde(default)]
    pub build: String,
    /// With `transport = zenoh`: the run's two listening addresses.
    #[serde(default)]
    pub net: Option<crate::os::bus::net::Rendezvous>,
    /// The controller is started by hand on another host (the plant waits longer for it).
    #[serde(default)]
    pub remote_controller: bool,
    /// The changes the run made so far (`tuning.rs`): a restarted controller takes them.
    #[serde(default)]
    pub tuning: Vec<crate::tuning::Applied>,
}

impl Spec {
    /// How long the plant waits for its readers before tick 0 [ns]: a controller
    /// started by hand on another host gets two minutes.
    pub fn connect_timeout_ns(&self) -> u64 {
        use crate::options::{CONNECT_TIMEOUT_MS, REMOTE_CONNECT_TIMEOUT_MS};
        1_000_000 * if self.remote_controller { REMOTE_CONNECT_TIMEOUT_MS } else { CONNECT_TIMEOUT_MS }
    }
}

impl Spec {
    /// The spec of a run of this build.
    pub fn new(run_id: &str, experiment: Experiment, live: LiveOptions) -> Spec {
        Spec {
            run_id: run_id.to_owned(),
            experiment,
            live,
            resume_estimates: None,
            build: crate::version::build().to_owned(),
            net: None,
            remote_controller: false,
            tuning: Vec::new(),
        }
    }

    /// Where process `peer` of this run meets the others.
    pub fn route(&self, peer: crate::os::bus::net::Peer) -> crate::os::bus::Route {
        crate::os::bus::Route {
            run_id: self.run_id.clone(),
            net: self.net.as_ref().map(|r| r.links(peer)),
            hold: crate::os::bus::hold_of_run(self.experiment.rate, self.experiment.ticks(), self.live.clock),
        }
    }

    /// Refuses a spec written by a supervisor of another build (`ours_as`: this
    /// process's name, for the message).
    pub fn check_build(&self, ours_as: &str) -> Result<(), crate::error::Error> {
        crate::version::check("supervisor", &self.build, ours_as)
    }

    /// One JSON argument; floats round-trip exactly.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a spec always serialises")
    }

    /// Parses [`Spec::to_json`] and validates every field.
    pub fn from_json(s: &str) -> Result<Spec, ConfigError> {
        let spec: Spec = serde_json::from_str(s).map_err(|e| ConfigError {
            field: "--spec".into(),
            value: abbreviate(s),
            accepted: format!("the JSON the supervisor passes ({e})"),
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Checks every field as the supervisor's flags are checked.
    pub fn validate(&self) -> Result<(), ConfigError> {
        crate::os::bus::validate_run_id(&self.run_id)?;
        self.experiment.validate()?;
        self.live.validate(crate::os::rt::configured_cpus())?;
        if (self.live.transport == crate::os::bus::Transport::Zenoh) != self.net.is_some() {
            return Err(ConfigError {
                field: "--spec net".into(),
                value: format!("{:?}", self.net),
                accepted: "the run's addresses exactly when the transport is zenoh".into(),
            });
        }
        if let Some(r) = &self.net {
            crate::os::bus::net::parse_locator("--spec net.supervisor", &r.supervisor)?;
            crate::os::bus::net::parse_locator("--spec net.plant", &r.plant)?;
        }
        if let Some(est) = &self.resume_estimates {
            if est.iter().any(|v| !v.is_finite()) {
                let value = est.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",");
                return Err(ConfigError {
                    field: "--spec resume_estimates".into(),
                    value,
                    accepted: "finite estimates".into(),
                });
            }
        }
        Ok(())
    }
}

/// At most 60 characters of `s`, for an error line.
fn abbreviate(s: &str) -> String {
    let one_line = s.replace('\n', " ");
    match one_line.char_indices().nth(60) {
        Some((i, _)) => format!("{}…", &one_line[..i]),
        None => one_line,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::config::{EstimateSpec, ExperimentArgs};
    use proptest::prelude::*;

    /// A spec says Zenoh exactly when it carries the run's addresses, and those are
    /// locators; a Zenoh spec survives JSON with its addresses, and each peer's route
    /// comes from them.
    #[test]
    fn a_zenoh_spec_carries_its_addresses_and_only_it_does() {
        use crate::os::bus::net::{Peer, Rendezvous};
        use crate::os::bus::Transport;
        let exp = ExperimentArgs { duration: Some(0.1), ..Default::default() }.resolve().unwrap();
        let zenoh = LiveOptions { transport: Transport::Zenoh, ..LiveOptions::default() };
        let r = Rendezvous {
            supervisor: "tcp/10.0.0.1:7447".into(),
            plant: "tcp/10.0.0.1:7448".into(),
            lossless: false,
            who: None,
            files: Default::default(),
        };
        let spec = Spec { net: Some(r.clone()), ..Spec::new("z", exp.clone(), zenoh) };
        let back = Spec::from_json(&spec.to_json()).unwrap();
        assert_eq!(back, spec);
        assert_eq!(back.route(Peer::Controller).net.unwrap().connect, vec![r.supervisor.clone(), r.plant.clone()]);
        assert_eq!(Spec::new("s", exp.clone(), LiveOptions::default()).route(Peer::Plant).net, None, "shared memory");
        let field = |s: &Spec| Spec::from_json(&s.to_json()).unwrap_err().field;
        assert_eq!(field(&Spec::new("z", exp.clone(), zenoh)), "--spec net", "zenoh without addresses");
        let shm_with_net = Spec { net: Some(r.clone()), ..Spec::new("s", exp.clone(), LiveOptions::default()) };
        assert_eq!(field(&shm_with_net), "--spec net", "addresses without zenoh");
        let bad = Rendezvous { plant: "10.0.0.1:7448".into(), ..r };
        assert_eq!(field(&Spec { net: Some(bad), ..Spec::new("z", exp, zenoh) }), "--spec net.plant");
    }

    proptest! {
        /// The spec the children get reproduces every float bit for bit: the processes
        /// must compute with exactly the supervisor's numbers.
        #[test]
        fn spec_json_round_trips_bit_for_bit(d in 0.0f64..1e3, rate in 1.0f64..1e5, f in -2.0f64..2.0, lambda in 1e-3f64..1e3) {
            let exp = ExperimentArgs {
                disturbance: Some(d),
                rate: Some(rate),
                duration: Some(1.0),
                initial_estimate: Some(EstimateSpec::Fraction(f)),
                lambda: Some(lambda),
                ..Default::default()
            }
            .resolve()
            .unwrap();
            let live = LiveOptions::default();
            let spec =
                Spec { resume_estimates: Some([f * 0.1; crate::control::MAX_ESTIMATES]), ..Spec::new("x", exp, live) };
            let back = Spec::from_json(&spec.to_json()).unwrap();
            prop_assert_eq!(back.to_json(), spec.to_json());
            let bits = |s: &Spec| s.experiment.initial_estimate.iter().chain(s.resume_estimates.as_ref().unwrap()).map(|v| v.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&back), bits(&spec));
            prop_assert_eq!(back.experiment.rate.to_bits(), spec.experiment.rate.to_bits());
            prop_assert_eq!(back.experiment.phi.to_bits(), spec.experiment.phi.to_bits());
        }
    }
}
