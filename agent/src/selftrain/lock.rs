//! One writer per run database: an advisory lock on `<database>.lock`.
//!
//! Two `odip run` processes on one folder would both collect the next GOR and train
//! the same round, and the second insert of a GOR would fail half-way through a
//! stage. [`RunLock`] makes the second one stop before it touches the database, with
//! an error that names the folder and the process that holds it.
//!
//! The lock is the operating system's (`flock` on Unix, `LockFileEx` on Windows), held
//! as long as the [`RunLock`] lives, so a process that is killed releases it with its
//! file handles: resuming after a kill needs nothing. The file itself stays in the run
//! folder; it holds the pid of the last process that took it, for the error message.
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::error::{AgentError, Result};

/// The exclusive lock of one run database (see the module docs).
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

impl RunLock {
    /// The lock file of the database at `db`: `db` with `.lock` appended.
    pub fn path_for(db: &Path) -> PathBuf {
        let mut name = db.as_os_str().to_owned();
        name.push(".lock");
        PathBuf::from(name)
    }

    /// Takes the lock of the database at `db`, or fails at once (it never waits) when
    /// another process, or another open [`super::Database`] of this process, holds it.
    pub fn acquire(db: &Path) -> Result<RunLock> {
        let path = Self::path_for(db);
        let io = |e: std::io::Error| AgentError::Io(format!("{}: {e}", path.display()));
        // no truncation before the lock is ours: the holder's pid is in the file
        let mut file = OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                let who = match holder.parse::<u32>() {
                    Ok(pid) if pid == std::process::id() => {
                        "this process (an earlier SelfTrainer or odip.run on the same folder that is still open)".to_string()
                    }
                    Ok(pid) => format!("process {pid}"),
                    Err(_) => "another process".to_string(),
                };
                return Err(AgentError::Busy(format!(
                    "{} is in use by {who}: one run at a time per folder; wait for it to finish or stop it, \
                     then run the same command to resume (or use another --out)",
                    db.display()
                )));
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        file.set_len(0).and_then(|_| file.seek(SeekFrom::Start(0))).and_then(|_| writeln!(file, "{}", std::process::id())).map_err(io)?;
        Ok(RunLock { _file: file, path })
    }

    /// The lock file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_holder_at_a_time_and_released_on_drop() {
        let dir = std::env::temp_dir().join(format!("odip_lock_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("odip.db");
        let first = RunLock::acquire(&db).unwrap();
        assert_eq!(first.path(), dir.join("odip.db.lock"));
        assert_eq!(std::fs::read_to_string(first.path()).unwrap().trim(), std::process::id().to_string());
        // a second open file description conflicts, even in the same process
        let e = RunLock::acquire(&db).unwrap_err().to_string();
        assert!(e.contains("odip.db is in use by this process") && e.contains("one run at a time"), "{e}");
        drop(first);
        // a holder of another pid is named by it
        let lock_file = dir.join("odip.db.lock");
        std::fs::write(&lock_file, "4242\n").unwrap();
        let held = File::open(&lock_file).unwrap();
        held.try_lock().unwrap();
        let e = RunLock::acquire(&db).unwrap_err().to_string();
        assert!(e.contains("in use by process 4242"), "{e}");
        drop(held);
        // released: taken again, the pid rewritten
        let again = RunLock::acquire(&db).unwrap();
        assert_eq!(std::fs::read_to_string(again.path()).unwrap().trim(), std::process::id().to_string());
        drop(again);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
