//! Where this user's run files live, so that users of one host never share them:
//! `/tmp/cmm-loop-<uid>/` (mode 0700, owned by the user) holds the run claims
//! (`runs/`), the CPU claims (`cpus/`) and iceoryx2's root (`iceoryx2/`); the files in
//! `/dev/shm` (iceoryx2's segments, the futex inboxes) carry the uid in their prefix
//! and are mode 0600. Another user can neither open nor create anything of a run.

use std::os::unix::fs::{DirBuilderExt, MetadataExt};
use std::path::{Path, PathBuf};

/// The effective user id of this process.
pub fn uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// This user's directory (not created).
pub fn base() -> PathBuf {
    PathBuf::from(format!("/tmp/cmm-loop-{}", uid()))
}

/// The run claims.
pub fn runs() -> PathBuf {
    base().join("runs")
}

/// The CPU claims.
pub fn cpus() -> PathBuf {
    base().join("cpus")
}

/// iceoryx2's root (its nodes, services and sockets), with the trailing slash it wants.
pub fn iceoryx2_root() -> PathBuf {
    base().join("iceoryx2/")
}

/// Creates `dir` under this user's directory (and that directory, 0700); refuses a
/// base directory that another user owns or that others may enter (someone made it
/// to read or plant this user's files).
pub fn ensure(dir: &Path) -> std::io::Result<()> {
    let base = base();
    match std::fs::DirBuilder::new().mode(0o700).create(&base) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(e),
    }
    let m = std::fs::symlink_metadata(&base)?;
    if !m.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::PermissionDenied,
            format!("{} is not a directory: remove it", base.display()),
        ));
    }
    check_private(&base, &m)?;
    std::fs::DirBuilder::new().mode(0o700).recursive(true).create(dir)
}

/// Refuses a file or directory `path` (with metadata `m`) that another user owns or
/// that others may use: someone made it first (run ids and these paths are guessable)
/// to read, wake or stall this user's runs.
pub fn check_private(path: &Path, m: &std::fs::Metadata) -> std::io::Result<()> {
    if m.uid() == uid() && m.mode() & 0o077 == 0 {
        return Ok(());
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::PermissionDenied,
        format!(
            "{} is not this user's alone (owner uid {}, mode {:o}; expected uid {} and no access for others): remove it",
            path.display(),
            m.uid(),
            m.mode() & 0o7777,
            uid()
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_directories_are_this_users_alone() {
        ensure(&runs()).unwrap();
        let m = std::fs::metadata(base()).unwrap();
        assert_eq!((m.uid(), m.mode() & 0o777), (uid(), 0o700));
        assert!(runs().starts_with(base()) && cpus().starts_with(base()) && iceoryx2_root().starts_with(base()));
        assert!(base().to_string_lossy().ends_with(&format!("-{}", uid())));
    }

    /// Only a file of this user that nobody else may use passes: open to others, or
    /// made by another user (root can make one, so the test can), it is refused.
    #[test]
    fn a_file_others_may_use_or_another_user_made_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let path = std::env::temp_dir().join(format!("cmm-private-{}", std::process::id()));
        std::fs::write(&path, b"").unwrap();
        let check = |p: &Path| check_private(p, &std::fs::metadata(p).unwrap());
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert!(check(&path).is_ok());
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(check(&path).unwrap_err().to_string().contains("mode 644"));
        if uid() == 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
            std::os::unix::fs::chown(&path, Some(65534), None).unwrap();
            assert!(check(&path).unwrap_err().to_string().contains("owner uid 65534"));
        }
        let _ = std::fs::remove_file(&path);
    }
}
