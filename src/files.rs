//! Files in and out, each through one mechanism:
//!
//! * [`read_bounded`]: every input file is read through it; at most `limit + 1` bytes are
//!   taken whatever the file is (a regular file, `/dev/zero`, a FIFO), and a FIFO with no
//!   writer gives an empty read instead of blocking for ever.
//! * [`write_atomic`]: every output file is written through it: a fresh temporary file with
//!   an unpredictable name created with `O_EXCL` next to the target (a planted symlink cannot
//!   redirect it), filled through a buffered writer, synced, renamed over the target.
//! * [`OutputSet`]: the files of one run form a unit. They are written into a fresh sibling
//!   folder and put in place by one rename (an atomic exchange on Linux), under an advisory
//!   lock on the target name, so a folder never mixes two runs: a run that is killed, or
//!   runs out of disk space, leaves the previous results as they were. Stale sibling folders
//!   of dead runs are removed by the next run.

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// An I/O error with the path it concerns.
#[derive(Debug, thiserror::Error)]
#[error("{}: {}", .path.display(), describe(.source))]
pub struct FileError {
    /// The file or folder.
    pub path: PathBuf,
    /// What the system said.
    #[source]
    pub source: io::Error,
}

impl FileError {
    fn new(path: &Path, source: io::Error) -> Self {
        FileError {
            path: path.to_path_buf(),
            source,
        }
    }

    /// The device is full (ENOSPC) or a quota is exhausted.
    pub fn is_full(&self) -> bool {
        is_full(&self.source)
    }
}

fn is_full(e: &io::Error) -> bool {
    #[cfg(unix)]
    {
        use rustix::io::Errno;
        // ENOSPC, EDQUOT, EFBIG (by number: the io::ErrorKind names are newer than the MSRV).
        let full = [Errno::NOSPC, Errno::DQUOT, Errno::FBIG];
        e.raw_os_error()
            .is_some_and(|n| full.iter().any(|f| f.raw_os_error() == n))
    }
    #[cfg(not(unix))]
    {
        let _ = e;
        false
    }
}

/// The system's message, in words a user reads ("permission denied", not ENOENT).
pub fn describe(e: &io::Error) -> String {
    match e.kind() {
        io::ErrorKind::NotFound => "no such file or folder".into(),
        io::ErrorKind::PermissionDenied => "permission denied".into(),
        _ if is_full(e) => "no space left on the device".into(),
        _ => {
            // Drop std's "(os error N)" suffix: the words are enough.
            let s = e.to_string();
            match s.find(" (os error") {
                Some(i) => s[..i].to_string(),
                None => s,
            }
        }
    }
}

// ---------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------

/// Why [`read_bounded`] failed.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The system refused (missing, permission, ...).
    #[error("cannot read: {}", describe(.0))]
    Io(io::Error),
    /// A folder.
    #[error("is a folder, not a file")]
    Directory,
    /// More than the limit.
    #[error("is larger than the limit of {limit} bytes")]
    TooLarge {
        /// The limit in bytes.
        limit: u64,
    },
}

/// Reads at most `limit` bytes of `path`; more is [`ReadError::TooLarge`].
///
/// The file is opened non-blocking (a FIFO without writer opens at once), its type is
/// checked on the open descriptor (no race with a rename), and for a pipe or device the
/// descriptor is switched back to blocking so that a slow writer (`<(cat model.toml)`) is
/// waited for; a pipe without writer reads as empty.
pub fn read_bounded(path: &Path, limit: u64) -> Result<Vec<u8>, ReadError> {
    let mut opts = OpenOptions::new();
    opts.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.custom_flags(rustix::fs::OFlags::NONBLOCK.bits() as i32);
    }
    let file = opts.open(path).map_err(ReadError::Io)?;
    let meta = file.metadata().map_err(ReadError::Io)?;
    if meta.is_dir() {
        return Err(ReadError::Directory);
    }
    if meta.is_file() && meta.len() > limit {
        return Err(ReadError::TooLarge { limit });
    }
    #[cfg(unix)]
    if !meta.is_file() {
        let flags = rustix::fs::fcntl_getfl(&file).map_err(|e| ReadError::Io(e.into()))?;
        rustix::fs::fcntl_setfl(&file, flags - rustix::fs::OFlags::NONBLOCK)
            .map_err(|e| ReadError::Io(e.into()))?;
    }
    let mut bytes = Vec::new();
    // limit + 1 bytes: one more than allowed tells "too large" without reading the rest.
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(ReadError::Io)?;
    if bytes.len() as u64 > limit {
        return Err(ReadError::TooLarge { limit });
    }
    Ok(bytes)
}

