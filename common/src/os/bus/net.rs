//! The network transport (`--transport zenoh`): the loop's samples over Zenoh, peer to
//! peer over TCP, so that plant and controller may run on different hosts.
//!
//! Keys live under the run: service `cmm/state` of run `r` is the key `cmm/r/state`.
//! A sample travels as an 8-byte inbox mask followed by the payload's bytes: the mask
//! says which receivers' inboxes the sender meant to wake (the supervisor's main thread
//! is woken only by the closing state, as over shared memory). Every port declares a
//! liveliness token (`cmm/r/ports/state/sub/...`), which is how the plant counts its
//! readers before tick 0 and how a peer that goes away is seen.
//!
//! The topology is explicit (no multicast, no gossip): the supervisor listens on the
//! run's address, the plant on a second port of the same address; the plant connects
//! to the supervisor, the controller to both, the injector to the plant: every pair
//! that exchanges samples has a direct link and nothing is routed through a third
//! process. Samples are express (sent at once, not batched), on a low-latency
//! transport, `CongestionControl::Block` in lockstep (no sample may be lost) and
//! `Drop` in realtime (a stalled link must never stall the plant's tick).

use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::{Session, Wait};

use super::refusals::Refusals;
use super::secure::{self, Identities, LinkFiles};
use super::{BusError, Payload};
use crate::config::ConfigError;

use crate::options::CONNECT_TIMEOUT_MS;

fn zerr(what: &str, e: impl std::fmt::Display) -> BusError {
    BusError { transport: "zenoh", what: what.to_owned(), detail: e.to_string() }
}

/// Zenoh's runtime for one loop: what the links receive is handed over to the app
/// runtime's single worker instead of running on a pool of its own, one blocking thread
/// for sending: fewer thread hand-offs per sample, the lowest round trip of the layouts
/// tried (BENCHMARKS.md, section 7).
pub const RUNTIME: &str =
    "(rx: (handover: app), acc: (handover: app), app: (worker_threads: 1), tx: (max_blocking_threads: 1))";

/// Sets [`RUNTIME`] unless the user set `ZENOH_RUNTIME`. Zenoh reads it once, when its
/// first session opens; every binary calls this first thing in `main`, while it is the
/// only thread (changing the environment later could race another thread's read).
pub fn tune_runtime() {
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        std::env::set_var("ZENOH_RUNTIME", RUNTIME);
    }
}

/// The two listening addresses of a run: every process derives its links from these.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rendezvous {
    /// The supervisor's locator, `tcp/IP:PORT`.
    pub supervisor: String,
    /// The plant's locator, `tcp/IP:PORT`.
    pub plant: String,
    /// Lockstep: no sample may be dropped (congestion blocks instead).
    pub lossless: bool,
    /// With TLS: who may take part, by certificate name (`secure.rs`).
    pub who: Option<Identities>,
    /// This host's files for the links (the supervisor's; a controller on another host
    /// puts its own in their place and is never sent these).
    pub files: LinkFiles,
}

/// Who a process is in the run's topology.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    /// The supervisor's main thread (listens on the run's address).
    Supervisor,
    /// The plant (listens on its own port, connects to the supervisor).
    Plant,
    /// The controller (connects to supervisor and plant).
    Controller,
    /// The disturbance injector (connects to the plant).
    Injector,
}

/// One process's Zenoh links.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Links {
    /// Locators it listens on.
    pub listen: Vec<String>,
    /// Locators it connects to (all must be reached before it starts).
    pub connect: Vec<String>,
    /// See [`Rendezvous::lossless`].
    pub lossless: bool,
    /// See [`Rendezvous::who`].
    pub who: Option<Identities>,
    /// See [`Rendezvous::files`].
    pub files: LinkFiles,
}

impl Rendezvous {
    /// The links of `peer`.
    pub fn links(&self, peer: Peer) -> Links {
        let (s, p) = (self.supervisor.clone(), self.plant.clone());
        let (listen, connect) = match peer {
            Peer::Supervisor => (vec![s], vec![]),
            Peer::Plant => (vec![p], vec![s]),
            Peer::Controller => (vec![], vec![s, p]),
            Peer::Injector => (vec![], vec![p]),
        };
        Links { listen, connect, lossless: self.lossless, who: self.who.clone(), files: self.files.clone() }
    }

