//! Which CPU a live run's loop goes on when it is placed on one (event waits with
//! `--pin`, its default, or `--rt`: docs/REALTIME.md). The supervisor holds an exclusive
//! `flock` on `/tmp/cmm-loop-<uid>/cpus/<cpu>.lock` for as long as the run lasts, so
//! one user's runs started side by side take different CPUs instead of all binding to the last one: each
//! takes the highest CPU of its affinity mask that no other live run holds, and shares
//! the highest when every one is held. CPU 0 is left to the rest of the machine where
//! there are more than two. The kernel drops a lock when its process dies, however it
//! dies; a claim removes its file when dropped.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::error::Error;

/// The CPU of a placed loop, held for this run (or shared, when every candidate was
/// held by another run).
#[derive(Debug)]
pub struct CpuClaim {
    cpu: usize,
    /// The lock and its path; `None` when shared.
    held: Option<(File, PathBuf)>,
}

/// The CPUs a loop may take from `cpus` (ascending, the affinity mask), in order of
/// preference: the highest first, CPU 0 (the first of the mask) only where there are
/// two or fewer.
pub fn candidates(cpus: &[usize]) -> Vec<usize> {
    let skip_first = usize::from(cpus.len() > 2);
    cpus.iter().skip(skip_first).rev().copied().collect()
}

impl CpuClaim {
    /// Claims a loop CPU from `cpus` in this user's claims (`user_dir::cpus`: another
    /// user's runs cannot be seen, and do not hold a CPU against this user's).
    pub fn take(cpus: &[usize]) -> Result<CpuClaim, Error> {
        CpuClaim::take_in(&crate::os::user_dir::cpus(), cpus)
    }

    /// [`CpuClaim::take`] with the claims in `dir`.
    pub fn take_in(dir: &Path, cpus: &[usize]) -> Result<CpuClaim, Error> {
        let order = candidates(cpus);
        let Some(&first) = order.first() else {
            return Err(Error::Internal("no CPU in this process's affinity mask".into()));
        };
        crate::os::run_claim::create_private(dir)?;
        for cpu in order {
            let path = dir.join(format!("{cpu}.lock"));
            match crate::os::run_claim::lock_exclusive(&path) {
                Ok(Ok(file)) => return Ok(CpuClaim { cpu, held: Some((file, path)) }),
                Ok(Err(_held_by_another_run)) => continue,
                Err(e) => return Err(Error::io(format!("open {}", path.display()), e)),
            }
        }
        Ok(CpuClaim { cpu: first, held: None })
    }

    /// The CPU.
    pub fn cpu(&self) -> usize {
        self.cpu
    }

    /// Whether another live run holds it too (every candidate was held).
    pub fn shared(&self) -> bool {
        self.held.is_none()
    }
}

impl Drop for CpuClaim {
    fn drop(&mut self) {
        // Unlink while still holding the lock (see `run_claim::lock_exclusive`).
        if let Some((_, path)) = &self.held {
            let _ = std::fs::remove_file(path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_highest_cpu_first_and_cpu_0_only_on_two_or_fewer() {
        assert_eq!(candidates(&[0]), vec![0]);
        assert_eq!(candidates(&[0, 1]), vec![1, 0]);
        assert_eq!(candidates(&[0, 1, 2, 3]), vec![3, 2, 1]);
        assert_eq!(candidates(&[0, 5, 6, 7]), vec![7, 6, 5], "the mask's CPUs, not 0..n");
        assert_eq!(candidates(&[2, 3]), vec![3, 2]);
        assert!(candidates(&[]).is_empty());
    }

    /// A run alone takes the CPU an unclaimed event-driven placement would take, which
    /// is where the bench puts the floors it compares with a loop (`rt::event_loop_cpu`).
    #[test]
    fn a_run_alone_takes_the_cpu_of_the_unclaimed_placement() {
        use crate::options::WaitMode;
        use crate::os::rt::{Role, RtRequest};
        for cpus in [&[0][..], &[0, 1], &[0, 1, 2, 3], &[0, 5, 6, 7], &[2, 3]] {
            assert_eq!(
                Some(candidates(cpus)[0]),
                RtRequest::for_role(Role::Plant, WaitMode::Event, cpus).cpu,
                "{cpus:?}"
            );
        }
    }

    /// Runs side by side take different CPUs while there are free ones, then share the
    /// highest; a dropped claim frees its CPU and removes its file.
    #[test]
    fn side_by_side_runs_take_different_cpus_until_all_are_held() {
        let d = std::env::temp_dir().join(format!("cmm-cpu-claim-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let cpus = [0, 1, 2, 3];
        let a = CpuClaim::take_in(&d, &cpus).unwrap();
        let b = CpuClaim::take_in(&d, &cpus).unwrap();
        let c = CpuClaim::take_in(&d, &cpus).unwrap();
        assert_eq!((a.cpu(), b.cpu(), c.cpu()), (3, 2, 1));
        assert!(!a.shared() && !b.shared() && !c.shared());
        let full = CpuClaim::take_in(&d, &cpus).unwrap();
        assert_eq!((full.cpu(), full.shared()), (3, true), "all held: the highest, shared");
        drop(b);
        assert!(!d.join("2.lock").exists(), "a dropped claim removes its file");
        let again = CpuClaim::take_in(&d, &cpus).unwrap();
        assert_eq!((again.cpu(), again.shared()), (2, false), "a freed CPU is taken again");
        drop((a, c, full, again));
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 0, "nothing left behind");
        let _ = std::fs::remove_dir_all(&d);
    }
}
