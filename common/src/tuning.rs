//! Changing a run's parameters from a chosen tick: the one definition of a change
//! (`supervisor tune`'s flags and `supervisor sim --schedule`'s TOML entries), how it is
//! validated (exactly as the flags it mirrors: the experiment is resolved again with the
//! change over it), and how every part of a loop switches at the same tick ([`Tuned`]).
//! Pure: plain values in, plain values out.

use std::collections::VecDeque;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::{bad, list, report_kebab as kebab, Adaptation, ConfigError, Experiment};
use crate::control::{ControlLaw, Law};
use crate::disturbance::{Disturbance, Profile};

/// What a change may set, and from when. Every field left out keeps its value in force
/// (in particular φ does not follow a new D: give `--phi` with it for the robust law).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct Change {
    /// From this tick on [default: the next tick the plant starts]
    #[arg(long, value_name = "K", conflicts_with = "at_time")]
    pub at_tick: Option<u64>,
    /// From the tick at this time on (rounded to the nearest tick) [s]
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub at_time: Option<f64>,
    /// Diagonal of K_d: one value (k_d I) or three
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub kd: Option<Vec<f64>>,
    /// Adaptation gains: 10 diagonal entries of Γ (multi-input, robust) or one γ
    /// (single-input)
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub gamma: Option<Vec<f64>>,
    /// λ of the sliding surface
    #[arg(long, allow_negative_numbers = true)]
    pub lambda: Option<f64>,
    /// Boundary layer φ ≥ 0 of the robust law
    #[arg(long, allow_negative_numbers = true)]
    pub phi: Option<f64>,
    /// Sliding gain k of the single-input law
    #[arg(long, allow_negative_numbers = true)]
    pub k: Option<f64>,
    /// σ ≥ 0 of the leakage
    #[arg(long, allow_negative_numbers = true)]
    pub sigma: Option<f64>,
    /// Disturbance bound D ≥ 0 [N] (a run started with D > 0: it has an injector)
    #[arg(long, value_name = "D", allow_negative_numbers = true)]
    pub disturbance: Option<f64>,
    /// Disturbance profile
    #[arg(long, value_enum)]
    pub profile: Option<Profile>,
    /// `off` freezes the estimates where they are; `on` lets them adapt again
    #[arg(long, value_enum)]
    pub adaptation: Option<Adaptation>,
}

impl Change {
    /// Whether the change sets nothing (only a tick, or not even that).
    pub fn is_empty(&self) -> bool {
        Change { at_tick: None, at_time: None, ..self.clone() } == Change::default()
    }

    /// Refuses a change that sets nothing.
    pub fn check_not_empty(&self) -> Result<(), ConfigError> {
        if self.is_empty() {
            return Err(bad(
                "change",
                "(nothing)",
                "at least one of --kd --gamma --lambda --phi --k --sigma --disturbance --profile --adaptation",
            ));
        }
        Ok(())
    }

    /// The experiment in force after this change over `exp`: `exp`'s own flags with
    /// the change's over them, resolved again, so every value gets exactly the
    /// validation of its flag. `injected`: the run has a disturbance injector (it
    /// started with D > 0); without one, D cannot become positive.
    pub fn over(&self, exp: &Experiment, injected: bool) -> Result<Experiment, ConfigError> {
        self.check_not_empty()?;
        let mut args = exp.to_args();
        let c = self.clone();
        args.kd = c.kd.or(args.kd);
        args.gamma = c.gamma.or(args.gamma);
        args.lambda = c.lambda.or(args.lambda);
        args.phi = c.phi.or(args.phi);
        args.k = c.k.or(args.k);
        args.sigma = c.sigma.or(args.sigma);
        args.disturbance = c.disturbance.or(args.disturbance);
        args.profile = c.profile.or(args.profile);
        args.adaptation = c.adaptation.or(args.adaptation);
        let next = args.resolve()?;
        if !injected && next.disturbance > 0.0 {
            return Err(bad(
                "--disturbance",
                next.disturbance,
                "0 in a run started without a disturbance (it has no injector): start the run with --disturbance > 0",
            ));
        }
        Ok(next)
    }

    /// The tick the change asks for (`None`: the next), checked to lie inside `exp`'s run
    /// after tick 0 (tick 0 runs what the run was started with).
    pub fn requested_tick(&self, exp: &Experiment) -> Result<Option<u64>, ConfigError> {
        let n = exp.ticks();
        let tick = match (self.at_tick, self.at_time) {
            (Some(_), Some(_)) => return Err(bad("--at-time", "(with --at-tick)", "one of --at-tick and --at-time")),
            (Some(k), None) => k,
            (None, Some(t)) => {
                if !(t.is_finite() && t > 0.0) {
                    return Err(bad("--at-time", t, "a time > 0 inside the run [s]"));
                }
                (t * exp.rate).round() as u64
            }
            (None, None) => return Ok(None),
        };
        if tick == 0 || tick >= n {
            let what = if self.at_tick.is_some() { "--at-tick" } else { "--at-time" };
            let given = self.at_tick.map_or_else(|| self.at_time.unwrap_or_default().to_string(), |k| k.to_string());
            return Err(bad(what, given, &format!("a tick in 1..{n} (the run's ticks after the first)")));
        }
        Ok(Some(tick))
    }

