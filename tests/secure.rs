//! Secure links (`--tls-ca`, `--tls-cert`, `--tls-key`) end to end: certificates made
//! with scripts/make-certs.sh (openssl), the run across two network namespaces (root),
//! peers without a certificate, with one from another CA, with an expired one and with
//! a valid one of another name, each refused and named by the supervisor while the run
//! still equals `sim` byte for byte; the flags' misuse refused in one line. Every test
//! that runs processes takes the machine-wide lock (`serial`).

mod support;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use support::certs::Certs;
use support::hosts::Hosts;
use support::{command, scratch, serial, sim_trace, supervisor, waiting_for_a_controller};

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The lines of a child's stderr as they come (read by a thread), and all of them.
struct Lines {
    rx: Receiver<String>,
    seen: Vec<String>,
}

impl Lines {
    fn of(child: &mut Child) -> Lines {
        let pipe = child.stderr.take().expect("stderr piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        Lines { rx, seen: Vec::new() }
    }

    /// Waits for the next line that contains every one of `parts`; panics after
    /// `timeout`, with everything seen.
    fn wait_for(&mut self, parts: &[&str], timeout: Duration) -> String {
        let until = Instant::now() + timeout;
        loop {
            match self.rx.recv_timeout(until.saturating_duration_since(Instant::now())) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if parts.iter().all(|p| line.contains(p)) {
                        return line;
                    }
                }
                Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {
                    panic!("no line with {parts:?} in {timeout:?}; stderr so far:\n{}", self.seen.join("\n"))
                }
            }
        }
    }

    /// Every line, once the child has ended.
    fn rest(mut self) -> Vec<String> {
        self.seen.extend(self.rx.iter());
        self.seen
    }
}

/// Runs `c` until it names itself refused on `lines` (the supervisor's stderr) with a
/// line holding every one of `parts`, then kills it: an attacker that would retry forever.
fn refused(lines: &mut Lines, mut c: Command, parts: &[&str]) -> String {
    let mut child = c.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let line = lines.wait_for(parts, Duration::from_secs(30));
    let _ = child.kill();
    let _ = child.wait();
    line
}

/// Starts the intruder (`c`, with its certificate flags if any) on run `run_id` at both
/// of its ports, publishing for 8 s; returns once it publishes.
fn publishing_intruder(mut c: Command, run_id: &str, ports: [&str; 2]) -> (Child, Lines) {
    c.args(["--run-id", run_id, "--seconds", "8", "--connect", ports[0], "--connect", ports[1]]);
    let mut intruder = c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut lines = Lines::of(&mut intruder);
    lines.wait_for(&["intruder: publishing"], Duration::from_secs(30));
    (intruder, lines)
}