    /// What a controller on another host is sent: the addresses and who may take part,
    /// not this host's file names.
    pub fn for_another_host(&self) -> Rendezvous {
        Rendezvous { files: LinkFiles::default(), ..self.clone() }
    }
}

/// A link's protocol: plain TCP, or TLS over TCP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    /// `tcp/IP:PORT`.
    Tcp,
    /// `tls/IP:PORT`: mutual TLS (`secure.rs`).
    Tls,
}

/// Checks a locator given on the command line (`field` names the flag): `tcp/IP:PORT` or
/// `tls/IP:PORT` with a literal IPv4 or IPv6 address (`tcp/[::1]:7447`; TLS checks the
/// server's name, an IPv4 address here); returns its scheme and socket address.
pub fn parse_any_locator(field: &str, s: &str) -> Result<(Scheme, std::net::SocketAddr), ConfigError> {
    let parsed = match s.split_once('/') {
        Some(("tcp", a)) => a.parse::<std::net::SocketAddr>().ok().map(|a| (Scheme::Tcp, a)),
        Some(("tls", a)) => a.parse::<std::net::SocketAddr>().ok().filter(|a| a.is_ipv4()).map(|a| (Scheme::Tls, a)),
        _ => None,
    };
    parsed.ok_or_else(|| ConfigError {
        field: field.into(),
        value: s.into(),
        accepted: "tcp/IP:PORT or tls/IPv4:PORT with a literal IP address (tcp/127.0.0.1:7447, tcp/[::1]:7447)".into(),
    })
}

/// [`parse_any_locator`]'s address, for a locator whose scheme the caller checks.
pub fn parse_locator(field: &str, s: &str) -> Result<std::net::SocketAddr, ConfigError> {
    parse_any_locator(field, s).map(|(_, a)| a)
}

/// The locator of a socket address.
pub fn locator(scheme: Scheme, addr: std::net::SocketAddr) -> String {
    match scheme {
        Scheme::Tcp => format!("tcp/{addr}"),
        Scheme::Tls => format!("tls/{addr}"),
    }
}

/// The key of `service` (`cmm/state`) in run `run_id`: `cmm/<run_id>/state`.
fn key(run_id: &str, service: &str) -> String {
    format!("cmm/{run_id}/{}", service.trim_start_matches("cmm/"))
}

/// Which side of a service a port is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// A publisher.
    Publisher,
    /// A subscriber.
    Subscriber,
}

impl Side {
    fn word(self) -> &'static str {
        match self {
            Side::Publisher => "pub",
            Side::Subscriber => "sub",
        }
    }
}

/// The liveliness key of the ports of `service` on `side`.
fn ports_key(run_id: &str, service: &str, side: Side) -> String {
    format!("cmm/{run_id}/ports/{}/{}", service.trim_start_matches("cmm/"), side.word())
}

/// The bit of inbox `name` in a sample's inbox mask (FNV-1a of the name, mod 64). Two
/// names sharing a bit cost only a spurious wake-up: a wake-up means "drain your inlets".
pub fn inbox_bit(name: &str) -> u64 {
    let h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    1 << (h % 64)
}

/// `masks[n]`: the inbox mask that wakes the first `n` of `notify` (`send_notifying`).
fn inbox_masks(notify: &[&str]) -> Vec<u64> {
    std::iter::once(0)
        .chain(notify.iter().scan(0u64, |m, name| {
            *m |= inbox_bit(name);
            Some(*m)
        }))
        .collect()
}

/// What a blocked receiver waits on: set by the inlets' callbacks (Zenoh's threads).
#[derive(Default)]
struct Inbox {
    pending: Mutex<bool>,
    woken: Condvar,
}

impl Inbox {
    fn notify(&self) {
        let mut p = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        *p = true;
        self.woken.notify_one();
    }

