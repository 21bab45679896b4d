//! The user's files: inputs (`-` is stdin) and outputs that never destroy data.
//!
//! An output is written under `name.tmp` beside its target and renamed into place, so an
//! interrupted or failed run never leaves a half-written file under the final name. A
//! symbolic link is written through (its target is replaced, the link stays); a target that
//! is not a plain file (a directory, a device such as `/dev/null`, a pipe, a socket) is
//! refused before any work, as is an output that is one of the run's inputs. `-` as an
//! output file is stdout.
//!
//! The temporary files being written (and the directories created for them) are registered,
//! so that the command line's SIGINT/SIGTERM handler removes them
//! ([`remove_temporaries_and_exit`]); a failed write removes its own.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// The name that means stdin (an input) or stdout (an output file).
pub const STDIO: &str = "-";

/// Whether `path` is [`STDIO`].
pub fn is_stdio(path: &Path) -> bool {
    path.as_os_str() == STDIO
}

/// The text of the input `path`, without a leading byte-order mark; `-` reads stdin to its
/// end. At most
/// [`crate::limits::MAX_INPUT_BYTES`], checked while reading: `/dev/zero` or an endless pipe
/// is an error, not a process that grows until the kernel kills it.
pub fn read_text(path: &Path) -> std::io::Result<String> {
    use std::io::Read as _;
    let limit = crate::limits::MAX_INPUT_BYTES;
    let mut text = String::new();
    if is_stdio(path) {
        std::io::stdin().lock().take(limit + 1).read_to_string(&mut text)?;
    } else {
        std::fs::File::open(path)?.take(limit + 1).read_to_string(&mut text)?;
    }
    if text.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("longer than {} MiB, the most an input may be (is it the right file?)", limit >> 20),
        ));
    }
    // A UTF-8 byte-order mark (editors on Windows write one) is not part of the text.
    if text.starts_with('\u{feff}') {
        text.drain(..'\u{feff}'.len_utf8());
    }
    Ok(text)
}

/// Links followed at most (the kernel's own limit is 40).
const MAX_LINKS: usize = 40;

/// What writing `path` replaces: `path`, or the end of its chain of symbolic links (a
/// dangling link's target included); `None` for a loop.
fn target(path: &Path) -> Option<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::read_link(&p) {
            Ok(next) => p = p.parent().unwrap_or(Path::new(".")).join(next),
            Err(_) => return Some(p),
        }
    }
    None
}

/// Why a file could not be written (or would not be).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FileError {
    #[error("cannot write {path}: {reason}")]
    Write { path: String, reason: String },
    /// An output that is one of the command's inputs (`flag` names the output's option).
    #[error("invalid config value {flag}: would overwrite the input {path}")]
    OverwritesInput { flag: &'static str, path: String },
    /// Stdout's reader went away (`| head`): not a failure of the command, which ends
    /// quietly (`main`: exit code 141, the shell's for a SIGPIPE, and no message).
    #[error("stdout was closed by its reader")]
    ClosedPipe,
}

/// Writes `text` to stdout and flushes it: a closed pipe is [`FileError::ClosedPipe`], any
/// other failure (a full disk) a [`FileError::Write`] naming stdout.
pub fn write_stdout(text: &str) -> Result<(), FileError> {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).map_err(stdout_error)
}

fn stdout_error(e: std::io::Error) -> FileError {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        FileError::ClosedPipe
    } else {
        FileError::Write { path: "stdout".into(), reason: e.to_string() }
    }
}

fn write_error(path: &Path, reason: impl Into<String>) -> FileError {
    FileError::Write { path: path.display().to_string(), reason: reason.into() }
}

/// The file writing `path` replaces, if that is absent or a plain file.
fn plain_target(path: &Path) -> Result<PathBuf, FileError> {
    let t = target(path).ok_or_else(|| write_error(path, "is a loop of symbolic links"))?;
    match std::fs::metadata(&t) {
        Ok(m) if m.is_dir() => Err(write_error(path, "is a directory")),
        Ok(m) if !m.is_file() => {
            Err(write_error(path, "exists and is not a plain file (a device, pipe or socket): refusing to replace it"))
        }
        _ => Ok(t),
    }
}