/// The run, across two namespaces: the supervisor and plant in one, listening with
/// mutual TLS; in the other, one attacker after another, each refused and named, then
/// an intruder with a valid certificate of another name publishing controls, states and
/// disturbances throughout, and the invited controller: the run equals `sim` byte for
/// byte, the intruder heard no state, and the summary lists every refusal.
#[test]
fn only_the_invited_controller_joins_a_run_with_secure_links() {
    if !support::root_or_skip("only_the_invited_controller_joins_a_run_with_secure_links", "network namespaces") {
        return;
    }
    let _g = serial();
    let dir = scratch("only_the_invited_controller_joins_a_run_with_secure_links");
    let hosts = Hosts::new("sec");
    let certs = Certs::make(&dir, &hosts.addr[0]);
    let (supervisor_at, plant_at) = (format!("{}:7447", hosts.addr[0]), format!("{}:7448", hosts.addr[0]));
    let run_id = "ts-secure";
    let exp = ["--disturbance", "10", "--duration", "1"];
    let (csv, sum) = (dir.join("run.csv"), dir.join("run.json"));
    let flags = [&certs.flags("lab", "cmm-run")[..], &exp.map(str::to_owned)].concat();
    let listen = format!("tls/{supervisor_at}");
    let mut sup = waiting_for_a_controller(hosts.command(0, "supervisor"), run_id, &listen, flags, &csv, &sum);
    let mut lines = Lines::of(&mut sup);
    lines.wait_for(&["waiting for a controller"], Duration::from_secs(30));
    let openssl = |at: &str, cert: Option<(&str, &str)>| {
        let mut c = hosts.program(1, Path::new("openssl"));
        c.args(["s_client", "-connect", at, "-CAfile", &certs.file("lab", "ca.pem")]);
        if let Some((lab, name)) = cert {
            c.args([
                "-cert",
                &certs.file(lab, &format!("{name}.pem")),
                "-key",
                &certs.file(lab, &format!("{name}.key")),
            ]);
        }
        c
    };
    let controller = |flags: Vec<String>, scheme: &str| {
        let mut c = hosts.command(1, "controller");
        c.args(["--transport", "zenoh", "--connect", &format!("{scheme}/{supervisor_at}"), "--run-id", run_id]);
        c.args(flags);
        c
    };
    // No certificate, at either port: the handshake fails, and who listens says so.
    refused(&mut lines, openssl(&supervisor_at, None), &["supervisor: refused a TLS link", "no certificate"]);
    refused(&mut lines, openssl(&plant_at, None), &["plant: refused a TLS link", "no certificate"]);
    // A controller that speaks plain TCP to the TLS port.
    refused(&mut lines, controller(vec![], "tcp"), &["supervisor: refused a TLS link"]);
    // A controller of another lab: its CA signed neither side.
    refused(&mut lines, controller(certs.flags("other", "cmm-controller"), "tls"), &["supervisor: refused a TLS link"]);
    // The invited name and this lab's CA, but expired (the controller itself refuses to
    // start with it: openssl presents it).
    refused(
        &mut lines,
        openssl(&supervisor_at, Some(("expired", "cmm-controller"))),
        &["refused a TLS link", "xpired"],
    );
    // A valid certificate of this lab with another name: linked, named, given nothing
    // (not even the spec).
    refused(
        &mut lines,
        controller(certs.flags("lab", "intruder"), "tls"),
        &["supervisor: refused the peer", "\"intruder\""],
    );
    // The same intruder, knowing the run's id and addresses, joins both and publishes.
    let mut c = hosts.command(1, "intruder");
    c.args(certs.flags("lab", "intruder"));
    let (intruder, intruder_lines) =
        publishing_intruder(c, run_id, [&format!("tls/{supervisor_at}"), &format!("tls/{plant_at}")]);
    lines.wait_for(&["plant: refused the peer", "\"intruder\""], Duration::from_secs(10));
    // The invited controller, while the intruder goes on.
    let ctl = controller(certs.flags("lab", "cmm-controller"), "tls").output().unwrap();
    let status = sup.wait().unwrap();
    let err = lines.rest().join("\n");
    assert!(ctl.status.success(), "controller: {}\nsupervisor: {err}", stderr(&ctl));
    assert!(status.success(), "supervisor: {err}");
    let report = intruder.wait_with_output().unwrap();
    let _ = intruder_lines.rest();
    assert!(report.status.success(), "intruder: {}", stderr(&report));
    let report: serde_json::Value = serde_json::from_slice(&report.stdout).unwrap();
    assert!(report["spec"].as_str().unwrap().starts_with("none"), "the intruder was given the spec: {report}");
    assert!(report["controls"].as_u64() > Some(1000), "the intruder published: {report}");
    assert_eq!(report["states_heard"], 0, "a refused peer hears no state: {report}");
    // Nothing of the intruder's was applied: the run is sim's, byte for byte.
    assert!(std::fs::read(&csv).unwrap() == sim_trace(&dir, "secure", &exp), "the secure run differs from sim");
    let summary = support::summary(&sum);
    let refused = summary.refused_peers.expect("a run with secure links lists its refusals");
    eprintln!("the supervisor refused:\n  {}", refused.named.join("\n  "));
    assert_eq!(refused.count, refused.named.len() as u64, "far fewer than would go unnamed");
    for what in ["no certificate", "InvalidContentType", "xpired", "\"intruder\""] {
        assert!(refused.named.iter().any(|l| l.contains(what)), "{what} not in the summary: {refused:?}");
    }
}

