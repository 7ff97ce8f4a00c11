//! One process per rig on a host: an OS-level advisory lock (`flock`) on a file named by
//! the rig, taken before any socket is opened. The holder writes who it is (pid, host,
//! process) into the file, so a refused process can name it. The kernel releases the lock
//! when the holder's file is closed, however the holder ends (kill -9 included), so a
//! stale file never keeps a rig locked. Reusable by anything that hands out a rig (a
//! server, an agent): [`RigLock::acquire`].

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// Why a rig could not be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds the rig.
    #[error("the rig '{rig}' is held by another process ({holder}; lock file {path})")]
    Held { rig: String, holder: String, path: PathBuf },
    /// The lock file could not be created or locked.
    #[error("cannot lock the rig '{rig}' ({path}): {source}")]
    Io {
        rig: String,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

impl From<LockError> for model::Error {
    fn from(e: LockError) -> Self {
        model::Error::Config(e.to_string())
    }
}

/// The held lock on one rig; released when dropped (or when the process ends).
#[derive(Debug)]
pub struct RigLock {
    _file: File,
    path: PathBuf,
}

/// A rig name as a file name: letters, digits, `.`, `-` and `_`; anything else becomes `_`.
pub fn file_name(rig: &str) -> String {
    let s: String =
        rig.chars().map(|c| if c.is_ascii_alphanumeric() || "._-".contains(c) { c } else { '_' }).collect();
    format!("hssv-rig-{s}.lock")
}

/// Who this process is, as written into the lock file.
fn whoami() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_else(|_| "unknown".into());
    let process = std::env::current_exe()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| "unknown".into());
    let args: Vec<String> = std::env::args().skip(1).take(3).collect();
    format!("pid {} on host {host}, process {process} {}", std::process::id(), args.join(" "))
        .trim_end()
        .to_string()
}

impl RigLock {
    /// Locks the rig `rig` with a file in `dir` (created if missing), or fails naming the
    /// holder. Never blocks.
    pub fn acquire(dir: &Path, rig: &str) -> Result<Self, LockError> {
        let path = dir.join(file_name(rig));
        let io = |source| LockError::Io { rig: rig.to_string(), path: path.clone(), source };
        std::fs::create_dir_all(dir).map_err(io)?;
        let mut file =
            OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
        if let Err(e) = os::try_lock(&file) {
            if e.kind() != std::io::ErrorKind::WouldBlock {
                return Err(io(e));
            }
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            let holder = if holder.is_empty() { "holder unknown" } else { holder };
            return Err(LockError::Held { rig: rig.to_string(), holder: holder.to_string(), path });
        }
        file.set_len(0).map_err(io)?;
        file.rewind().map_err(io)?;
        writeln!(file, "{}", whoami()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(Self { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(unix)]
mod os {
    use std::os::fd::AsRawFd;

    pub(super) fn try_lock(f: &std::fs::File) -> std::io::Result<()> {
        // SAFETY: flock on a valid descriptor owned by `f`; non-blocking.
        if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }
}

#[cfg(not(unix))]
mod os {
    pub(super) fn try_lock(_f: &std::fs::File) -> std::io::Result<()> {
        Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "rig locks need a Unix flock"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_on_a_rig_is_refused_naming_the_holder_until_it_is_released() {
        let dir = std::env::temp_dir().join(format!("rig-lock-test-{}", std::process::id()));
        let first = RigLock::acquire(&dir, "127.0.0.1:5/127.0.0.1:6").unwrap();
        assert!(first.path().file_name().unwrap().to_string_lossy().starts_with("hssv-rig-127.0.0.1_5"));
        // flock locks belong to the open file: a second open in the same process conflicts too.
        let e = RigLock::acquire(&dir, "127.0.0.1:5/127.0.0.1:6").unwrap_err().to_string();
        assert!(e.contains(&format!("pid {}", std::process::id())) && e.contains("on host"), "{e}");
        assert!(RigLock::acquire(&dir, "another rig").is_ok());
        drop(first);
        assert!(RigLock::acquire(&dir, "127.0.0.1:5/127.0.0.1:6").is_ok());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
