//! One learner per run directory.
//!
//! Two learners writing one directory would interleave their write-ahead logs and overwrite
//! each other's checkpoints (a learner left running by a killed parent, a second `learner
//! serve --out` typed by hand). A learner therefore holds an exclusive advisory lock on
//! `RUN/learner.lock` while it serves; the lock dies with the process, so a crash never
//! leaves a stale one behind. The file records the holder's pid for the error message.

use crate::ServiceError;
use std::fs::{File, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The lock file of run directory `out`.
pub fn path_of(out: &Path) -> PathBuf {
    out.join("learner.lock")
}

/// An exclusive claim on a run directory, released when dropped (or when the process ends).
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

impl RunLock {
    /// Claims `out` (creating it), or says which process holds it.
    pub fn acquire(out: &Path) -> Result<RunLock, ServiceError> {
        std::fs::create_dir_all(out).map_err(|e| ServiceError::io(out, e))?;
        let path = path_of(out);
        let mut file = File::options()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| ServiceError::io(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                return Err(ServiceError::Config(format!(
                    "run directory {} is in use by another learner (pid {}); stop it, or \
                     choose another --out",
                    out.display(),
                    holder.trim()
                )));
            }
            Err(TryLockError::Error(e)) => return Err(ServiceError::io(&path, e)),
        }
        let pid = std::process::id().to_string();
        let written = file
            .set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| file.write_all(pid.as_bytes()));
        written.map_err(|e| ServiceError::io(&path, e))?;
        Ok(RunLock { _file: file })
    }

    /// Whether some process holds `out`'s lock now (false when there is no lock file).
    pub fn is_held(out: &Path) -> Result<bool, ServiceError> {
        let path = path_of(out);
        let file = match File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
            Err(e) => return Err(ServiceError::io(&path, e)),
        };
        match file.try_lock_shared() {
            Ok(()) => Ok(false),
            Err(TryLockError::WouldBlock) => Ok(true),
            Err(TryLockError::Error(e)) => Err(ServiceError::io(&path, e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_claim_is_refused_until_the_first_is_dropped() {
        let dir = std::env::temp_dir().join(format!("uavirs-run-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert!(!RunLock::is_held(&dir).unwrap());
        let first = RunLock::acquire(&dir).unwrap();
        assert!(RunLock::is_held(&dir).unwrap());
        let err = RunLock::acquire(&dir).unwrap_err().to_string();
        assert!(err.contains("in use by another learner"), "{err}");
        assert!(err.contains(&std::process::id().to_string()), "{err}");
        drop(first);
        assert!(!RunLock::is_held(&dir).unwrap());
        let again = RunLock::acquire(&dir).unwrap();
        drop(again);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
