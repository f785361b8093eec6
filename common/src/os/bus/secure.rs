//! Secure links for `--transport zenoh`: every link mutual TLS with one CA, and access
//! rules by certificate name, so that only the run's own processes and the invited
//! controller take part, and each may publish only what its role publishes.
//!
//! Two identities: the run's (the supervisor's certificate, which the plant and the
//! injector share: they are its children on its host) and the controller's (a
//! certificate of its own, with the name the supervisor was given). Zenoh enforces the
//! rules in every process, on every link, by the certificate of the peer on that link:
//! a peer of another name gets nothing and nothing it sends is taken (Zenoh's default
//! permission is deny), the controller may publish only controls and sees only states
//! and changes.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::config::{bad, ConfigError};

/// The certificate name the controller must carry unless the run is given another.
pub const DEFAULT_CONTROLLER_NAME: &str = "cmm-controller";

/// One process's files for its links: read on its own host, never sent to another.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkFiles {
    /// Mutual TLS on every link.
    pub tls: Option<TlsFiles>,
    /// A Zenoh configuration (json5) under the run's own settings.
    pub zenoh_config: Option<PathBuf>,
}

/// The PEM files of mutual TLS.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TlsFiles {
    /// The CA that signed every certificate of the run.
    pub ca: PathBuf,
    /// This process's certificate.
    pub cert: PathBuf,
    /// Its private key.
    pub key: PathBuf,
}

/// Who may take part in a run with secure links (sent to the controller with the spec).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Identities {
    /// The common name of the run's certificate: supervisor, plant and injector.
    pub run: String,
    /// The common name of the controller's certificate; `None`: the supervisor starts
    /// the controller, with the run's certificate.
    pub controller: Option<String>,
}

/// The TLS flags of every binary that opens secure links.
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsArgs {
    /// With --transport zenoh: the CA certificate (PEM) that signed every certificate of
    /// the run; with --tls-cert and --tls-key every link is mutual TLS
    #[arg(long, value_name = "FILE", requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// With --transport zenoh: this side's certificate (PEM), signed by --tls-ca
    #[arg(long, value_name = "FILE", requires_all = ["tls_ca", "tls_key"])]
    pub tls_cert: Option<PathBuf>,
    /// With --transport zenoh: the private key (PEM) of --tls-cert
    #[arg(long, value_name = "FILE", requires_all = ["tls_ca", "tls_cert"])]
    pub tls_key: Option<PathBuf>,
}

impl TlsArgs {
    /// Whether any TLS flag was given.
    pub fn any(&self) -> bool {
        self.tls_ca.is_some() || self.tls_cert.is_some() || self.tls_key.is_some()
    }

    /// Checks the files before anything starts: certificates that parse, are valid now
    /// and are signed by the CA, and a key. Paths become absolute (children may start
    /// elsewhere).
    pub fn resolve(&self) -> Result<Option<TlsFiles>, ConfigError> {
        match (&self.tls_ca, &self.tls_cert, &self.tls_key) {
            (Some(ca), Some(cert), Some(key)) => {
                let ca = absolute("--tls-ca", ca)?;
                let cert = absolute("--tls-cert", cert)?;
                let key = absolute("--tls-key", key)?;
                check_certificates(&ca, &cert)?;
                check_key(&key)?;
                Ok(Some(TlsFiles { ca, cert, key }))
            }
            (None, None, None) => Ok(None),
            _ => {
                let given = [("--tls-ca", &self.tls_ca), ("--tls-cert", &self.tls_cert), ("--tls-key", &self.tls_key)];
                let (field, _) = given.iter().find(|(_, v)| v.is_none()).expect("one is missing");
                Err(bad(field, "(none)", "a file: --tls-ca, --tls-cert and --tls-key go together"))
            }
        }
    }
}

