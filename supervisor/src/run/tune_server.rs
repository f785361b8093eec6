//! The live run's side of `supervisor tune`: the run's tune socket. A request is
//! validated against what the run will have in force (exactly as the flags it mirrors),
//! sent to the plant, which fixes its tick and announces it to every reader, and is
//! answered twice: when the plant scheduled it, and when the supervisor closed the row
//! of its first tick. One change is pending at a time. The socket file is removed when
//! the server is dropped.

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::time::Duration;

use common::error::Error;
use common::msg::{Tune, TUNE_NEXT};
use common::os::bus::Outlet;

use super::ledger::Ledger;
use crate::tune_protocol::{socket_path, Reply, Request};

/// Longest a connected client may take to send its request line.
const READ_TIMEOUT: Duration = Duration::from_millis(1000);

/// A connection whose request line is still coming (read without blocking: a slow
/// client never stalls the supervisor's loop).
struct Incoming {
    conn: UnixStream,
    line: Vec<u8>,
    since: std::time::Instant,
}

/// A change sent to the plant, waiting for its acknowledgements.
struct Pending {
    conn: UnixStream,
    epoch: u64,
    requested: Option<u64>,
    seen: u64,
    scheduled: bool,
}

/// The tune socket of a live run.
pub struct TuneServer {
    listener: UnixListener,
    path: PathBuf,
    pending: Option<Pending>,
    incoming: Vec<Incoming>,
    /// The run ended normally (`finish`).
    finished: bool,
    /// Requests sent to the plant so far (the next is `sent + 1`).
    sent: u64,
}

/// The uid of the process at the other end of `conn`.
fn peer_uid(conn: &UnixStream) -> Option<u32> {
    use std::os::fd::AsRawFd;
    let mut cred = libc::ucred { pid: 0, uid: 0, gid: 0 };
    let mut len = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: a valid socket fd and a `ucred` buffer of the length passed.
    let rc = unsafe {
        libc::getsockopt(
            conn.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&mut cred as *mut libc::ucred).cast(),
            &mut len,
        )
    };
    (rc == 0).then_some(cred.uid)
}

fn send(conn: &mut UnixStream, reply: &Reply) {
    // A client that left is not the run's problem: its change still takes effect.
    let _ = writeln!(conn, "{}", serde_json::to_string(reply).expect("a reply always serialises"));
}

impl TuneServer {
    /// Listens on run `run_id`'s tune socket (a stale one of a dead run is replaced: the
    /// run claim, taken before, says no live run has this id).
    pub fn open(run_id: &str) -> Result<TuneServer, Error> {
        let path = socket_path(run_id);
        let dir = path.parent().expect("a socket path has a directory");
        common::os::user_dir::ensure(dir).map_err(|e| Error::io(format!("create {}", dir.display()), e))?;
        let _ = std::fs::remove_file(&path);
        let listener = UnixListener::bind(&path).map_err(|e| Error::io(format!("listen on {}", path.display()), e))?;
        listener.set_nonblocking(true).map_err(|e| Error::io("tune socket", e))?;
        Ok(TuneServer { listener, path, pending: None, incoming: Vec::new(), finished: false, sent: 0 })
    }

    /// Answers what came: acknowledgements of the pending change, and new requests
    /// (sent to the plant through `requests`). Returns lines for the status display.
    pub fn poll(&mut self, ledger: &Ledger, requests: &Outlet<Tune>) -> Vec<String> {
        let mut lines = Vec::new();
        self.acknowledge(ledger, &mut lines);
        // Before the first state the plant may not be subscribed yet, and a request
        // would go to nobody: a client waits in the backlog until the loop ticks.
        if ledger.last_state.is_none() {
            return lines;
        }
        while let Ok((conn, _)) = self.listener.accept() {
            if conn.set_nonblocking(true).is_ok() {
                self.incoming.push(Incoming { conn, line: Vec::new(), since: std::time::Instant::now() });
            }
        }
        for (conn, line) in self.complete_requests() {
            if let Some(line) = self.take(conn, &line, ledger, requests) {
                lines.push(line);
            }
        }
        lines
    }

    /// The connections whose request line is in (or that gave up, or took too long:
    /// those are answered here), in arrival order.
    fn complete_requests(&mut self) -> Vec<(UnixStream, String)> {
        let mut done = Vec::new();
        let mut waiting = Vec::new();
        for mut c in std::mem::take(&mut self.incoming) {
            let mut chunk = [0u8; 1024];
            let ended = loop {
                match c.conn.read(&mut chunk) {
                    Ok(0) => break true,
                    Ok(n) => c.line.extend_from_slice(&chunk[..n]),
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break false,
                    Err(_) => break true,
                }
                if c.line.len() > 64 * 1024 {
                    break true;
                }
            };
            if c.line.contains(&b'\n') {
                done.push((c.conn, String::from_utf8_lossy(&c.line).into_owned()));
            } else if ended || c.since.elapsed() > READ_TIMEOUT {
                let _ = c.conn.set_nonblocking(false);
                send(&mut c.conn, &Reply::Refused { error: "no request line within 1 s".into() });
            } else {
                waiting.push(c);
            }
        }
        self.incoming = waiting;
        done
    }

