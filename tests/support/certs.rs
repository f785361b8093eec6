//! A lab's certificates for the tests of secure links (tests/secure.rs, the bench's TLS
//! row), made with the project's own scripts/make-certs.sh (openssl).

use std::path::{Path, PathBuf};
use std::process::Command;

/// A lab's certificates, made by scripts/make-certs.sh: the lab's CA with the run's
/// certificate (valid for `run_ip`), the invited controller's and an intruder's;
/// another lab's CA and its own `cmm-controller`; the lab's `cmm-controller` expired.
pub struct Certs {
    dir: PathBuf,
}

impl Certs {
    pub fn make(dir: &Path, run_ip: &str) -> Certs {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/make-certs.sh");
        let make = |days: Option<&str>, args: &[&str]| {
            let mut c = Command::new("bash");
            c.arg(&script).args(args);
            if let Some(d) = days {
                c.env("DAYS", d);
            }
            let out = c.output().expect("bash runs");
            assert!(out.status.success(), "make-certs.sh {args:?}: {}", String::from_utf8_lossy(&out.stderr));
        };
        let d = |name: &str| dir.join(name).to_str().unwrap().to_owned();
        make(None, &["ca", &d("lab")]);
        make(None, &["cert", &d("lab"), "cmm-run", run_ip]);
        make(None, &["cert", &d("lab"), "cmm-controller"]);
        make(None, &["cert", &d("lab"), "intruder"]);
        make(None, &["ca", &d("other")]);
        make(None, &["cert", &d("other"), "cmm-controller"]);
        std::fs::create_dir_all(dir.join("expired")).unwrap();
        for f in ["ca.pem", "ca.key"] {
            std::fs::copy(dir.join("lab").join(f), dir.join("expired").join(f)).unwrap();
        }
        make(Some("-1"), &["cert", &d("expired"), "cmm-controller"]);
        Certs { dir: dir.to_owned() }
    }

    /// Certificate `name` of `lab` for TLS servers only (extended key usage serverAuth),
    /// which scripts/make-certs.sh never makes: a certificate from elsewhere.
    pub fn server_only(&self, lab: &str, name: &str) -> Vec<String> {
        let (key, pem, csr, ext) = (
            self.file(lab, &format!("{name}.key")),
            self.file(lab, &format!("{name}.pem")),
            self.file(lab, &format!("{name}.csr")),
            self.file(lab, &format!("{name}.ext")),
        );
        std::fs::write(
            &ext,
            "basicConstraints=critical,CA:FALSE\nextendedKeyUsage=serverAuth\nsubjectAltName=IP:127.0.0.1\n",
        )
        .unwrap();
        let (ca, ca_key) = (self.file(lab, "ca.pem"), self.file(lab, "ca.key"));
        let cn = format!("/CN={name}");
        for args in [
            &["genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", &key][..],
            &["req", "-new", "-key", &key, "-subj", &cn, "-out", &csr],
            &["x509", "-req", "-in", &csr, "-CA", &ca, "-CAkey", &ca_key, "-days", "1", "-extfile", &ext, "-out", &pem],
        ] {
            let out = Command::new("openssl").args(args).output().expect("openssl runs");
            assert!(out.status.success(), "openssl {args:?}: {}", String::from_utf8_lossy(&out.stderr));
        }
        self.flags(lab, name)
    }

    pub fn file(&self, lab: &str, name: &str) -> String {
        self.dir.join(lab).join(name).to_str().unwrap().to_owned()
    }

    /// The TLS flags of certificate `name` of `lab`, trusting that lab's CA.
    pub fn flags(&self, lab: &str, name: &str) -> Vec<String> {
        let (cert, key) = (self.file(lab, &format!("{name}.pem")), self.file(lab, &format!("{name}.key")));
        ["--tls-ca".to_owned(), self.file(lab, "ca.pem"), "--tls-cert".into(), cert, "--tls-key".into(), key].into()
    }
}