/// The link flags of every binary that joins a run over Zenoh.
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkArgs {
    /// Mutual TLS on every link.
    #[command(flatten)]
    pub tls: TlsArgs,
    /// With --transport zenoh: a Zenoh configuration (json5) to start from; the run sets
    /// its endpoints, TLS files and access rules itself and refuses a file that sets them
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

impl LinkArgs {
    /// Whether any link flag was given.
    pub fn any(&self) -> bool {
        self.tls.any() || self.zenoh_config.is_some()
    }

    /// Checks every file before anything starts ([`TlsArgs::resolve`], and a Zenoh
    /// configuration that leaves the run's settings alone).
    pub fn resolve(&self) -> Result<LinkFiles, ConfigError> {
        let tls = self.tls.resolve()?;
        let zenoh_config = match &self.zenoh_config {
            Some(p) => {
                let p = absolute("--zenoh-config", p)?;
                check_zenoh_config(&p)?;
                Some(p)
            }
            None => None,
        };
        Ok(LinkFiles { tls, zenoh_config })
    }
}

fn absolute(field: &str, path: &Path) -> Result<PathBuf, ConfigError> {
    std::fs::canonicalize(path)
        .and_then(|p| std::fs::File::open(&p).map(|_| p))
        .map_err(|e| bad(field, path.display(), &format!("a file this user can read ({e})")))
}

/// `check` of the first certificate in the PEM file `path` (`field` names it in errors).
fn with_certificate<T>(
    field: &str,
    path: &Path,
    check: impl FnOnce(&x509_parser::certificate::X509Certificate) -> Result<T, ConfigError>,
) -> Result<T, ConfigError> {
    let bytes = std::fs::read(path).map_err(|e| bad(field, path.display(), &format!("a readable file ({e})")))?;
    let (_, pem) = x509_parser::pem::parse_x509_pem(&bytes)
        .map_err(|e| bad(field, path.display(), &format!("a PEM certificate ({e})")))?;
    if pem.label != "CERTIFICATE" {
        return Err(bad(field, path.display(), &format!("a PEM CERTIFICATE (this file holds a {})", pem.label)));
    }
    let (_, cert) = x509_parser::parse_x509_certificate(&pem.contents)
        .map_err(|e| bad(field, path.display(), &format!("an X.509 certificate ({e})")))?;
    check(&cert)
}

/// The common name of the certificate in `path` (PEM).
pub fn common_name(field: &str, path: &Path) -> Result<String, ConfigError> {
    with_certificate(field, path, |cert| {
        let cn = cert.subject().iter_common_name().next().and_then(|cn| cn.as_str().ok());
        cn.map(str::to_owned).ok_or_else(|| bad(field, path.display(), "a certificate whose subject has a common name"))
    })
}

fn check_certificates(ca: &Path, cert: &Path) -> Result<(), ConfigError> {
    let valid_now = |field: &str, path: &Path, c: &x509_parser::certificate::X509Certificate| {
        if c.validity().is_valid() {
            Ok(())
        } else {
            let v = c.validity();
            Err(bad(
                field,
                path.display(),
                &format!("a certificate valid now (valid {} to {})", v.not_before, v.not_after),
            ))
        }
    };
    with_certificate("--tls-ca", ca, |ca_x| {
        with_certificate("--tls-cert", cert, |x| {
            valid_now("--tls-ca", ca, ca_x)?;
            valid_now("--tls-cert", cert, x)?;
            if !ca_x.is_ca() {
                return Err(bad("--tls-ca", ca.display(), "a CA certificate (basic constraints CA:TRUE)"));
            }
            x.verify_signature(Some(ca_x.public_key())).map_err(|_| {
                bad("--tls-cert", cert.display(), &format!("a certificate signed by --tls-ca {}", ca.display()))
            })
        })
    })?;
    common_name("--tls-cert", cert).map(|_| ())
}

/// What a process does with its certificate on the run's links.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CertUse {
    /// The run's (supervisor, plant, injector): it listens at this IP, where the plant and
    /// the controller check it, and connects to the others as a client.
    Serves(std::net::IpAddr),
    /// A controller's: it only connects.
    Connects,
}

