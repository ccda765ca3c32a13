//! The writer lock of a dataset root: an OS file lock (`flock`) on `ROOT/.pact-writer.lock`,
//! so at most one process writes a dataset at a time. The kernel drops the lock when its
//! holder exits, however it exits (a SIGKILLed writer never leaves a stale lock); the file's
//! content (pid, command, start time) only serves to name the holder to a refused writer.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::unix::fs::MetadataExt;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};

use super::DatasetError;

/// The lock file, relative to the dataset root.
pub const LOCK_FILE: &str = ".pact-writer.lock";

/// A held writer lock; released (and its file removed) on drop.
#[derive(Debug)]
pub struct WriterLock {
    file: File,
    path: PathBuf,
}

/// `YYYY-MM-DD HH:MM:SS UTC` of a UNIX time, without a date crate.
pub fn format_utc(secs: u64) -> String {
    let (y, m, d, hh, mm, ss) = crate::utc::civil(secs as i64);
    format!("{y:04}-{m:02}-{d:02} {hh:02}:{mm:02}:{ss:02} UTC")
}

fn holder_line() -> String {
    let cmd: Vec<String> = std::env::args().collect();
    let now = crate::utc::now_secs().max(0) as u64;
    format!(
        "pid {}, command `{}`, started {}\n",
        std::process::id(),
        cmd.join(" "),
        format_utc(now)
    )
}

/// Same file on disk (the path may have been removed or replaced since it was opened).
fn same_file(file: &File, path: &Path) -> bool {
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

impl WriterLock {
    /// Take the writer lock of `root` (created if absent), or fail at once naming the holder.
    pub fn acquire(root: &Path) -> Result<WriterLock, DatasetError> {
        std::fs::create_dir_all(root).map_err(|e| DatasetError::io(root, e))?;
        let path = root.join(LOCK_FILE);
        // A holder removes the file on release; whoever locked the removed file must retry
        // on the new one, or two writers would each hold a lock on a different inode.
        for _ in 0..16 {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| DatasetError::io(&path, e))?;
            // SAFETY: flock on a file descriptor this function owns; no memory is involved.
            let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
            if r != 0 {
                let err = std::io::Error::last_os_error();
                if err.raw_os_error() != Some(libc::EWOULDBLOCK) {
                    return Err(DatasetError::io(&path, err));
                }
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                let holder = if holder.is_empty() {
                    "a process that is still starting (no holder written yet)"
                } else {
                    holder
                };
                return Err(DatasetError::Locked {
                    path: root.display().to_string(),
                    holder: holder.to_string(),
                });
            }
            if !same_file(&file, &path) {
                continue;
            }
            let line = holder_line();
            file.set_len(0)
                .and_then(|_| file.seek(SeekFrom::Start(0)).map(|_| ()))
                .and_then(|_| file.write_all(line.as_bytes()))
                .map_err(|e| DatasetError::io(&path, e))?;
            return Ok(WriterLock { file, path });
        }
        Err(DatasetError::invalid(
            &path,
            "the lock file keeps being replaced by other processes; try again",
        ))
    }

    /// Whether the dataset root is still the one this lock was taken on (a removed or
    /// replaced root would otherwise be recreated piecemeal by the next save).
    pub fn still_held(&self) -> bool {
        same_file(&self.file, &self.path)
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for WriterLock {
    fn drop(&mut self) {
        // Removed while still locked, so a waiting writer that opened it re-checks the inode.
        if self.still_held() {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates() {
        assert_eq!(format_utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(format_utc(951_782_400), "2000-02-29 00:00:00 UTC");
        assert_eq!(format_utc(1_798_071_534), "2026-12-24 00:18:54 UTC");
    }

    #[test]
    fn a_second_lock_is_refused_until_the_first_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let a = WriterLock::acquire(dir.path()).unwrap();
        let e = WriterLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains(&format!("pid {}", std::process::id())) && e.contains("started"),
            "{e}"
        );
        drop(a);
        assert!(!dir.path().join(LOCK_FILE).exists());
        let _b = WriterLock::acquire(dir.path()).unwrap();
    }
}