    /// The change as the flags that set it, for events and messages
    /// (`--kd 30,30,30 --disturbance 5`).
    pub fn flags(&self) -> String {
        let mut out = Vec::new();
        let mut num = |name: &str, v: Option<f64>| {
            if let Some(v) = v {
                out.push(format!("--{name} {v}"));
            }
        };
        num("lambda", self.lambda);
        num("phi", self.phi);
        num("k", self.k);
        num("sigma", self.sigma);
        num("disturbance", self.disturbance);
        if let Some(v) = &self.kd {
            out.push(format!("--kd {}", list(v)));
        }
        if let Some(v) = &self.gamma {
            out.push(format!("--gamma {}", list(v)));
        }
        if let Some(p) = self.profile {
            out.push(format!("--profile {}", kebab(&p)));
        }
        if let Some(a) = self.adaptation {
            out.push(format!("--adaptation {}", kebab(&a)));
        }
        out.join(" ")
    }

    /// This change fixed at `tick` (as acknowledged, and as a schedule entry).
    pub fn at(&self, tick: u64) -> Change {
        Change { at_tick: Some(tick), at_time: None, ..self.clone() }
    }
}

impl Change {
    /// The change as the bus carries it (`msg::Tune`, its JSON inside).
    pub fn to_wire(&self, epoch: u64, tick: u64) -> Result<crate::msg::Tune, ConfigError> {
        let json = serde_json::to_vec(self).expect("a change always serialises");
        if json.len() > crate::msg::TUNE_BYTES {
            return Err(bad("change", self.flags(), &format!("at most {} bytes as JSON", crate::msg::TUNE_BYTES)));
        }
        let mut t = crate::msg::Tune { epoch, tick, len: json.len() as u64, ..Default::default() };
        t.json[..json.len()].copy_from_slice(&json);
        Ok(t)
    }

    /// The change in a `msg::Tune` (any bytes: a bad one is an error, never a panic).
    pub fn from_wire(t: &crate::msg::Tune) -> Result<Change, ConfigError> {
        let bytes = t.json.get(..t.len as usize).ok_or_else(|| bad("tune sample", t.len, "a length ≤ 1024"))?;
        serde_json::from_slice(bytes).map_err(|e| bad("tune sample", t.epoch, &format!("a change as JSON ({e})")))
    }
}

/// A change a live run acknowledged (or a `sim --schedule` applied): the tick from
/// which it was in force, in order; `epoch` counts the run's changes from 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Applied {
    /// 1 for the run's first change, then 2, ...
    pub epoch: u64,
    /// The first tick that ran with it.
    pub tick: u64,
    /// What changed (`at_tick` = `tick`).
    pub change: Change,
}

impl Applied {
    /// The change as an event of the recording (the same words in `sim` and live).
    pub fn event(&self) -> String {
        format!("tuned from tick {} (change {}): {}", self.tick, self.epoch, self.change.flags())
    }
}

/// `supervisor sim --schedule FILE`: changes by tick or time, in order.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    /// `[[change]]` tables.
    #[serde(default)]
    pub change: Vec<Change>,
}

impl Schedule {
    /// The changes a run acknowledged, as the schedule that replays them.
    pub fn of(applied: &[Applied]) -> Schedule {
        Schedule { change: applied.iter().map(|a| a.change.at(a.tick)).collect() }
    }

    /// Reads a schedule TOML file.
    pub fn read(path: &Path) -> Result<Schedule, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| bad("--schedule", path.display(), &format!("a readable TOML file ({e})")))?;
        toml::from_str(&text).map_err(|e| {
            let msg = e.message().replace('\n', " ");
            let at =
                e.span().map(|s| format!(" at line {}", text[..s.start].matches('\n').count() + 1)).unwrap_or_default();
            bad("--schedule", path.display(), &format!("[[change]] tables with at_tick or at_time ({msg}{at})"))
        })
    }

    /// The schedule as TOML (what `read` reads back).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a schedule always serialises")
    }

    /// Every change validated in order over `exp`, each with its tick (required:
    /// `at_tick` or `at_time`) strictly after the previous change's; what they become.
    pub fn resolve(&self, exp: &Experiment) -> Result<Vec<Applied>, ConfigError> {
        let injected = exp.disturbance().is_some();
        let mut current = exp.clone();
        let mut out: Vec<Applied> = Vec::with_capacity(self.change.len());
        for (i, c) in self.change.iter().enumerate() {
            let name = |e: ConfigError| ConfigError { field: format!("schedule change {}: {}", i + 1, e.field), ..e };
            let tick = c.requested_tick(exp).map_err(name)?.ok_or_else(|| {
                bad(&format!("schedule change {}", i + 1), "(no tick)", "at_tick = K or at_time = SECONDS")
            })?;
            if let Some(prev) = out.last().filter(|p| tick <= p.tick) {
                return Err(bad(
                    &format!("schedule change {}: at_tick", i + 1),
                    tick,
                    &format!("a tick after the previous change's ({})", prev.tick),
                ));
            }
            current = c.over(&current, injected).map_err(name)?;
            out.push(Applied { epoch: i as u64 + 1, tick, change: c.at(tick) });
        }
        Ok(out)
    }
}