/// Whether `path` names something (`Ok(false)`: it does not exist; an error: it may exist
/// but cannot be looked at, e.g. a folder without search permission).
pub fn exists(path: &Path) -> io::Result<bool> {
    match fs::symlink_metadata(path) {
        Ok(_) => Ok(true),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(e),
    }
}

// ---------------------------------------------------------------------------
// Writing one file
// ---------------------------------------------------------------------------

/// Whether [`write_atomic`] may replace an existing file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overwrite {
    /// Replace it.
    Replace,
    /// Fail with `AlreadyExists` if the target exists; checked by the rename itself
    /// (`link`-based no-clobber persist), so no other process can slip in between.
    Refuse,
}

/// Writes a file atomically: `fill` writes the contents into a buffered writer on a fresh
/// `O_EXCL` temporary file next to `path`; the file is synced and renamed over `path`. On
/// any error the temporary file is removed and `path` is untouched.
pub fn write_atomic(
    path: &Path,
    overwrite: Overwrite,
    fill: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<(), FileError> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let err = |e| FileError::new(path, e);
    let mut b = tempfile::Builder::new();
    b.prefix(".gpebo-").suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        // What `File::create` gives (the umask applies to 0666), not tempfile's private 0600:
        // results are meant to be read by others.
        b.permissions(fs::Permissions::from_mode(0o666));
    }
    let tmp = b.tempfile_in(dir).map_err(err)?;
    {
        let mut w = BufWriter::with_capacity(1 << 16, tmp.as_file());
        fill(&mut w).map_err(err)?;
        w.flush().map_err(err)?;
    }
    tmp.as_file().sync_all().map_err(err)?;
    match overwrite {
        Overwrite::Replace => tmp.persist(path).map(drop).map_err(|e| err(e.error)),
        Overwrite::Refuse => tmp
            .persist_noclobber(path)
            .map(drop)
            .map_err(|e| err(e.error)),
    }
}

/// [`write_atomic`] of a byte string.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    write_atomic(path, Overwrite::Replace, |w| w.write_all(bytes))
}

// ---------------------------------------------------------------------------
// Writing a set of files
// ---------------------------------------------------------------------------

/// Why an [`OutputSet`] could not be started or committed.
#[derive(Debug, thiserror::Error)]
pub enum SetError {
    /// The target holds results of this kind and `force` is off.
    #[error("{} exists; the results in {} are replaced only as a whole, on request", .dir.join(.file).display(), .dir.display())]
    Exists {
        /// The target folder.
        dir: PathBuf,
        /// One of the files found.
        file: String,
    },
    /// Another gpebo process holds the lock.
    #[error("another gpebo run is writing to {} (lock {}); wait for it or choose another folder", .dir.display(), .lock.display())]
    Busy {
        /// The target folder.
        dir: PathBuf,
        /// The lock file.
        lock: PathBuf,
    },
    /// The target is not a folder gpebo can replace as a whole.
    #[error("{}: {reason}", .dir.display())]
    Unusable {
        /// The target folder.
        dir: PathBuf,
        /// Why.
        reason: String,
    },
    /// I/O.
    #[error(transparent)]
    Io(#[from] FileError),
}

impl SetError {
    /// The device is full.
    pub fn is_full(&self) -> bool {
        matches!(self, SetError::Io(e) if e.is_full())
    }

    /// The problem is the user's choice of folder (or a concurrent run), known before any
    /// work is done: exit code 2 rather than 1.
    pub fn is_usage(&self) -> bool {
        !matches!(self, SetError::Io(_))
    }
}

/// The names a kind of run writes into its folder. A folder may hold the results of
/// `simulate` and of `excitation` side by side: each replaces its own files as a set and
/// keeps every other plain file.
#[derive(Debug, Clone, Copy)]
pub struct SetKind {
    /// The files this kind writes (and replaces as a whole).
    pub own: &'static [&'static str],
}

const STAGING: &str = ".gpebo-new-";
const OLD: &str = ".gpebo-old-";
const LOCK: &str = ".gpebo-lock";

/// The output of one run, written as a unit (see the module documentation).
///
/// [`OutputSet::begin`] takes the lock, checks the target and creates the staging folder,
/// before any long computation, so a wrong `--out` fails at once. Files go into
/// [`OutputSet::staging`]; [`OutputSet::commit`] puts them in place. Dropped without a
/// commit, the staging folder is removed and the target is untouched.
#[derive(Debug)]
pub struct OutputSet {
    target: PathBuf,
    parent: PathBuf,
    stem: String,
    kind: SetKind,
    staging: Option<tempfile::TempDir>,
    _lock: File,
}