    /// Returns when notified (consuming it) or after `timeout`.
    fn wait(&self, timeout: Duration) {
        let mut p = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        if !*p {
            p = self.woken.wait_timeout(p, timeout).unwrap_or_else(|e| e.into_inner()).0;
        }
        *p = false;
    }
}

/// One process's presence on Zenoh: its session, its inbox and its liveliness tokens.
pub struct Port {
    session: Session,
    run_id: String,
    node: String,
    inbox_bit: u64,
    inbox: Arc<Inbox>,
    lossless: bool,
    ports: AtomicU64,
    hold: usize,
    refusals: Option<Refusals>,
}

/// The session's configuration: the user's `--zenoh-config` (if any, checked to leave
/// [`secure::RUN_SETTINGS`] alone), then the run's own settings, TLS and access rules.
fn config(run_id: Option<&str>, links: &Links) -> Result<zenoh::Config, BusError> {
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    let mut c = match &links.files.zenoh_config {
        Some(path) => secure::check_zenoh_config(path).map_err(|e| zerr("--zenoh-config", e))?,
        None => zenoh::Config::default(),
    };
    let mut settings: Vec<(&str, String)> = vec![
        ("mode", "\"peer\"".into()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        ("listen/endpoints", json(&links.listen)),
        ("connect/endpoints", json(&links.connect)),
        ("connect/timeout_ms", CONNECT_TIMEOUT_MS.to_string()),
        ("connect/exit_on_failure", "true".into()),
        ("connect/retry", "{ period_init_ms: 10, period_max_ms: 100, period_increase_factor: 2 }".into()),
        ("transport/unicast/lowlatency", "true".into()),
        ("transport/unicast/qos/enabled", "false".into()),
    ];
    if let Some(tls) = &links.files.tls {
        settings.push(("transport/link/tls", secure::tls_settings(tls).to_string()));
    }
    if let (Some(run_id), Some(who)) = (run_id, &links.who) {
        settings.push(("access_control", secure::access_rules(run_id, who).to_string()));
    }
    for (k, v) in settings {
        c.insert_json5(k, &v).map_err(|e| zerr(&format!("config {k} = {v}"), e))?;
    }
    Ok(c)
}

impl Port {
    /// Joins run `run_id` as node `name` over `links`, listening on inbox `inbox`. Blocks
    /// until every peer in `links.connect` is reached, at most [`CONNECT_TIMEOUT_MS`].
    /// With secure links, every peer refused is named on stderr (`refusals.rs`).
    pub fn open(run_id: &str, links: &Links, name: &str, inbox: &str, hold: usize) -> Result<Port, BusError> {
        let refusals = links.who.as_ref().map(|_| Refusals::new(name));
        if let Some(r) = &refusals {
            r.watch_handshakes();
        }
        let session = zenoh::open(config(Some(run_id), links)?).wait().map_err(|e| {
            zerr(&format!("open a session listening on {:?}, connecting to {:?}", links.listen, links.connect), e)
        })?;
        if let (Some(r), Some(who)) = (&refusals, &links.who) {
            r.watch_links(&session, who)?;
        }
        Ok(Port {
            refusals,
            session,
            run_id: run_id.to_owned(),
            node: name.to_owned(),
            inbox_bit: inbox_bit(inbox),
            inbox: Arc::new(Inbox::default()),
            lossless: links.lossless,
            ports: AtomicU64::new(0),
            hold,
        })
    }

    /// The session (for the run's handshake).
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// With secure links: the peers refused so far.
    pub fn refusals(&self) -> Option<&Refusals> {
        self.refusals.as_ref()
    }

    /// Declares this port's liveliness token on `service`'s `side`.
    fn token(&self, service: &str, side: Side) -> Result<LivelinessToken, BusError> {
        let n = self.ports.fetch_add(1, Ordering::Relaxed);
        let key = format!("{}/{}-{}-{n}", ports_key(&self.run_id, service, side), self.node, self.session.zid());
        self.session.liveliness().declare_token(&key).wait().map_err(|e| zerr(&key, e))
    }

    /// A publisher on `service` waking the inboxes `notify`.
    pub fn outlet<T: Payload>(&self, service: &str, notify: &[&str]) -> Result<NetOutlet<T>, BusError> {
        let key = key(&self.run_id, service);
        // A change (the one large payload) is never dropped, whatever the clock.
        let large = super::is_large::<T>();
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(if self.lossless || large { CongestionControl::Block } else { CongestionControl::Drop })
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| zerr(&key, e))?;
        let masks = inbox_masks(notify);
        let token = self.token(service, Side::Publisher)?;
        Ok(NetOutlet { publisher, masks, _token: token, _t: PhantomData })
    }

    /// A subscriber on `service`, with its liveliness token, handing each sample's inbox
    /// mask and value, or `None` for bytes of another size, to `f` on Zenoh's thread.
    fn subscribe<T: Payload>(
        &self,
        service: &str,
        f: impl Fn(Option<(u64, T)>) + Send + Sync + 'static,
    ) -> Result<(Subscriber<()>, LivelinessToken), BusError> {
        let key = key(&self.run_id, service);
        let subscriber = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |sample| f(decode::<T>(&sample.payload().to_bytes())))
            .wait()
            .map_err(|e| zerr(&key, e))?;
        Ok((subscriber, self.token(service, Side::Subscriber)?))
    }

    /// A subscriber on `service` holding up to the route's `hold` samples.
    pub fn inlet<T: Payload>(&self, service: &str) -> Result<NetInlet<T>, BusError> {
        let (tx, rx): (SyncSender<T>, Receiver<T>) = std::sync::mpsc::sync_channel(super::hold_of::<T>(self.hold));
        let malformed = Arc::new(AtomicU64::new(0));
        let (inbox, bit, bad) = (self.inbox.clone(), self.inbox_bit, malformed.clone());
        let (subscriber, token) = self.subscribe::<T>(service, move |sample| match sample {
            Some((mask, value)) => {
                // Full: the reader is more than `hold` samples behind; this one is lost.
                let _ = tx.try_send(value);
                if mask & bit != 0 {
                    inbox.notify();
                }
            }
            None => {
                bad.fetch_add(1, Ordering::Relaxed);
                inbox.notify();
            }
        })?;
        Ok(NetInlet { rx, malformed, expected: encoded_len::<T>(), _subscriber: subscriber, _token: token })
    }

    /// A subscriber on `service` handing each sample to `f` on Zenoh's receive thread:
    /// no queue, no inbox, what a Zenoh user's own callback sees (the bench measures the
    /// inlets' hand-off against it). Samples of another size are dropped and counted.
    pub fn on_each<T: Payload>(
        &self,
        service: &str,
        f: impl Fn(T) + Send + Sync + 'static,
    ) -> Result<OnEach, BusError> {
        let malformed = Arc::new(AtomicU64::new(0));
        let bad = malformed.clone();
        let (subscriber, token) = self.subscribe::<T>(service, move |sample| match sample {
            Some((_, value)) => f(value),
            None => {
                bad.fetch_add(1, Ordering::Relaxed);
            }
        })?;
        Ok(OnEach { malformed, _subscriber: subscriber, _token: token })
    }

    /// Blocks until the inbox is woken or `timeout` passes.
    #[inline]
    pub fn wait(&self, timeout: Duration) {
        self.inbox.wait(timeout);
    }

    /// Number of live ports on `service`'s `side` in the run (this process's included).
    pub fn count(&self, service: &str, side: Side) -> Result<usize, BusError> {
        let key = format!("{}/*", ports_key(&self.run_id, service, side));
        let replies = self
            .session
            .liveliness()
            .get(&key)
            .timeout(Duration::from_millis(500))
            .wait()
            .map_err(|e| zerr(&key, e))?;
        Ok(replies.iter().filter(|r| r.result().is_ok()).count())
    }
}