/// The law of `exp` carrying on from `law`'s estimates: the one way a running law takes
/// new gains (its prior a₀ and projection floor stay the run's initial estimate's).
pub fn retuned(law: &Law, exp: &Experiment) -> Law {
    let mut next = exp.law();
    next.set_estimates(&law.estimates());
    next
}

/// One change waiting for its tick: the experiment from then on, and its disturbance.
#[derive(Debug, Clone)]
struct Step {
    epoch: u64,
    tick: u64,
    exp: Experiment,
    disturbance: Option<Disturbance>,
}

/// What is in force at each tick of a run: the experiment it started with, then each
/// change from its tick on. Every part of the loop (plant, controller, injector, the
/// supervisor's ledger, `sim`, `replay`) holds one and asks it at each tick, so they
/// switch together.
#[derive(Debug, Clone)]
pub struct Tuned {
    current: Step,
    next: VecDeque<Step>,
    injected: bool,
}

impl Tuned {
    /// Nothing changed yet.
    pub fn new(exp: &Experiment) -> Tuned {
        let current = Step { epoch: 0, tick: 0, exp: exp.clone(), disturbance: exp.disturbance() };
        Tuned { current, next: VecDeque::new(), injected: exp.disturbance().is_some() }
    }

    /// The newest epoch scheduled (0: none).
    pub fn epoch(&self) -> u64 {
        self.next.back().unwrap_or(&self.current).epoch
    }

    /// The epoch in force now.
    pub fn epoch_in_force(&self) -> u64 {
        self.current.epoch
    }

    /// Schedules `change` (epoch `epoch`, the next one) from `tick` on, over what the
    /// newest change leaves in force; refused if invalid, out of order or not after it.
    pub fn schedule(&mut self, epoch: u64, tick: u64, change: &Change) -> Result<&Experiment, ConfigError> {
        let last = self.next.back().unwrap_or(&self.current);
        if epoch != last.epoch + 1 || tick <= last.tick {
            return Err(bad(
                "change",
                format!("epoch {epoch} at tick {tick}"),
                &format!("epoch {} after tick {}", last.epoch + 1, last.tick),
            ));
        }
        let exp = change.over(&last.exp, self.injected)?;
        let disturbance = exp.disturbance();
        self.next.push_back(Step { epoch, tick, exp, disturbance });
        Ok(&self.next.back().expect("just pushed").exp)
    }

    /// Moves to tick `k`: the experiment that starts at `k`, if a change does.
    pub fn advance(&mut self, k: u64) -> Option<&Experiment> {
        let mut switched = false;
        while self.next.front().is_some_and(|s| s.tick <= k) {
            self.current = self.next.pop_front().expect("checked");
            switched = true;
        }
        switched.then_some(&self.current.exp)
    }

    /// The experiment the newest scheduled change leaves in force (what the next
    /// change is validated over).
    pub fn newest(&self) -> &Experiment {
        &self.next.back().unwrap_or(&self.current).exp
    }

    /// The experiment in force now.
    pub fn current(&self) -> &Experiment {
        &self.current.exp
    }