/// Checks that `cert` (`--tls-cert`) is fit for `what` before anything starts: TLS
/// would refuse it only at the first handshake (rustls: "UnsupportedCertificate"), after
/// the connect timeout, as a fault of another process.
pub fn check_use(cert: &Path, what: CertUse) -> Result<(), ConfigError> {
    with_certificate("--tls-cert", cert, |x| fit_for(cert, x, what))
}

/// [`check_use`] of the parsed certificate `x` of the file `cert`.
fn fit_for(cert: &Path, x: &x509_parser::certificate::X509Certificate, what: CertUse) -> Result<(), ConfigError> {
    let unreadable =
        |e: x509_parser::error::X509Error| bad("--tls-cert", cert.display(), &format!("readable extensions ({e})"));
    // No extended key usage: every use is allowed (RFC 5280, 4.2.1.12); with one, rustls
    // (webpki) takes only the purpose itself, not anyExtendedKeyUsage.
    let (server, client) = match x.extended_key_usage().map_err(unreadable)? {
        Some(u) => (u.value.server_auth, u.value.client_auth),
        None => (true, true),
    };
    let fix = "make it with scripts/make-certs.sh cert DIR NAME IP";
    match what {
        CertUse::Connects if !client => {
            Err(bad("--tls-cert", cert.display(), "a certificate for TLS clients (extended key usage clientAuth)"))
        }
        CertUse::Connects => Ok(()),
        CertUse::Serves(_) if !(server && client) => {
            let lacks = match (server, client) {
                (true, _) => "clientAuth",
                (false, true) => "serverAuth: a client's, such as a controller's",
                (false, false) => "both",
            };
            let accepted = format!(
                "the run's certificate, for TLS servers and clients (extended key usage serverAuth and clientAuth; this one lacks {lacks}): {fix}"
            );
            Err(bad("--tls-cert", cert.display(), &accepted))
        }
        CertUse::Serves(ip) => {
            let names = x.subject_alternative_name().map_err(unreadable)?;
            let ips: Vec<std::net::IpAddr> = names
                .iter()
                .flat_map(|n| n.value.general_names.iter())
                .filter_map(|g| match g {
                    x509_parser::extensions::GeneralName::IPAddress(b) => ip_of(b),
                    _ => None,
                })
                .collect();
            if ips.contains(&ip) {
                Ok(())
            } else {
                let has = ips.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ");
                let has = if has.is_empty() { "none".to_owned() } else { has };
                Err(bad(
                    "--tls-cert",
                    cert.display(),
                    &format!("a certificate for {ip}, where the run listens and its peers check it (its addresses: {has}): {fix}"),
                ))
            }
        }
    }
}

/// An IP address as a certificate holds it (4 or 16 bytes).
fn ip_of(bytes: &[u8]) -> Option<std::net::IpAddr> {
    match bytes.len() {
        4 => <[u8; 4]>::try_from(bytes).ok().map(std::net::IpAddr::from),
        16 => <[u8; 16]>::try_from(bytes).ok().map(std::net::IpAddr::from),
        _ => None,
    }
}

fn check_key(key: &Path) -> Result<(), ConfigError> {
    let bytes = std::fs::read(key).map_err(|e| bad("--tls-key", key.display(), &format!("a readable file ({e})")))?;
    match x509_parser::pem::parse_x509_pem(&bytes) {
        Ok((_, pem)) if pem.label.ends_with("PRIVATE KEY") => Ok(()),
        Ok((_, pem)) => {
            Err(bad("--tls-key", key.display(), &format!("a PEM PRIVATE KEY (this file holds a {})", pem.label)))
        }
        Err(e) => Err(bad("--tls-key", key.display(), &format!("a PEM private key ({e})"))),
    }
}