/// The nearest existing ancestor of `path` (`.` for a bare relative name).
fn existing_ancestor(path: &Path) -> PathBuf {
    let mut p = path;
    loop {
        match p.parent() {
            Some(parent) if !parent.as_os_str().is_empty() => {
                if parent.exists() {
                    return parent.to_path_buf();
                }
                p = parent;
            }
            _ => return PathBuf::from("."),
        }
    }
}

/// Creates and removes `path` (a name no output uses), to learn that its directory is writable.
fn probe(path: &Path) -> Result<(), FileError> {
    create_temporary(path).map_err(|e| write_error(path.parent().unwrap_or(path), e.to_string()))?;
    discard_temporary(path);
    Ok(())
}

/// Checks, before a run starts, that it can write `names` into `dir`: `dir` is a directory
/// or does not exist yet (it is created when the outputs are written, so a failed run leaves
/// none behind), under a writable directory, and each output is absent or a plain file.
pub fn check_output_dir(dir: &Path, names: &[&str]) -> Result<(), FileError> {
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => Err(write_error(dir, "exists and is not a directory")),
        Ok(_) => {
            for name in names {
                plain_target(&dir.join(name))?;
            }
            probe(&dir.join(".promp-rollout-probe"))
        }
        // A link whose target is missing (or a loop): creating the directory would fail with
        // a bare "File exists".
        Err(_) if std::fs::symlink_metadata(dir).is_ok() => Err(write_error(
            dir,
            if target(dir).is_none() { "is a loop of symbolic links" } else { "is a symbolic link to nothing" },
        )),
        Err(_) => {
            let base = existing_ancestor(dir);
            if !base.is_dir() {
                return Err(write_error(dir, format!("{} is not a directory", base.display())));
            }
            probe(&base.join(".promp-rollout-probe"))
        }
    }
}

/// Checks, before a command starts, that it can write the file `path` (`-`: stdout): absent
/// or a plain file (through links), in an existing directory that is writable.
pub fn check_output_file(path: &Path) -> Result<(), FileError> {
    if is_stdio(path) {
        return Ok(());
    }
    let t = plain_target(path)?;
    let parent = match t.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !parent.is_dir() {
        return Err(write_error(path, format!("directory {} does not exist", parent.display())));
    }
    probe(&tmp_path(&t))
}

/// An error naming `flag` if the output `out` is one of `inputs` (through links and relative
/// paths): writing it would destroy the input.
pub fn check_not_an_input(out: &Path, inputs: &[&Path], flag: &'static str) -> Result<(), FileError> {
    let Some(out) = target(out).and_then(|t| t.canonicalize().ok()) else { return Ok(()) };
    for input in inputs {
        if !is_stdio(input) && input.canonicalize().is_ok_and(|i| i == out) {
            return Err(FileError::OverwritesInput { flag, path: input.display().to_string() });
        }
    }
    Ok(())
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    PathBuf::from(tmp)
}

/// Writes `bytes` to the file `path` (through a link; `-`: stdout), all or nothing.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    use std::io::Write as _;
    let err = |e: std::io::Error| write_error(path, e.to_string());
    if is_stdio(path) {
        let mut out = std::io::stdout().lock();
        return out.write_all(bytes).and_then(|()| out.flush()).map_err(stdout_error);
    }
    let t = plain_target(path)?;
    let tmp = tmp_path(&t);
    write_temporary(&tmp, bytes).map_err(err)?;
    commit_temporaries(&[(&tmp, &t)], &[]).map_err(|(_, e)| err(e))
}