    /// Sends the pending change's acknowledgements that are due.
    fn acknowledge(&mut self, ledger: &Ledger, lines: &mut Vec<String>) {
        let Some(p) = self.pending.as_mut() else { return };
        let Some(a) = ledger.scheduled.get(p.epoch as usize - 1) else { return };
        if !p.scheduled {
            p.scheduled = true;
            send(&mut p.conn, &Reply::Scheduled { epoch: p.epoch, tick: a.tick, requested: p.requested, seen: p.seen });
        }
        if ledger.tuned.epoch_in_force() >= p.epoch {
            let t = ledger.exp().time_of(a.tick);
            send(&mut p.conn, &Reply::Applied { epoch: p.epoch, tick: a.tick, t });
            lines.push(format!("{} at t = {t:.3} s", a.event()));
            self.pending = None;
        }
    }

    /// One connection: its request, validated and sent, or refused.
    fn take(&mut self, mut conn: UnixStream, line: &str, ledger: &Ledger, requests: &Outlet<Tune>) -> Option<String> {
        // Replies are short: written blocking, so none is cut off.
        let _ = conn.set_nonblocking(false);
        if peer_uid(&conn) != Some(common::os::user_dir::uid()) {
            send(&mut conn, &Reply::Refused { error: "only the run's own user may tune it".into() });
            return None;
        }
        let refuse = |mut conn: UnixStream, error: String| {
            send(&mut conn, &Reply::Refused { error });
            None
        };
        let request: Request = match serde_json::from_str(line) {
            Ok(r) => r,
            Err(e) => return refuse(conn, format!("not a tune request ({e})")),
        };
        if let Some(p) = &self.pending {
            let when =
                ledger.scheduled.get(p.epoch as usize - 1).map_or("its tick".into(), |a| format!("tick {}", a.tick));
            return refuse(conn, format!("change {} is pending until {when}: one change at a time", p.epoch));
        }
        let change = request.change;
        let exp = ledger.exp();
        let checked = change
            .requested_tick(exp)
            .and_then(|tick| change.over(ledger.tuned.newest(), ledger.injected()).map(|_| tick));
        let requested = match checked {
            Ok(t) => t,
            Err(e) => return refuse(conn, e.to_string()),
        };
        let seen = ledger.tick();
        if let Some(k) = requested.filter(|&k| k <= seen + 1) {
            let e = common::config::ConfigError {
                field: "--at-tick".into(),
                value: k.to_string(),
                accepted: format!("a tick after {} (the run is at tick {seen})", seen + 1),
            };
            return refuse(conn, e.to_string());
        }
        let epoch = self.sent + 1;
        let wire = match change.to_wire(epoch, requested.unwrap_or(TUNE_NEXT)) {
            Ok(w) => w,
            Err(e) => return refuse(conn, e.to_string()),
        };
        if let Err(e) = requests.send_notifying(wire, 0) {
            return refuse(conn, format!("could not reach the plant: {e}"));
        }
        self.sent = epoch;
        self.pending = Some(Pending { conn, epoch, requested, seen, scheduled: false });
        Some(format!("change {epoch} sent to the plant at tick {seen}: {}", change.flags()))
    }

    /// The run is over: a change still pending is answered with why it never took
    /// effect.
    pub fn finish(&mut self, ledger: &Ledger) {
        let mut lines = Vec::new();
        self.acknowledge(ledger, &mut lines);
        if let Some(mut p) = self.pending.take() {
            let last = ledger.tick();
            let reason = match ledger.scheduled.get(p.epoch as usize - 1) {
                Some(a) => format!("the run ended at tick {last}, before tick {}", a.tick),
                None => format!("the run ended at tick {last}, before the plant took the change"),
            };
            send(&mut p.conn, &Reply::Ended { reason });
        }
        self.refuse_the_rest("the run ended before it took this request");
        self.finished = true;
    }

    /// Answers every client not served yet (in the backlog or sending its line).
    fn refuse_the_rest(&mut self, why: &str) {
        while let Ok((conn, _)) = self.listener.accept() {
            self.incoming.push(Incoming { conn, line: Vec::new(), since: std::time::Instant::now() });
        }
        for mut c in self.incoming.drain(..) {
            let _ = c.conn.set_nonblocking(false);
            send(&mut c.conn, &Reply::Ended { reason: why.into() });
        }
    }
}

impl Drop for TuneServer {
    /// On every way out of a run (an error too): whoever still waits is told, and the
    /// socket file goes.
    fn drop(&mut self) {
        if let Some(mut p) = self.pending.take() {
            let reason = format!("the run ended with an error before change {} was confirmed in force", p.epoch);
            send(&mut p.conn, &Reply::Ended { reason });
        }
        self.refuse_the_rest(if self.finished {
            "the run ended before it took this request"
        } else {
            "the run ended with an error before it took this request"
        });
        let _ = std::fs::remove_file(&self.path);
    }
}
