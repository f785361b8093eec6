//! Processes of different builds refuse to run together, with one line naming both
//! builds: the supervisor checks its children's `--version` before anything starts, and
//! a child refuses a spec written by a supervisor of another build.

mod support;

use std::os::unix::fs::PermissionsExt;

use support::{bin_dir, children_of, command, scratch, serial, shm_files};

const OTHER: &str = "0.0.9+0123456789ab (cmm::State/v1, cmm::Control/v1, cmm::Disturbance/v1)";

fn version_of(name: &str) -> String {
    let out = command(name).arg("--version").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    text.strip_prefix(name).unwrap_or_else(|| panic!("{name} --version: {text}")).trim().to_owned()
}

#[test]
fn the_three_binaries_of_one_build_say_the_same_build() {
    let v = version_of("supervisor");
    assert_eq!(version_of("plant"), v);
    assert_eq!(version_of("controller"), v);
    assert_eq!(v, common::version::build(), "the tests are of the same build too");
    for t in common::version::SAMPLE_TYPES {
        assert!(v.contains(t), "{v} names the sample type {t}");
    }
}

#[test]
fn a_child_refuses_a_spec_of_another_build() {
    let exp = common::config::ExperimentArgs::default().resolve().unwrap();
    let live = common::options::LiveOptions { clock: common::options::ClockMode::Lockstep, ..Default::default() };
    let spec = common::spec::Spec { build: OTHER.into(), ..common::spec::Spec::new("t-build", exp, live) };
    let mut no_build: serde_json::Value = serde_json::from_str(&spec.to_json()).unwrap();
    no_build.as_object_mut().unwrap().remove("build");
    for child in ["plant", "controller"] {
        for (json, theirs) in [(spec.to_json(), OTHER), (no_build.to_string(), common::version::NO_BUILD)] {
            let out = command(child).args(["--spec", &json]).output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{child}: {err}");
            assert_eq!(err.trim_end().lines().count(), 1, "{err}");
            assert!(err.contains(theirs) && err.contains(common::version::build()), "{child}: {err}");
        }
        assert!(shm_files("t-build").is_empty(), "{child} touched the bus");
    }
}

/// A supervisor whose `plant` is of another build (here a script that says so, and
/// leaves a mark if it is ever started for a run) stops before anything starts.
#[test]
fn the_supervisor_refuses_a_plant_of_another_build() {
    let _g = serial();
    let dir = scratch("the_supervisor_refuses_a_plant_of_another_build");
    for name in ["supervisor", "controller"] {
        std::fs::copy(bin_dir().join(name), dir.join(name)).unwrap();
    }
    let mark = dir.join("plant-was-started");
    let script = format!(
        "#!/bin/sh\nif [ \"$1\" = --version ]; then echo 'plant {OTHER}'; exit 0; fi\ntouch '{}'\n",
        mark.display()
    );
    std::fs::write(dir.join("plant"), script).unwrap();
    std::fs::set_permissions(dir.join("plant"), std::fs::Permissions::from_mode(0o755)).unwrap();
    let trace = dir.join("never.csv");
    let child = std::process::Command::new(dir.join("supervisor"))
        .args(["--run-id", "t-build-sup", "--duration", "1", "--trace", trace.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains(OTHER) && err.contains(common::version::build()) && err.contains("plant"), "{err}");
    assert!(!mark.exists(), "the plant was started for the run");
    assert!(!trace.exists(), "an output was written");
    assert!(children_of(pid).is_empty());
    assert!(shm_files("t-build-sup").is_empty());
    assert!(!common::os::user_dir::runs().join("t-build-sup.lock").exists(), "the run id was claimed");
    // The copies are large.
    let _ = std::fs::remove_dir_all(&dir);
}