/// Writes `(name, text)` files into `dir` (created if needed), all or nothing: each under a
/// `.tmp` name beside its target first, renamed into place once every one is written;
/// returns the paths written. A failed or interrupted write removes its temporary files and
/// the directories it created.
pub fn write_staged<N: AsRef<Path>>(dir: &Path, files: &[(N, String)]) -> Result<Vec<PathBuf>, FileError> {
    let created = create_dirs(dir).map_err(|e| write_error(dir, e.to_string()))?;
    let mut staged: Vec<(PathBuf, PathBuf, PathBuf)> = Vec::new();
    let discard = |staged: &[(PathBuf, PathBuf, PathBuf)]| {
        staged.iter().for_each(|(t, _, _)| discard_temporary(t));
        discard_dirs(&created);
    };
    for (name, text) in files {
        let path = dir.join(name);
        let target = match plain_target(&path) {
            Ok(t) => t,
            Err(e) => {
                discard(&staged);
                return Err(e);
            }
        };
        let tmp = tmp_path(&target);
        if let Err(e) = write_temporary(&tmp, text.as_bytes()) {
            discard(&staged);
            return Err(write_error(&path, e.to_string()));
        }
        staged.push((tmp, target, path));
    }
    let pairs: Vec<(&Path, &Path)> = staged.iter().map(|(tmp, target, _)| (tmp.as_path(), target.as_path())).collect();
    let committed = commit_temporaries(&pairs, &created);
    committed.map_err(|(i, e)| write_error(&staged[i].2, e.to_string()))?;
    Ok(staged.into_iter().map(|(_, _, path)| path).collect())
}

/// What this process is writing now: the temporary files (`name.tmp` beside each target) and
/// the directories created for them, so that [`remove_temporaries_and_exit`] (the CLI's
/// SIGINT/SIGTERM handler) can remove them: an interrupted run leaves neither a `.tmp`, nor a
/// mix of old and new outputs, nor a directory it created. Once `stopping`, nothing new is
/// created.
struct Temporaries {
    files: Vec<PathBuf>,
    /// Deepest first.
    dirs: Vec<PathBuf>,
    stopping: bool,
}

static TEMPORARIES: Mutex<Temporaries> =
    Mutex::new(Temporaries { files: Vec::new(), dirs: Vec::new(), stopping: false });

fn temporaries() -> MutexGuard<'static, Temporaries> {
    TEMPORARIES.lock().unwrap_or_else(|e| e.into_inner())
}

fn stopping() -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::Interrupted, "the process is stopping")
}

/// Creates `dir` and its missing ancestors, registered; returns those it created, deepest
/// first.
fn create_dirs(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut t = temporaries();
    if t.stopping {
        return Err(stopping());
    }
    let missing: Vec<PathBuf> =
        dir.ancestors().take_while(|a| !a.as_os_str().is_empty() && !a.exists()).map(Path::to_path_buf).collect();
    let made = std::fs::create_dir_all(dir);
    t.dirs.extend(missing.iter().cloned());
    made.map(|()| missing)
}

/// Removes the directories of `created` (deepest first) that are empty, and forgets them.
fn discard_dirs(created: &[PathBuf]) {
    let mut t = temporaries();
    for d in created {
        let _ = std::fs::remove_dir(d);
    }
    t.dirs.retain(|d| !created.contains(d));
}

/// Creates the temporary file `tmp` and registers it, under the lock: the handler either
/// runs before (and no file is created) or finds it registered.
fn create_temporary(tmp: &Path) -> std::io::Result<std::fs::File> {
    let mut t = temporaries();
    if t.stopping {
        return Err(stopping());
    }
    let file = std::fs::File::create(tmp)?;
    t.files.push(tmp.to_path_buf());
    Ok(file)
}

/// Opens the temporary file `tmp` with `options` and registers it, for a caller that writes
/// and renames it itself (the sweep log's replacement, which must hold the log's lock while
/// it writes): a stop before [`rename_temporary`] removes it.
pub fn open_temporary(tmp: &Path, options: &std::fs::OpenOptions) -> std::io::Result<std::fs::File> {
    let mut t = temporaries();
    if t.stopping {
        return Err(stopping());
    }
    let file = options.open(tmp)?;
    t.files.push(tmp.to_path_buf());
    Ok(file)
}

/// Renames the temporary file `tmp` of [`open_temporary`] to `target` and forgets it, under
/// the lock (a stop removes it before or finds it renamed); on an error it is removed.
pub fn rename_temporary(tmp: &Path, target: &Path) -> std::io::Result<()> {
    let mut t = temporaries();
    let renamed = if t.stopping { Err(stopping()) } else { std::fs::rename(tmp, target) };
    if renamed.is_err() {
        let _ = std::fs::remove_file(tmp);
    }
    t.files.retain(|p| p != tmp);
    renamed
}