impl OutputSet {
    /// Starts a set for folder `target`.
    pub fn begin(target: &Path, kind: SetKind, force: bool) -> Result<OutputSet, SetError> {
        let unusable = |reason: String| SetError::Unusable {
            dir: target.to_path_buf(),
            reason,
        };
        let stem = match target.file_name() {
            Some(n) if n != "." && n != ".." => n.to_string_lossy().into_owned(),
            _ => {
                return Err(unusable(
                    "name a folder of its own for the results (e.g. out/run1): gpebo replaces it as a whole".into(),
                ))
            }
        };
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        fs::create_dir_all(&parent).map_err(|e| FileError::new(&parent, e))?;
        let lock_path = parent.join(format!(".{stem}{LOCK}"));
        let lock = open_lock(&lock_path).map_err(|e| FileError::new(&lock_path, e))?;
        match try_lock(&lock) {
            Ok(true) => {}
            Ok(false) => {
                return Err(SetError::Busy {
                    dir: target.to_path_buf(),
                    lock: lock_path,
                })
            }
            Err(e) => return Err(FileError::new(&lock_path, e).into()),
        }
        // We hold the lock: any staging or old folder of this target belongs to a dead run.
        clean_stale(&parent, &stem, target);
        let mut mode = None;
        match fs::symlink_metadata(target) {
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(FileError::new(target, e).into()),
            Ok(m) if m.file_type().is_symlink() => {
                return Err(unusable(
                    "is a symbolic link; gpebo replaces its result folder as a whole, so name the folder itself".into(),
                ))
            }
            Ok(m) if !m.is_dir() => {
                return Err(unusable(
                    "exists and is not a folder (the results go into a folder)".into(),
                ))
            }
            Ok(m) => {
                mode = Some(m.permissions());
                let entries = fs::read_dir(target).map_err(|e| FileError::new(target, e))?;
                for entry in entries {
                    let entry = entry.map_err(|e| FileError::new(target, e))?;
                    let name = entry.file_name().to_string_lossy().into_owned();
                    let is_file = entry.file_type().map(|t| t.is_file()).unwrap_or(false);
                    if kind.own.contains(&name.as_str()) {
                        if !force {
                            return Err(SetError::Exists {
                                dir: target.to_path_buf(),
                                file: name,
                            });
                        }
                    } else if !is_file {
                        return Err(unusable(format!(
                            "holds `{name}`, which is not a file gpebo wrote; gpebo replaces its result folder as a whole and keeps only plain files in it: choose a folder of its own"
                        )));
                    }
                }
            }
        }
        let prefix = format!(".{stem}{STAGING}");
        let staging = staging_builder(&prefix, mode)
            .tempdir_in(&parent)
            .map_err(|e| FileError::new(&parent, e))?;
        Ok(OutputSet {
            target: target.to_path_buf(),
            parent,
            stem,
            kind,
            staging: Some(staging),
            _lock: lock,
        })
    }

    /// The folder the files go into until [`OutputSet::commit`].
    pub fn staging(&self) -> &Path {
        self.staging.as_ref().map_or(&self.target, |s| s.path())
    }

    /// Where `name` will be once committed.
    pub fn final_path(&self, name: &str) -> PathBuf {
        self.target.join(name)
    }

    /// Writes one file of the set.
    pub fn write(
        &self,
        name: &str,
        fill: impl FnOnce(&mut dyn Write) -> io::Result<()>,
    ) -> Result<PathBuf, FileError> {
        write_atomic(&self.staging().join(name), Overwrite::Replace, fill)?;
        Ok(self.final_path(name))
    }

