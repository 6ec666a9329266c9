//! The run-folder lock: one run writes a folder at a time.
//!
//! `<dir>/.run.lock` is locked with `flock(LOCK_EX | LOCK_NB)`: the kernel gives the
//! lock to exactly one open file description, so two runs started at the same instant
//! cannot both win, and it releases the lock when its holder exits however it exits
//! (SIGKILL included), so there is no stale lock to guess about. The file holds the
//! owner's pid, for the message only; it is never deleted (deleting a locked file
//! would let a third run lock a new file of the same name while a second still waits
//! on the old one).

use anyhow::{bail, Context, Result};
use std::io::{Seek as _, Write as _};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// Name of the lock file in a run folder.
pub const LOCK_FILE: &str = ".run.lock";

/// Exclusive lock on a run folder, held until dropped (or the process ends).
#[derive(Debug)]
pub struct FolderLock {
    _file: std::fs::File,
    pub path: PathBuf,
}

impl FolderLock {
    /// Create `dir` if needed and lock it, or say who holds it.
    pub fn take(dir: &Path) -> Result<FolderLock> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(LOCK_FILE);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        // SAFETY: flock on a descriptor this function owns.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let owner = std::fs::read_to_string(&path)
                    .ok()
                    .and_then(|t| t.trim().parse::<u32>().ok())
                    .map_or("pid not written yet".to_string(), |p| format!("pid {p}"));
                bail!(
                    "another run ({owner}) is writing to {}; wait for it or pick another \
                     folder with --out",
                    dir.display()
                );
            }
            return Err(err).with_context(|| format!("locking {}", path.display()));
        }
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| write!(file, "{}", std::process::id()))
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(FolderLock { _file: file, path })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn of_fifty_simultaneous_pairs_exactly_one_of_each_wins() {
        // flock locks belong to open file descriptions, so two opens in one process
        // contend exactly as two processes do.
        let root = std::env::temp_dir().join(format!("lock-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        for i in 0..50 {
            let dir = root.join(format!("pair{i}"));
            let barrier = std::sync::Arc::new(std::sync::Barrier::new(2));
            let takers: Vec<_> = (0..2)
                .map(|_| {
                    let (dir, barrier) = (dir.clone(), barrier.clone());
                    std::thread::spawn(move || {
                        barrier.wait();
                        let got = FolderLock::take(&dir);
                        // Hold the lock while the other one tries.
                        std::thread::sleep(std::time::Duration::from_millis(20));
                        got.map_err(|e| e.to_string())
                    })
                })
                .collect();
            let results: Vec<_> = takers.into_iter().map(|t| t.join().unwrap()).collect();
            let won = results.iter().filter(|r| r.is_ok()).count();
            assert_eq!(won, 1, "pair {i}: {results:?}");
            let lost = results.iter().find_map(|r| r.as_ref().err()).unwrap();
            assert!(lost.contains("another run ("), "{lost}");
        }
        // Released with its holder: the folder can be taken again.
        let again = FolderLock::take(&root.join("pair0")).unwrap();
        let pid: u32 = std::fs::read_to_string(&again.path)
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(pid, std::process::id());
        drop(again);
        let _ = std::fs::remove_dir_all(&root);
    }
}
