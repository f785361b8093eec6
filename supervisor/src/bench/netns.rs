//! `supervisor bench --netns`: the loop over Zenoh across two network namespaces joined
//! by a veth pair, plant and supervisor in one, the controller in the other (started as
//! on a second host, `--remote-controller`), realtime at each bench rate, without and
//! with added delay (`supervisor relay` in the controller's namespace, since this
//! kernel has no netem). Needs root and iproute2; the namespaces are removed by a guard.

use std::process::{Child, Command, Stdio};

use common::error::Error;
use serde::Serialize;

use common::config::ExperimentArgs;
use common::options::Transport;

use super::Stats;
use crate::run::args::LiveArgs;
use crate::run::child::ChildRun;

/// One realtime run across the namespaces.
#[derive(Debug, Clone, Serialize)]
pub struct NetnsRun {
    /// Rate [Hz].
    pub rate: f64,
    /// Added one-way delay, each direction [ms] (0: no relay).
    pub delay_ms: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Sense → actuate.
    pub sense_to_actuate: Stats,
    /// Control misses / ticks.
    pub miss_rate: f64,
    /// Disturbance misses / ticks.
    pub disturbance_miss_rate: f64,
    /// The fault the run ended with, if any (a run past its budget may end hung).
    pub fault: Option<String>,
}

const SUPERVISOR_IP: &str = "10.231.1.1";
const CONTROLLER_IP: &str = "10.231.1.2";

/// The two namespaces and their veth pair; removed on drop.
struct Hosts {
    ns: [String; 2],
}

fn ip(args: &str) -> Result<(), Error> {
    let out = Command::new("ip")
        .args(args.split_whitespace())
        .output()
        .map_err(|e| Error::io("run `ip` (iproute2, needed by --netns)", e))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(Error::Internal(format!(
            "--netns: `ip {args}` failed (needs root): {}",
            String::from_utf8_lossy(&out.stderr).trim()
        )))
    }
}

impl Hosts {
    fn new() -> Result<Hosts, Error> {
        let id = std::process::id();
        let hosts = Hosts { ns: [format!("cmm-bench-s{id}"), format!("cmm-bench-c{id}")] };
        let (s, c, v) = (&hosts.ns[0], &hosts.ns[1], id % 100_000);
        ip(&format!("netns add {s}"))?;
        ip(&format!("netns add {c}"))?;
        ip(&format!("link add bs{v} netns {s} type veth peer name bc{v} netns {c}"))?;
        ip(&format!("-n {s} addr add {SUPERVISOR_IP}/30 dev bs{v}"))?;
        ip(&format!("-n {c} addr add {CONTROLLER_IP}/30 dev bc{v}"))?;
        for (ns, dev) in [(s, format!("bs{v}")), (c, format!("bc{v}"))] {
            ip(&format!("-n {ns} link set {dev} up"))?;
            ip(&format!("-n {ns} link set lo up"))?;
        }
        Ok(hosts)
    }

    /// `program args` inside namespace `i`.
    fn spawn(&self, i: usize, program: &std::path::Path, args: &[String]) -> Result<Child, Error> {
        Command::new("ip")
            .args(["netns", "exec", &self.ns[i]])
            .arg(program)
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| Error::io("start a process in a network namespace", e))
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in &self.ns {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

/// Ends a helper process (controller, relay) of a run.
fn end(mut c: Child) {
    let _ = c.kill();
    let _ = c.wait();
}

/// The supervisor's run of one rate: the user's experiment at `rate` for `seconds`,
/// over Zenoh, listening on the supervisor's namespace address, waiting for the
/// controller of the other namespace (as data, like every child run).
fn supervisor_run(experiment: &ExperimentArgs, rate: f64, seconds: f64, listen: &str, run_id: &str) -> ChildRun {
    ChildRun {
        experiment: ExperimentArgs { rate: Some(rate), duration: Some(seconds), ..experiment.clone() },
        live: LiveArgs {
            transport: Transport::Zenoh,
            remote_controller: true,
            listen: Some(listen.to_owned()),
            run_id: Some(run_id.to_owned()),
            hang_timeout_ms: 10_000,
            // The namespaces are the bench's own, made for this run: nobody else reaches them.
            insecure: true,
            ..LiveArgs::default()
        },
        record: None,
        viewer: None,
    }
}

/// Runs every rate × delay of `experiment`.
pub fn run(
    experiment: &ExperimentArgs,
    rates: &[f64],
    seconds: f64,
    delays_ms: &[f64],
) -> Result<Vec<NetnsRun>, Error> {
    let hosts = Hosts::new()?;
    let exe = std::env::current_exe().map_err(|e| Error::io("find own executable", e))?;
    let controller = exe.with_file_name("controller");
    let listen = format!("tcp/{SUPERVISOR_IP}:7447");
    let mut rows = Vec::new();
    for &rate in rates {
        for &delay_ms in delays_ms {
            let run_id = format!("benchns{}", std::process::id());
            let relay = if delay_ms > 0.0 {
                let routes =
                    [format!("tcp/127.0.0.1:9001={listen}"), format!("tcp/127.0.0.1:9002=tcp/{SUPERVISOR_IP}:7448")];
                let mut a = vec!["relay".to_string(), "--delay-ms".into(), delay_ms.to_string()];
                for r in routes {
                    a.extend(["--route".into(), r]);
                }
                Some(hosts.spawn(1, &exe, &a)?)
            } else {
                None
            };
            let sup = supervisor_run(experiment, rate, seconds, &listen, &run_id).start(Some(&hosts.ns[0]))?;
            // The controller joins as on another host, by the command its user types.
            let connect: Vec<String> = if relay.is_some() {
                ["--connect", "tcp/127.0.0.1:9001", "--plant", "tcp/127.0.0.1:9002"].map(String::from).to_vec()
            } else {
                vec!["--connect".into(), listen.clone()]
            };
            let mut c = vec!["--transport".to_string(), "zenoh".into(), "--run-id".into(), run_id.clone()];
            c.extend(connect);
            let ctl = hosts.spawn(1, &controller, &c)?;
            let finished = sup.finish()?;
            end(ctl);
            if let Some(r) = relay {
                end(r);
            }
            let s = finished.summary.ok_or_else(|| {
                Error::Internal(format!("--netns run at {rate} Hz, {delay_ms} ms: no summary: {}", finished.stderr))
            })?;
            let ticks = s.tracking.ticks;
            let per_tick = |n: u64| n as f64 / (ticks.max(1)) as f64;
            rows.push(NetnsRun {
                rate,
                delay_ms,
                ticks,
                sense_to_actuate: Stats::of_summary(&s, "sense_to_actuate")?,
                miss_rate: per_tick(s.misses.control),
                disturbance_miss_rate: per_tick(s.misses.disturbance),
                fault: s.fault.as_ref().map(|f| f.message.clone()),
            });
        }
    }
    Ok(rows)
}
