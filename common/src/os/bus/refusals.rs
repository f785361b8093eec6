//! The peers a run with secure links refused, named as they come: a line on stderr and
//! a list the supervisor puts into the recording. Zenoh's access rules refuse silently,
//! so a peer whose certificate has another name is seen here, on its new link; a TLS
//! handshake that fails (no certificate, another CA, a key that does not match) ends
//! before there is a link, and Zenoh's own log line of it is the only word of it.

use std::io::Write;
use std::sync::{Arc, Mutex};

use tracing::field::{Field, Visit};
use tracing_subscriber::layer::{Context, SubscriberExt};
use tracing_subscriber::Layer;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

use super::secure::{judge_peer, Identities};
use super::BusError;

/// What a refusal line says of the peer's traffic.
const NOTHING_TAKEN: &str = "nothing it sends is taken";

/// How many refusals a process names; past them it counts (a peer that reconnects in
/// a loop must not fill the disk, nor the supervisor's memory).
pub const NAMED: u64 = 100;

/// The refusals of one process, shared by the threads that see them.
#[derive(Clone)]
pub struct Refusals {
    program: String,
    inner: Arc<Mutex<Inner>>,
}

#[derive(Default)]
struct Inner {
    since_take: Seen,
    total: u64,
}

/// Refusals since the last [`Refusals::take`].
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Seen {
    /// Each named one's line (the first [`NAMED`] of the process are).
    pub named: Vec<String>,
    /// How many came in all, named or not.
    pub count: u64,
}

impl Refusals {
    /// The refusals of `program` (the first word of its stderr lines).
    pub fn new(program: &str) -> Refusals {
        Refusals { program: program.to_owned(), inner: Arc::default() }
    }

    fn push(&self, line: String) {
        let mut inner = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        inner.total += 1;
        inner.since_take.count += 1;
        // Written, not `eprintln!`: this runs on Zenoh's threads, and a closed stderr
        // must not panic one of them (a peer would have caused it).
        let mut err = std::io::stderr().lock();
        if inner.total <= NAMED {
            let _ = writeln!(err, "{}: {line}", self.program);
            inner.since_take.named.push(line);
        } else if inner.total == NAMED + 1 {
            let _ = writeln!(err, "{}: more than {NAMED} refusals: the rest are counted, not named", self.program);
        }
    }

    /// The refusals since the last call.
    pub fn take(&self) -> Seen {
        std::mem::take(&mut self.inner.lock().unwrap_or_else(|e| e.into_inner()).since_take)
    }

    /// Names every new link of `session` whose peer is not one of `who` (Zenoh's
    /// access rules already give it nothing and take nothing from it).
    pub fn watch_links(&self, session: &Session, who: &Identities) -> Result<(), BusError> {
        let (me, who) = (self.clone(), who.clone());
        session
            .info()
            .link_events_listener()
            .callback(move |event| {
                if event.kind() == SampleKind::Put {
                    let link = event.link();
                    if let Err(why) = judge_peer(&who, link.auth_identifier()) {
                        me.push(format!("refused the peer at {}: {why}; {NOTHING_TAKEN}", link.dst()));
                    }
                }
            })
            .background()
            .wait()
            .map_err(|e| BusError { transport: "zenoh", what: "watch the links".into(), detail: e.to_string() })
    }

    /// Names every TLS link this process's listeners do not accept, from Zenoh's
    /// warning of it (target `zenoh_link_tls`, the only events this subscriber takes, so
    /// no other log line costs anything). Once per process; a second call does nothing.
    pub fn watch_handshakes(&self) {
        let filter = handshake_filter();
        let layer = Handshakes(self.clone()).with_filter(filter);
        let _ = tracing::subscriber::set_global_default(tracing_subscriber::registry().with(layer));
    }
}

/// The end of zenoh-link-tls 1.10's warning of a handshake that failed (whatever the
/// cause: its accept loop has one arm for all), after rustls's reason.
const HINT: &str = ". Hint: increase the system open file limit.";

/// Zenoh's TLS listener's warnings: each is a link it did not accept.
fn handshake_filter() -> tracing_subscriber::filter::Targets {
    tracing_subscriber::filter::Targets::new().with_target("zenoh_link_tls", tracing::Level::WARN)
}

struct Handshakes(Refusals);

impl<S: tracing::Subscriber> Layer<S> for Handshakes {
    fn on_event(&self, event: &tracing::Event<'_>, _: Context<'_, S>) {
        let mut message = Message(String::new());
        event.record(&mut message);
        let why = message.0.strip_suffix(HINT).unwrap_or(&message.0);
        self.0.push(format!("refused a TLS link: {why}; {NOTHING_TAKEN}"));
    }
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn past_the_first_refusals_each_is_counted_and_none_named() {
        let refusals = Refusals::new("test");
        for i in 0..NAMED + 50 {
            refusals.push(format!("peer {i}"));
            if i == 10 {
                assert_eq!(refusals.take().count, 11, "what came before the first take");
            }
        }
        let seen = refusals.take();
        assert_eq!(seen.count, NAMED + 50 - 11);
        assert_eq!(seen.named.len() as u64, NAMED - 11, "named only up to the first {NAMED} of the process");
        assert_eq!(seen.named.last().cloned(), Some(format!("peer {}", NAMED - 1)));
    }

    #[test]
    fn zenohs_warning_of_a_refused_tls_link_becomes_a_refusal_and_other_lines_do_not() {
        let refusals = Refusals::new("test");
        let subscriber =
            tracing_subscriber::registry().with(Handshakes(refusals.clone()).with_filter(handshake_filter()));
        tracing::subscriber::with_default(subscriber, || {
            let e = "peer sent no certificates";
            tracing::warn!(target: "zenoh_link_tls::unicast", "{}. Hint: increase the system open file limit.", e);
            tracing::debug!(target: "zenoh_link_tls::unicast", "Accepted TLS connection on 1.2.3.4:5");
            tracing::warn!(target: "zenoh_transport", "{}. Hint: increase the system open file limit.", e);
        });
        let line = format!("refused a TLS link: peer sent no certificates; {NOTHING_TAKEN}");
        assert_eq!(refusals.take(), Seen { named: vec![line], count: 1 });
        assert_eq!(refusals.take(), Seen::default(), "taken once");
    }
}