/// The settings a run makes itself: a configuration given with `--zenoh-config` may
/// not set them (it would be overridden without a word, or weaken the run).
pub const RUN_SETTINGS: &[&str] = &[
    "mode",
    "scouting/multicast/enabled",
    "scouting/gossip/enabled",
    "listen/endpoints",
    "connect/endpoints",
    "connect/timeout_ms",
    "connect/exit_on_failure",
    "connect/retry",
    "transport/unicast/lowlatency",
    "transport/unicast/qos/enabled",
    "transport/link/tls",
    "access_control",
];

/// Refuses a Zenoh configuration that does not parse or sets one of [`RUN_SETTINGS`].
pub fn check_zenoh_config(path: &Path) -> Result<zenoh::Config, ConfigError> {
    // json5's parse errors draw the line and a caret over several lines: one line here.
    let one_line = |e: &dyn std::fmt::Display| e.to_string().split_whitespace().collect::<Vec<_>>().join(" ");
    let given = zenoh::Config::from_file(path).map_err(|e| {
        bad("--zenoh-config", path.display(), &format!("a Zenoh json5 configuration ({})", one_line(&e)))
    })?;
    let default = zenoh::Config::default();
    for key in RUN_SETTINGS {
        if given.get_json(key).ok() != default.get_json(key).ok() {
            return Err(bad(
                "--zenoh-config",
                path.display(),
                &format!("a configuration that leaves `{key}` alone (the run sets it: {})", RUN_SETTINGS.join(", ")),
            ));
        }
    }
    Ok(given)
}

/// Zenoh's TLS settings for `tls`: mutual, server names checked. Not
/// `close_link_on_expiration`: zenoh-link-commons 1.10.2 panics closing such a link
/// (its expiration task's handle taken twice, tls.rs:192); certificates are checked to
/// be valid when a run starts, and a peer's at every handshake.
pub fn tls_settings(tls: &TlsFiles) -> Value {
    let path = |p: &Path| p.display().to_string();
    json!({
        "root_ca_certificate": path(&tls.ca),
        "listen_certificate": path(&tls.cert),
        "listen_private_key": path(&tls.key),
        "connect_certificate": path(&tls.cert),
        "connect_private_key": path(&tls.key),
        "enable_mtls": true,
        "verify_name_on_connect": true,
        "close_link_on_expiration": false,
    })
}