    /// The disturbance in force at tick `j` (now or a scheduled one; `None`: D = 0).
    pub fn disturbance_at(&self, j: u64) -> Option<&Disturbance> {
        self.next.iter().rev().find(|s| s.tick <= j).unwrap_or(&self.current).disturbance.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExperimentArgs;

    fn exp(d: f64) -> Experiment {
        ExperimentArgs { disturbance: Some(d), duration: Some(1.0), ..Default::default() }.resolve().unwrap()
    }

    #[test]
    fn a_change_is_validated_as_its_flag_and_keeps_everything_else() {
        let e = exp(10.0);
        let c = Change { kd: Some(vec![30.0]), ..Default::default() };
        let next = c.over(&e, true).unwrap();
        assert_eq!(next.kd, [30.0; 3]);
        assert_eq!(Experiment { kd: e.kd, ..next.clone() }, e, "nothing else moved (φ stays)");
        let err = Change { kd: Some(vec![-1.0]), ..Default::default() }.over(&e, true).unwrap_err();
        assert_eq!(err.field, "--kd");
        let err = Change { gamma: Some(vec![1.0; 3]), ..Default::default() }.over(&e, true).unwrap_err();
        assert_eq!(err.field, "--gamma");
        assert_eq!(Change::default().over(&e, true).unwrap_err().field, "change");
        let err = Change { disturbance: Some(5.0), ..Default::default() }.over(&exp(0.0), false).unwrap_err();
        assert_eq!(err.field, "--disturbance", "{err}");
        assert!(Change { disturbance: Some(0.0), ..Default::default() }.over(&e, true).is_ok());
    }

    #[test]
    fn ticks_are_inside_the_run_and_times_round_to_the_nearest() {
        let e = exp(0.0);
        let at = |tick: Option<u64>, time: Option<f64>| Change { at_tick: tick, at_time: time, ..Default::default() };
        assert_eq!(at(None, None).requested_tick(&e).unwrap(), None);
        assert_eq!(at(Some(5), None).requested_tick(&e).unwrap(), Some(5));
        assert_eq!(at(None, Some(0.2504)).requested_tick(&e).unwrap(), Some(250));
        for bad in [at(Some(0), None), at(Some(1000), None), at(None, Some(-1.0)), at(None, Some(f64::NAN))] {
            assert!(bad.requested_tick(&e).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn a_schedule_reads_back_resolves_in_order_and_names_the_bad_entry() {
        let e = exp(10.0);
        let s = Schedule {
            change: vec![
                Change { at_tick: Some(100), lambda: Some(40.0), ..Default::default() },
                Change { at_time: Some(0.5), disturbance: Some(2.0), ..Default::default() },
            ],
        };
        let back: Schedule = toml::from_str(&s.to_toml()).unwrap();
        assert_eq!(back, s);
        let applied = s.resolve(&e).unwrap();
        assert_eq!(applied.iter().map(|a| (a.epoch, a.tick)).collect::<Vec<_>>(), vec![(1, 100), (2, 500)]);
        assert_eq!(Schedule::of(&applied).resolve(&e).unwrap(), applied, "acknowledged changes replay as a schedule");
        let backwards = Schedule { change: vec![s.change[1].clone(), s.change[0].clone()] };
        assert_eq!(backwards.resolve(&e).unwrap_err().field, "schedule change 2: at_tick");
        let no_tick = Schedule { change: vec![Change { lambda: Some(1.0), ..Default::default() }] };
        assert_eq!(no_tick.resolve(&e).unwrap_err().field, "schedule change 1");
        let invalid = Schedule { change: vec![Change { at_tick: Some(3), phi: Some(-1.0), ..Default::default() }] };
        assert_eq!(invalid.resolve(&e).unwrap_err().field, "schedule change 1: --phi");
    }

    #[test]
    fn a_change_crosses_the_bus_unchanged_and_bad_bytes_are_an_error() {
        let c =
            Change { gamma: Some(vec![0.1, 1e-300, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]), ..Default::default() };
        let t = c.to_wire(3, 77).unwrap();
        assert_eq!((t.epoch, t.tick), (3, 77));
        assert_eq!(Change::from_wire(&t).unwrap(), c);
        let mut garbage = t;
        garbage.json[0] = b'!';
        assert!(Change::from_wire(&garbage).is_err());
        garbage.len = u64::MAX;
        assert!(Change::from_wire(&garbage).is_err());
    }

    #[test]
    fn every_part_switches_at_the_changes_tick_and_sees_it_ahead() {
        let e = exp(10.0);
        let mut t = Tuned::new(&e);
        let c = Change { disturbance: Some(4.0), lambda: Some(30.0), ..Default::default() };
        assert!(t.schedule(2, 10, &c).is_err(), "epochs count from 1");
        t.schedule(1, 10, &c).unwrap();
        assert!(t.schedule(2, 10, &c).is_err(), "not at or before the previous change's tick");
        assert_eq!(t.disturbance_at(9).map(|d| d.bound), Some(10.0));
        assert_eq!(t.disturbance_at(10).map(|d| d.bound), Some(4.0), "the injector answers tick 10 ahead with it");
        assert!(t.advance(9).is_none());
        assert_eq!(t.current().lambda, 50.0);
        assert_eq!(t.advance(10).map(|x| x.lambda), Some(30.0));
        assert!(t.advance(11).is_none(), "once");
        assert_eq!((t.epoch(), t.epoch_in_force()), (1, 1));
        let law = e.law();
        let mut moved = law.clone();
        moved.set_estimates(&[1.0; 10]);
        assert_eq!(retuned(&moved, t.current()).estimates(), [1.0; 10], "the estimates carry over");
    }
}