/// The bytes of a sample: the inbox mask, then the payload.
fn encode<T: Payload>(mask: u64, value: &T) -> Vec<u8> {
    let mut buf = Vec::with_capacity(encoded_len::<T>());
    buf.extend_from_slice(&mask.to_le_bytes());
    buf.extend_from_slice(bytemuck::bytes_of(value));
    buf
}

fn encoded_len<T>() -> usize {
    8 + std::mem::size_of::<T>()
}

/// The inverse of [`encode`]; `None` for bytes of another length (another build's type).
fn decode<T: Payload>(bytes: &[u8]) -> Option<(u64, T)> {
    if bytes.len() != encoded_len::<T>() {
        return None;
    }
    let mask = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
    Some((mask, bytemuck::pod_read_unaligned(&bytes[8..])))
}

/// A Zenoh publisher with the inbox masks of its receivers.
pub struct NetOutlet<T: Payload> {
    publisher: Publisher<'static>,
    masks: Vec<u64>,
    _token: LivelinessToken,
    _t: PhantomData<T>,
}

impl<T: Payload> NetOutlet<T> {
    /// The number of inboxes it wakes.
    pub fn inboxes(&self) -> usize {
        self.masks.len() - 1
    }

    /// Publishes `value`, meant to wake the first `n` inboxes.
    #[inline]
    pub fn send_notifying(&self, value: T, n: usize) -> Result<(), BusError> {
        let mask = self.masks[n.min(self.masks.len() - 1)];
        self.publisher.put(encode(mask, &value)).wait().map_err(|e| zerr("put", e))
    }
}