/// Every message kind Zenoh's access control knows.
const ALL: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// Zenoh's access rules for run `run_id` (keys `cmm/<run_id>/...`, see `net.rs`).
///
/// Each rule speaks of the peer on a link: `ingress` is what the peer may send, `egress`
/// what may be sent to it. The run's identity may publish states, disturbances and
/// changes (and controls only when the controller is its own child); the controller may
/// publish controls, subscribe to states and changes, declare the ports of those three
/// (the plant counts them before tick 0: no other role's), ask for the spec and look at
/// who else is there; to the controller go only states, changes and declarations.
/// Anything else, and any other peer, is denied.
pub fn access_rules(run_id: &str, who: &Identities) -> Value {
    let k = |s: &str| format!("cmm/{run_id}/{s}");
    let mut run_publishes = vec![k("state"), k("disturbance"), k("tune/**")];
    if who.controller.is_none() {
        run_publishes.push(k("control"));
    }
    let not_put: Vec<&str> = ALL.iter().copied().filter(|m| !matches!(*m, "put" | "delete")).collect();
    let rule = |id: &str, messages: &[&str], flow: &str, keys: Vec<String>| json!({ "id": id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": keys });
    let mut rules = vec![
        rule("run-publishes", &["put", "delete"], "ingress", run_publishes),
        rule("run-declares", &not_put, "ingress", vec![k("**")]),
        rule("to-run", &ALL, "egress", vec![k("**")]),
    ];
    let mut subjects = vec![json!({ "id": "run", "cert_common_names": [who.run] })];
    let mut policies = vec![json!({ "rules": ["run-publishes", "run-declares", "to-run"], "subjects": ["run"] })];
    if let Some(controller) = &who.controller {
        rules.push(rule("controller-publishes", &["put"], "ingress", vec![k("control")]));
        rules.push(rule(
            "controller-subscribes",
            &["declare_subscriber"],
            "ingress",
            vec![k("state"), k("tune/applied")],
        ));
        let own_ports = vec![k("ports/control/pub/**"), k("ports/state/sub/**"), k("ports/tune/applied/sub/**")];
        rules.push(rule("controller-ports", &["liveliness_token"], "ingress", own_ports));
        rules.push(rule("controller-asks", &["query"], "ingress", vec![k("spec")]));
        let looks = ["declare_liveliness_subscriber", "liveliness_query"];
        rules.push(rule("controller-looks", &looks, "ingress", vec![k("ports/**")]));
        rules.push(rule("to-controller-samples", &["put"], "egress", vec![k("state"), k("tune/applied")]));
        rules.push(rule("to-controller-declarations", &not_put, "egress", vec![k("**")]));
        subjects.push(json!({ "id": "controller", "cert_common_names": [controller] }));
        policies.push(json!({
            "rules": [
                "controller-publishes",
                "controller-subscribes",
                "controller-ports",
                "controller-asks",
                "controller-looks",
                "to-controller-samples",
                "to-controller-declarations",
            ],
            "subjects": ["controller"],
        }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// What a peer on a new link is to this run, by its certificate's common name.
pub fn judge_peer(who: &Identities, name: Option<&str>) -> Result<(), String> {
    match name {
        Some(n) if n == who.run || who.controller.as_deref() == Some(n) => Ok(()),
        Some(n) => Err(format!(
            "its certificate is {n:?}, not this run's ({:?}) nor its controller's ({})",
            who.run,
            who.controller.as_deref().map_or("none invited".to_owned(), |c| format!("{c:?}"))
        )),
        None => Err("it showed no certificate".to_owned()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn who(controller: Option<&str>) -> Identities {
        Identities { run: "cmm-run".into(), controller: controller.map(str::to_owned) }
    }

    /// The allowed (flow, message, key) triples of `subject` in `rules`.
    fn allowed(rules: &Value, subject: &str) -> Vec<(String, String, String)> {
        let ids: Vec<&Value> = rules["policies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|p| p["subjects"].as_array().unwrap().iter().any(|s| s == subject))
            .flat_map(|p| p["rules"].as_array().unwrap())
            .collect();
        let mut out = Vec::new();
        for r in rules["rules"].as_array().unwrap().iter().filter(|r| ids.contains(&&r["id"])) {
            assert_eq!(r["permission"], "allow", "only allow rules: the default is deny");
            for f in r["flows"].as_array().unwrap() {
                for m in r["messages"].as_array().unwrap() {
                    for k in r["key_exprs"].as_array().unwrap() {
                        out.push((f.as_str().unwrap().into(), m.as_str().unwrap().into(), k.as_str().unwrap().into()));
                    }
                }
            }
        }
        out
    }

    /// Whether `key` (literal) matches the key expression `expr` (`**` only at the end,
    /// matching zero or more chunks, as in Zenoh: `a/**` matches `a`).
    fn matches(expr: &str, key: &str) -> bool {
        match expr.strip_suffix("/**") {
            Some(prefix) => key == prefix || key.starts_with(&format!("{prefix}/")),
            None => expr == key,
        }
    }

    fn may(rules: &Value, subject: &str, flow: &str, message: &str, key: &str) -> bool {
        allowed(rules, subject).iter().any(|(f, m, k)| f == flow && m == message && matches(k, key))
    }

    #[test]
    fn only_the_invited_controller_publishes_controls_and_only_the_run_publishes_the_rest() {
        let rules = access_rules("r1", &who(Some("cmm-controller")));
        assert_eq!(rules["default_permission"], "deny");
        assert!(may(&rules, "controller", "ingress", "put", "cmm/r1/control"));
        assert!(!may(&rules, "run", "ingress", "put", "cmm/r1/control"), "the run's processes publish no control");
        for key in ["cmm/r1/state", "cmm/r1/disturbance", "cmm/r1/tune/request", "cmm/r1/tune/applied"] {
            assert!(!may(&rules, "controller", "ingress", "put", key), "the controller may not publish {key}");
            assert!(may(&rules, "run", "ingress", "put", key), "the run publishes {key}");
        }
        // What the controller sees: states and changes, never disturbances or requests.
        for (key, sees) in [
            ("cmm/r1/state", true),
            ("cmm/r1/tune/applied", true),
            ("cmm/r1/disturbance", false),
            ("cmm/r1/tune/request", false),
        ] {
            assert_eq!(may(&rules, "controller", "egress", "put", key), sees, "{key}");
        }
        assert!(may(&rules, "controller", "ingress", "query", "cmm/r1/spec"), "the handshake");
        assert!(!may(&rules, "controller", "ingress", "query", "cmm/r1/state"), "no other query");
        // Its own ports' tokens, never another role's (the plant counts them before tick 0).
        for (port, own) in [
            ("control/pub", true),
            ("state/sub", true),
            ("tune/applied/sub", true),
            ("state/pub", false),
            ("disturbance/pub", false),
            ("tune/request/pub", false),
            ("control/sub", false),
        ] {
            let key = format!("cmm/r1/ports/{port}/controller-1-0");
            assert_eq!(may(&rules, "controller", "ingress", "liveliness_token", &key), own, "{port}");
        }
        for key in ["cmm/r1/disturbance", "cmm/r1/tune/request", "cmm/r1/control"] {
            assert!(!may(&rules, "controller", "ingress", "declare_subscriber", key), "subscribing to {key}");
        }
        assert!(!may(&rules, "controller", "ingress", "reply", "cmm/r1/spec"), "the controller answers no query");
        assert!(!may(&rules, "controller", "ingress", "declare_queryable", "cmm/r1/spec"));
        // Nothing outside the run's keys, for anyone.
        for subject in ["run", "controller"] {
            for m in ALL {
                assert!(!may(&rules, subject, "ingress", m, "cmm/r2/control"), "{subject} {m} in another run");
                assert!(!may(&rules, subject, "egress", m, "cmm/r2/state"), "{subject} {m} in another run");
            }
        }
        // A name the rules do not know has no rule at all: Zenoh's default, deny.
        assert!(allowed(&rules, "intruder").is_empty());
    }

    #[test]
    fn a_controller_started_by_the_supervisor_publishes_under_the_run_identity() {
        let rules = access_rules("r1", &who(None));
        assert!(may(&rules, "run", "ingress", "put", "cmm/r1/control"));
        assert!(allowed(&rules, "controller").is_empty(), "no controller identity is invited");
        assert_eq!(rules["subjects"].as_array().unwrap().len(), 1);
    }

    #[test]
    fn the_rules_are_a_configuration_zenoh_accepts() {
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &access_rules("r1", &who(Some("c"))).to_string()).unwrap();
        let tls = TlsFiles { ca: "/ca.pem".into(), cert: "/c.pem".into(), key: "/c.key".into() };
        c.insert_json5("transport/link/tls", &tls_settings(&tls).to_string()).unwrap();
        assert!(c.get_json("access_control/enabled").unwrap().contains("true"));
    }

    #[test]
    fn a_peer_is_judged_by_its_certificate_name() {
        let w = who(Some("cmm-controller"));
        assert!(judge_peer(&w, Some("cmm-run")).is_ok());
        assert!(judge_peer(&w, Some("cmm-controller")).is_ok());
        let e = judge_peer(&w, Some("intruder")).unwrap_err();
        assert!(e.contains("\"intruder\"") && e.contains("\"cmm-controller\""), "{e}");
        assert!(judge_peer(&w, None).unwrap_err().contains("no certificate"));
        assert!(judge_peer(&who(None), Some("cmm-controller")).unwrap_err().contains("none invited"));
    }
}