/// Removes the temporary file `tmp` (a failed or probing write) and forgets it.
pub fn discard_temporary(tmp: &Path) {
    let mut t = temporaries();
    let _ = std::fs::remove_file(tmp);
    t.files.retain(|p| p != tmp);
}

/// Writes `bytes` to the new temporary file `tmp`; on an error it is removed.
fn write_temporary(tmp: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write as _;
    let written = create_temporary(tmp).and_then(|mut f| f.write_all(bytes));
    if written.is_err() {
        discard_temporary(tmp);
    }
    written
}

/// Renames each `(tmp, target)` into place and forgets the temporary files and the
/// directories `created` for them, under the lock: a stop comes either before the first
/// rename (and removes them all) or after the last (every output is the new one). At the
/// first failed rename, returns its index with the error and removes the temporary files not
/// renamed.
fn commit_temporaries(pairs: &[(&Path, &Path)], created: &[PathBuf]) -> Result<(), (usize, std::io::Error)> {
    let mut t = temporaries();
    if t.stopping {
        return Err((0, stopping()));
    }
    let mut result = Ok(());
    for (i, (tmp, target)) in pairs.iter().enumerate() {
        if let Err(e) = std::fs::rename(tmp, target) {
            pairs[i..].iter().for_each(|(tmp, _)| {
                let _ = std::fs::remove_file(tmp);
            });
            result = Err((i, e));
            break;
        }
    }
    t.files.retain(|p| !pairs.iter().any(|(tmp, _)| p == tmp));
    t.dirs.retain(|d| !created.contains(d));
    result
}

/// Removes every temporary file being written and the directories created for them (if
/// empty), prints `message` on stderr and ends the process with `code`. It keeps the registry
/// locked until the end, so that no writer creates or renames another file in between (a
/// rename in progress finishes first: the outputs are then all old or all new). For the
/// command line's SIGINT/SIGTERM handler, which runs on a thread of its own.
pub fn remove_temporaries_and_exit(code: i32, message: &str) -> ! {
    STOP_REQUESTED.store(true, std::sync::atomic::Ordering::SeqCst);
    let mut t = temporaries();
    t.stopping = true;
    for path in std::mem::take(&mut t.files) {
        let _ = std::fs::remove_file(path);
    }
    for dir in std::mem::take(&mut t.dirs) {
        let _ = std::fs::remove_dir(dir);
    }
    eprintln!("{message}");
    std::process::exit(code)
}

/// Set as [`remove_temporaries_and_exit`] starts: a run that finishes while the handler
/// waits for the lock must not exit 0 before it.
static STOP_REQUESTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether a stop was requested ([`remove_temporaries_and_exit`] has started).
pub fn stop_requested() -> bool {
    STOP_REQUESTED.load(std::sync::atomic::Ordering::SeqCst)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("promp-rollout-files-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(dir).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    }

    /// A write that fails part-way removes the temporary files already written and the
    /// directories it created, and forgets them; a whole write leaves only its outputs.
    #[test]
    fn a_failed_write_leaves_neither_temporaries_nor_directories() {
        let base = scratch("staged");
        std::fs::create_dir_all(base.join("b")).unwrap();
        let files = [("a", "x".to_string()), ("b", "y".to_string())];
        let e = write_staged(&base, &files).unwrap_err();
        assert!(e.to_string().contains("is a directory"), "{e}");
        assert_eq!(names(&base), ["b"]);
        // The second file's `.tmp` cannot be created ("a" is not a directory yet): the first
        // `.tmp` and both directories created for them go.
        let deep = base.join("new").join("deeper");
        let files = [("a", "x".to_string()), ("a/x", "y".to_string())];
        assert!(write_staged(&deep, &files).is_err());
        assert_eq!(names(&base), ["b"], "the created directories are removed");
        let t = temporaries();
        assert!(t.files.iter().chain(&t.dirs).all(|p| !p.starts_with(&base)), "nothing of it stays registered");
        drop(t);
        let written = write_staged(&deep, &[("a", "x".to_string())]).unwrap();
        assert_eq!((written, names(&deep)), (vec![deep.join("a")], vec!["a".to_string()]));
        std::fs::remove_dir_all(&base).unwrap();
    }
}