    /// Puts the set in place: files of other kinds in the old folder are kept (hard-linked,
    /// or copied, into the new one), then the new folder replaces the old one in one step.
    pub fn commit(mut self) -> Result<(), SetError> {
        let Some(staging) = self.staging.take() else {
            return Ok(());
        };
        let result = self.swap_in(staging.path());
        match result {
            Ok(()) => {
                // The staging folder is now the target: forget it without removing it.
                let _ = staging.keep();
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    fn swap_in(&self, staging: &Path) -> Result<(), SetError> {
        let old_exists = exists(&self.target).map_err(|e| FileError::new(&self.target, e))?;
        if !old_exists {
            fs::rename(staging, &self.target).map_err(|e| FileError::new(&self.target, e))?;
            sync_dir(&self.parent);
            return Ok(());
        }
        let entries = fs::read_dir(&self.target).map_err(|e| FileError::new(&self.target, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| FileError::new(&self.target, e))?;
            let name = entry.file_name();
            let name_s = name.to_string_lossy();
            // This kind's old files go; so do temporary files an older gpebo left.
            if self.kind.own.contains(&name_s.as_ref()) || is_legacy_temp(&name_s) {
                continue;
            }
            let from = entry.path();
            let to = staging.join(&name);
            let is_file = entry.file_type().map(|t| t.is_file()).unwrap_or(false);
            if !is_file {
                return Err(SetError::Unusable {
                    dir: self.target.clone(),
                    reason: format!("`{name_s}` appeared during the run and is not a plain file; the new results are not put in place"),
                });
            }
            if fs::hard_link(&from, &to).is_err() {
                fs::copy(&from, &to).map_err(|e| FileError::new(&from, e))?;
            }
        }
        sync_dir(staging);
        exchange(staging, &self.target, &self.parent, &self.stem)?;
        sync_dir(&self.parent);
        Ok(())
    }
}

/// An exclusive advisory lock (`flock`), without waiting: `Ok(false)` when another process
/// holds it. Released when the file is closed, so a killed run never leaves it taken.
#[cfg(unix)]
fn try_lock(f: &File) -> io::Result<bool> {
    use rustix::fs::{flock, FlockOperation};
    match flock(f, FlockOperation::NonBlockingLockExclusive) {
        Ok(()) => Ok(true),
        Err(e) if e == rustix::io::Errno::WOULDBLOCK => Ok(false),
        Err(e) => Err(e.into()),
    }
}

#[cfg(not(unix))]
fn try_lock(_f: &File) -> io::Result<bool> {
    // No advisory lock here: the overwrite check and the atomic exchange still hold.
    Ok(true)
}

fn open_lock(path: &Path) -> io::Result<File> {
    let mut o = OpenOptions::new();
    o.read(true).write(true).create(true).truncate(false);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // A symlink planted at the lock's name is refused, never followed.
        o.custom_flags(rustix::fs::OFlags::NOFOLLOW.bits() as i32);
    }
    o.open(path)
}

fn staging_builder<'a>(prefix: &'a str, old: Option<fs::Permissions>) -> tempfile::Builder<'a, 'a> {
    let mut b = tempfile::Builder::new();
    b.prefix(prefix);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        // The old folder's mode, or what `mkdir` would give (the umask applies to 0777).
        b.permissions(old.unwrap_or_else(|| fs::Permissions::from_mode(0o777)));
    }
    #[cfg(not(unix))]
    let _ = old;
    b
}

/// Replaces `target` (an existing folder) by `staging`.
fn exchange(staging: &Path, target: &Path, parent: &Path, stem: &str) -> Result<(), SetError> {
    let io = |e: io::Error| SetError::Io(FileError::new(target, e));
    #[cfg(target_os = "linux")]
    {
        use rustix::fs::{renameat_with, RenameFlags, CWD};
        // One atomic step: a reader sees the old folder or the new one, never none.
        match renameat_with(CWD, staging, CWD, target, RenameFlags::EXCHANGE) {
            Ok(()) => {
                // `staging` now names the old folder.
                let _ = fs::remove_dir_all(staging);
                return Ok(());
            }
            Err(e) if e == rustix::io::Errno::INVAL || e == rustix::io::Errno::NOSYS => {}
            Err(e) => return Err(io(e.into())),
        }
    }
    // Two renames; a crash between them leaves the old folder under `OLD`, which the next
    // run restores (see `clean_stale`).
    let old = tempfile::Builder::new()
        .prefix(&format!(".{stem}{OLD}"))
        .tempdir_in(parent)
        .map_err(io)?
        .keep();
    fs::remove_dir(&old).map_err(io)?;
    fs::rename(target, &old).map_err(io)?;
    if let Err(e) = fs::rename(staging, target) {
        let _ = fs::rename(&old, target);
        return Err(io(e));
    }
    let _ = fs::remove_dir_all(&old);
    Ok(())
}

/// Removes what dead runs left beside `target`; restores an old folder a run was killed in
/// the middle of replacing.
fn clean_stale(parent: &Path, stem: &str, target: &Path) {
    let Ok(entries) = fs::read_dir(parent) else {
        return;
    };
    let staging = format!(".{stem}{STAGING}");
    let old = format!(".{stem}{OLD}");
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if !is_dir {
            continue;
        }
        if name.starts_with(&old) && !matches!(exists(target), Ok(true)) {
            let _ = fs::rename(entry.path(), target);
        } else if name.starts_with(&staging) || name.starts_with(&old) {
            let _ = fs::remove_dir_all(entry.path());
        }
    }
}

/// `.NAME.tmp-PID…`: what gpebo 0.1 left when killed while writing.
fn is_legacy_temp(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp-")
}

fn sync_dir(dir: &Path) {
    // Makes the renames durable; not possible (nor needed) everywhere, so best effort.
    if let Ok(f) = File::open(dir) {
        let _ = f.sync_all();
    }
}
