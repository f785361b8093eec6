//! Which build a process is: the crate version, the commit it was built from and the
//! sample types it speaks. The supervisor passes its build in the spec and checks the
//! plant's and the controller's (`--version`) before it starts anything; a child refuses
//! a spec from another build. One line names both builds.

use crate::error::Error;

/// The sample type names (iceoryx2 type names, versioned by hand in `msg`).
pub const SAMPLE_TYPES: [&str; 4] = ["cmm::State/v4", "cmm::Control/v2", "cmm::Disturbance/v1", "cmm::Tune/v1"];

static BUILD: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| {
    format!("{}+{} ({})", env!("CARGO_PKG_VERSION"), env!("CMM_GIT_COMMIT"), SAMPLE_TYPES.join(", "))
});

/// What a spec without a build says (a supervisor older than this check).
pub const NO_BUILD: &str = "(no build: older than the build check)";

/// This build: `<version>+<commit> (cmm::State/v4, ...)`; every binary's `--version`
/// prints `<program> <build>` (clap's `version`).
pub fn build() -> &'static str {
    &BUILD
}

/// Refuses `theirs` unless it is this build.
pub fn check(program: &str, theirs: &str, ours_as: &str) -> Result<(), Error> {
    if theirs == build() {
        Ok(())
    } else {
        Err(Error::BuildMismatch {
            program: program.to_owned(),
            theirs: if theirs.is_empty() { NO_BUILD.to_owned() } else { theirs.to_owned() },
            ours_as: ours_as.to_owned(),
            ours: build().to_owned(),
        })
    }
}

#[cfg(test)]
mod tests {
    use iceoryx2::prelude::ZeroCopySend;

    use super::*;
    use crate::msg::{Control, Disturbance, State, Tune};

    #[test]
    fn the_build_names_the_sample_types_the_bus_uses() {
        // SAFETY: type_name only returns the derive's string.
        let names = unsafe { [State::type_name(), Control::type_name(), Disturbance::type_name(), Tune::type_name()] };
        assert_eq!(names, SAMPLE_TYPES);
        assert!(build().starts_with(env!("CARGO_PKG_VERSION")));
    }

    #[test]
    fn another_build_is_refused_naming_both() {
        assert!(check("plant", build(), "supervisor").is_ok());
        let e = check("plant", "0.0.1+abc (cmm::State/v1)", "supervisor").unwrap_err();
        let text = e.to_string();
        assert!(text.contains("0.0.1+abc (cmm::State/v1)") && text.contains(build()), "{text}");
        assert_eq!(text.lines().count(), 1);
        assert_eq!(e.exit(), crate::exit::Exit::BadInput);
    }
}