/// A Zenoh subscriber whose samples wait in a bounded queue.
pub struct NetInlet<T: Payload> {
    rx: Receiver<T>,
    malformed: Arc<AtomicU64>,
    expected: usize,
    _subscriber: Subscriber<()>,
    _token: LivelinessToken,
}

impl<T: Payload> NetInlet<T> {
    /// The oldest waiting sample, if any; an error once samples of another size came
    /// (a peer of another build: the handshake refuses those first).
    #[inline]
    pub fn receive(&self) -> Result<Option<T>, BusError> {
        match self.rx.try_recv() {
            Ok(v) => Ok(Some(v)),
            Err(TryRecvError::Empty | TryRecvError::Disconnected) => match self.malformed.swap(0, Ordering::Relaxed) {
                0 => Ok(None),
                n => Err(zerr(
                    "receive",
                    format!(
                        "{n} sample(s) of the wrong size (expected {} bytes): a peer of another build",
                        self.expected
                    ),
                )),
            },
        }
    }
}

/// A subscriber whose samples go to a callback ([`Port::on_each`]); dropping it ends it.
pub struct OnEach {
    malformed: Arc<AtomicU64>,
    _subscriber: Subscriber<()>,
    _token: LivelinessToken,
}

impl OnEach {
    /// Samples of another size seen so far (a peer of another build).
    pub fn malformed(&self) -> u64 {
        self.malformed.load(Ordering::Relaxed)
    }
}

/// Ports of one service side leaving the run, seen as their liveliness tokens end.
pub struct PeerWatch {
    _subscriber: Subscriber<()>,
    left: Arc<AtomicU64>,
}

impl PeerWatch {
    /// How many have left so far.
    pub fn left(&self) -> u64 {
        self.left.load(Ordering::Relaxed)
    }
}