/// Misuse of the secure-link flags: one line naming the flag, exit 2, nothing started.
#[test]
fn secure_link_flags_are_checked() {
    let dir = scratch("secure_link_flags_are_checked");
    let certs = Certs::make(&dir, "127.0.0.1");
    let lab = certs.flags("lab", "cmm-run");
    let with = |flag: &str, value: String| replaced(&lab, flag, value);
    let config = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let zenoh = ["--transport", "zenoh"].map(str::to_owned).to_vec();
    let s = |v: &[&str]| v.iter().map(|a| a.to_string()).collect::<Vec<_>>();
    let cases: Vec<(Vec<String>, &str)> = vec![
        // Another host may reach it, and nothing authenticates who does.
        ([&zenoh[..], &s(&["--listen", "tcp/10.231.7.1:7447"])].concat(), "--insecure"),
        ([&zenoh[..], &s(&["--listen", "tls/127.0.0.1:7447"])].concat(), "--listen"),
        ([&zenoh[..], &lab[..4]].concat(), "--tls-key"),
        ([&zenoh[..], &with("--tls-cert", certs.file("other", "cmm-controller.pem"))].concat(), "signed by --tls-ca"),
        ([&zenoh[..], &with("--tls-ca", certs.file("lab", "cmm-run.pem"))].concat(), "a CA certificate"),
        ([&zenoh[..], &with("--tls-key", certs.file("lab", "cmm-run.pem"))].concat(), "PRIVATE KEY"),
        ([&zenoh[..], &with("--tls-cert", certs.file("expired", "cmm-controller.pem"))].concat(), "valid now"),
        ([&zenoh[..], &with("--tls-cert", dir.join("absent.pem").to_str().unwrap().into())].concat(), "--tls-cert"),
        ([&zenoh[..], &lab[..], &s(&["--insecure"])].concat(), "--insecure"),
        // A controller's certificate (a client's) as the run's, and the run's for another
        // address: TLS would refuse either only at the first handshake.
        ([&zenoh[..], &certs.flags("lab", "cmm-controller")[..]].concat(), "serverAuth"),
        ([&zenoh[..], &lab[..], &s(&["--listen", "tls/127.0.0.2:7447"])].concat(), "a certificate for 127.0.0.2"),
        (
            [&zenoh[..], &lab[..], &s(&["--remote-controller", "--controller-name", "cmm-run"])].concat(),
            "--controller-name",
        ),
        ([&zenoh[..], &lab[..], &s(&["--controller-name", "cmm-controller"])].concat(), "--remote-controller"),
        (lab.clone(), "--transport zenoh"),
        (s(&["--insecure"]), "--transport zenoh"),
        (
            [
                &zenoh[..],
                &s(&["--zenoh-config", &config("listen.json5", "{listen: {endpoints: [\"tcp/0.0.0.0:1\"]}}")]),
            ]
            .concat(),
            "listen/endpoints",
        ),
        (
            [
                &zenoh[..],
                &s(&[
                    "--zenoh-config",
                    &config("acl.json5", "{access_control: {enabled: true, default_permission: \"allow\"}}"),
                ]),
            ]
            .concat(),
            "access_control",
        ),
        ([&zenoh[..], &s(&["--zenoh-config", &config("bad.json5", "{listen: ")])].concat(), "json5"),
    ];
    for (args, names) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = supervisor(&[&args[..], &["--duration", "0.1"]].concat());
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: ") && err.contains(names), "{args:?} should name {names}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}: started something");
    }
    let controller = certs.flags("lab", "cmm-controller");
    let join = |scheme: &str| s(&["--connect", &format!("{scheme}/127.0.0.1:1"), "--run-id", "x"]);
    for (args, names) in [
        (join("tls"), "--connect"),
        ([&join("tcp")[..], &controller[..]].concat(), "--connect"),
        ([&s(&["--spec", "{}"])[..], &controller[..]].concat(), "--connect"),
        ([&join("tls")[..], &controller[..], &s(&["--plant", "tcp/127.0.0.1:2"])].concat(), "--plant"),
        (
            [&join("tls")[..], &replaced(&controller, "--tls-ca", certs.file("other", "ca.pem"))[..]].concat(),
            "signed by --tls-ca",
        ),
        ([&join("tls")[..], &certs.server_only("lab", "server-only")[..]].concat(), "clientAuth"),
    ] {
        let out = command("controller").args(&args).output().unwrap();
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "controller {args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "controller {args:?}: {err}");
        assert!(err.contains(names), "controller {args:?} should name {names}: {err}");
    }
}

/// `flags` with `flag`'s value replaced by `value`.
fn replaced(flags: &[String], flag: &str, value: String) -> Vec<String> {
    let mut f = flags.to_vec();
    let i = f.iter().position(|a| a == flag).expect("the flag is there");
    f[i + 1] = value;
    f
}

/// The control of the refusal tests: the same intruder, let in (no TLS, loopback),
/// takes over the axes, so a run it cannot touch says something. Its controls are applied:
/// the run leaves `sim` (or diverges), and it heard the run's states.
#[test]
fn an_intruder_let_in_moves_the_axes() {
    let _g = serial();
    let dir = scratch("an_intruder_let_in_moves_the_axes");
    let port = support::free_port("127.0.0.1");
    let run_id = "ts-let-in";
    let exp = ["--disturbance", "10", "--duration", "1"];
    let (csv, sum) = (dir.join("run.csv"), dir.join("run.json"));
    let listen = format!("tcp/127.0.0.1:{port}");
    let mut sup = waiting_for_a_controller(command("supervisor"), run_id, &listen, exp, &csv, &sum);
    let mut lines = Lines::of(&mut sup);
    lines.wait_for(&["waiting for a controller"], Duration::from_secs(30));
    let (intruder, intruder_lines) =
        publishing_intruder(command("intruder"), run_id, [&listen, &format!("tcp/127.0.0.1:{}", port + 1)]);
    let ctl = command("controller")
        .args(["--transport", "zenoh", "--connect", &listen, "--run-id", run_id])
        .stderr(Stdio::null())
        .output()
        .unwrap();
    let status = sup.wait().unwrap();
    let err = lines.rest().join("\n");
    let report = intruder.wait_with_output().unwrap();
    let _ = intruder_lines.rest();
    let report: serde_json::Value = serde_json::from_slice(&report.stdout).unwrap();
    assert!(report["states_heard"].as_u64() > Some(0), "let in, it hears the states: {report}");
    let same = csv.exists() && std::fs::read(&csv).unwrap() == sim_trace(&dir, "let-in", &exp);
    assert!(
        !same,
        "the intruder's controls changed nothing (supervisor {status:?}, controller {:?}): {err}",
        ctl.status
    );
}