impl Port {
    /// Watches the ports on `service`'s `side` (a remote controller's publisher): counts
    /// those that leave. A process that ends closes its TCP links and its tokens end at
    /// once; a link that is cut ends them only at Zenoh's lease (10 s), so a silent peer
    /// is the hang timeout's to find.
    pub fn watch(&self, service: &str, side: Side) -> Result<PeerWatch, BusError> {
        let key = format!("{}/*", ports_key(&self.run_id, service, side));
        let left = Arc::new(AtomicU64::new(0));
        let l = left.clone();
        let subscriber = self
            .session
            .liveliness()
            .declare_subscriber(&key)
            .callback(move |sample| {
                if sample.kind() == zenoh::sample::SampleKind::Delete {
                    l.fetch_add(1, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| zerr(&key, e))?;
        Ok(PeerWatch { _subscriber: subscriber, left })
    }
}

/// The key a supervisor serves its run's spec on, to a controller on another host.
fn spec_key(run_id: &str) -> String {
    format!("cmm/{run_id}/spec")
}

/// The supervisor's side of the handshake with a remote controller: the spec to a
/// controller of this build, a refusal (carrying this build) to any other. What it
/// refused is kept for the supervisor to report.
pub struct SpecServer {
    _queryable: zenoh::query::Queryable<()>,
    refused: Arc<Mutex<Option<String>>>,
    served: Arc<AtomicU64>,
}

impl SpecServer {
    /// The build of the first controller refused, if one was.
    pub fn refused(&self) -> Option<String> {
        self.refused.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// How many controllers were given the spec.
    pub fn served(&self) -> u64 {
        self.served.load(Ordering::Relaxed)
    }
}

impl Port {
    /// Serves `spec_json` (of build `build`) on the run's spec key.
    pub fn serve_spec(&self, spec_json: String, build: String) -> Result<SpecServer, BusError> {
        let key = spec_key(&self.run_id);
        let refused = Arc::new(Mutex::new(None));
        let served = Arc::new(AtomicU64::new(0));
        let (r, n, reply_key) = (refused.clone(), served.clone(), key.clone());
        let queryable = self
            .session
            .declare_queryable(key.clone())
            .callback(move |query| {
                let theirs =
                    query.payload().map(|p| String::from_utf8_lossy(&p.to_bytes()).into_owned()).unwrap_or_default();
                if theirs == build {
                    n.fetch_add(1, Ordering::Relaxed);
                    let _ = query.reply(reply_key.clone(), spec_json.clone()).wait();
                } else {
                    r.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert(theirs);
                    let _ = query.reply_err(build.clone()).wait();
                }
            })
            .wait()
            .map_err(|e| zerr(&key, e))?;
        Ok(SpecServer { _queryable: queryable, refused, served })
    }
}

/// What asking a supervisor for its spec gave.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Fetched {
    /// The spec's JSON.
    Spec(String),
    /// The supervisor is of another build (this one).
    Refused {
        /// The supervisor's build.
        supervisor_build: String,
    },
}

/// The controller's side of the handshake: connects to `supervisor` (a locator, over
/// `files`' links) and asks run `run_id` for its spec, saying it is build `build`;
/// retries until `timeout`. (No access rules yet: the names come with the spec. TLS has
/// checked the supervisor's certificate against the CA and the address asked for:
/// scripts/make-certs.sh gives an address only to the certificates it is asked to.)
pub fn fetch_spec(
    supervisor: &str,
    files: &LinkFiles,
    run_id: &str,
    build: &str,
    timeout: Duration,
) -> Result<Fetched, BusError> {
    let links =
        Links { listen: vec![], connect: vec![supervisor.to_owned()], lossless: true, who: None, files: files.clone() };
    let session = zenoh::open(config(None, &links)?)
        .wait()
        .map_err(|e| zerr(&format!("reach the supervisor at {supervisor}"), e))?;
    let key = spec_key(run_id);
    let until = std::time::Instant::now() + timeout;
    loop {
        let replies = session
            .get(key.clone())
            .payload(build.to_owned())
            .timeout(Duration::from_millis(500))
            .wait()
            .map_err(|e| zerr(&key, e))?;
        if let Ok(reply) = replies.recv() {
            return Ok(match reply.result() {
                Ok(sample) => Fetched::Spec(String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned()),
                Err(e) => {
                    Fetched::Refused { supervisor_build: String::from_utf8_lossy(&e.payload().to_bytes()).into_owned() }
                }
            });
        }
        if std::time::Instant::now() > until {
            // Over TLS, a certificate of a name the run did not invite gets no answer at all.
            let hint = match &files.tls {
                Some(tls) => format!(
                    "; or it does not invite this certificate's name ({}): ask for its --controller-name",
                    secure::common_name("--tls-cert", &tls.cert).unwrap_or_else(|e| e.to_string())
                ),
                None => String::new(),
            };
            return Err(zerr(
                &key,
                format!(
                    "the supervisor at {supervisor} serves no run {run_id} (asked for {} s){hint}",
                    timeout.as_secs()
                ),
            ));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::State;

    #[test]
    fn a_sample_decodes_to_what_was_encoded_and_other_lengths_are_refused() {
        let s = State { tick: 7, t: 0.007, q: [1.0, -2.0, 3.5], ..State::default() };
        let bytes = encode(0b101, &s);
        assert_eq!(decode::<State>(&bytes), Some((0b101, s)));
        assert_eq!(decode::<State>(&bytes[..bytes.len() - 1]), None);
        assert_eq!(decode::<crate::msg::Control>(&bytes), None);
    }

    #[test]
    fn a_mask_wakes_exactly_the_first_n_inboxes() {
        use crate::os::bus::{INBOX_CONTROLLER, INBOX_INJECTOR, INBOX_SUPERVISOR};
        let order = [INBOX_CONTROLLER, INBOX_INJECTOR, INBOX_SUPERVISOR];
        let masks = inbox_masks(&order);
        assert_eq!(masks.len(), 4);
        for (n, mask) in masks.iter().enumerate() {
            for (i, inbox) in order.iter().enumerate() {
                assert_eq!(mask & inbox_bit(inbox) != 0, i < n, "mask {n}, inbox {inbox}");
            }
        }
    }

    #[test]
    fn a_notification_is_kept_until_the_wait_that_consumes_it() {
        let inbox = Inbox::default();
        inbox.notify();
        inbox.notify();
        // A minute stands for "never" here: these waits must end by being woken.
        let never = Duration::from_secs(60);
        let t = std::time::Instant::now();
        inbox.wait(never); // pending: returns at once
        assert!(!*inbox.pending.lock().unwrap(), "consumed by the wait");
        inbox.wait(Duration::from_millis(1)); // nothing pending: returns at its timeout
        let inbox = Arc::new(Inbox::default());
        let waker = {
            let inbox = inbox.clone();
            std::thread::spawn(move || inbox.notify())
        };
        inbox.wait(never); // woken by the other thread
        waker.join().unwrap();
        assert!(t.elapsed() < never, "a notified wait ran to its timeout");
    }

    #[test]
    fn the_loops_inboxes_have_bits_of_their_own() {
        let bits: Vec<u64> = [
            crate::os::bus::INBOX_PLANT,
            crate::os::bus::INBOX_CONTROLLER,
            crate::os::bus::INBOX_SUPERVISOR,
            crate::os::bus::INBOX_INJECTOR,
        ]
        .iter()
        .map(|n| inbox_bit(n))
        .collect();
        for (i, a) in bits.iter().enumerate() {
            assert_eq!(a.count_ones(), 1);
            assert!(bits[i + 1..].iter().all(|b| b != a), "inbox {i} shares its bit");
        }
    }

    #[test]
    fn every_peer_reaches_those_it_exchanges_samples_with() {
        let r = Rendezvous {
            supervisor: "tcp/127.0.0.1:1".into(),
            plant: "tcp/127.0.0.1:2".into(),
            lossless: true,
            who: None,
            files: LinkFiles::default(),
        };
        let (s, p, c, i) =
            (r.links(Peer::Supervisor), r.links(Peer::Plant), r.links(Peer::Controller), r.links(Peer::Injector));
        // A link exists between a and b when one connects to what the other listens on.
        let linked = |a: &Links, b: &Links| {
            a.connect.iter().any(|x| b.listen.contains(x)) || b.connect.iter().any(|x| a.listen.contains(x))
        };
        assert!(linked(&p, &c) && linked(&p, &s) && linked(&c, &s) && linked(&i, &p));
        assert!(!linked(&i, &c), "the injector needs no link to the controller");
        let round_trip = |s: &str| parse_any_locator("--listen", s).map(|(scheme, a)| locator(scheme, a));
        for good in ["tcp/127.0.0.1:7447", "tcp/[::1]:7", "tls/10.0.0.1:7447"] {
            assert_eq!(round_trip(good).as_deref(), Ok(good));
        }
        for bad in ["127.0.0.1:7447", "tcp/localhost:7447", "udp/127.0.0.1:1", "tcp/127.0.0.1", "tls/[::1]:7"] {
            let e = parse_locator("--listen", bad).unwrap_err();
            assert_eq!((e.field.as_str(), e.value.as_str()), ("--listen", bad));
        }
    }
}
