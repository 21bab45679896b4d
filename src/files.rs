//! The user's files: inputs (`-` is stdin) and outputs that never destroy data.
//!
//! An output is written under `name.tmp` beside its target and renamed into place, so an
//! interrupted or failed run never leaves a half-written file under the final name. A
//! symbolic link is written through (its target is replaced, the link stays); a target that
//! is not a plain file (a directory, a device such as `/dev/null`, a pipe, a socket) is
//! refused before any work, as is an output that is one of the run's inputs. `-` as an
//! output file is stdout.

use crate::report::ReportError;
use std::path::{Path, PathBuf};

/// The name that means stdin (an input) or stdout (an output file).
pub const STDIO: &str = "-";

/// Whether `path` is [`STDIO`].
pub fn is_stdio(path: &Path) -> bool {
    path.as_os_str() == STDIO
}

/// The text of the input `path`; `-` reads stdin to its end.
pub fn read_text(path: &Path) -> std::io::Result<String> {
    if is_stdio(path) {
        return std::io::read_to_string(std::io::stdin());
    }
    std::fs::read_to_string(path)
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

fn write_error(path: &Path, reason: impl Into<String>) -> ReportError {
    ReportError::Write { path: path.display().to_string(), reason: reason.into() }
}

/// The file writing `path` replaces, if that is absent or a plain file.
fn plain_target(path: &Path) -> Result<PathBuf, ReportError> {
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
fn probe(path: &Path) -> Result<(), ReportError> {
    std::fs::write(path, b"").map_err(|e| write_error(path.parent().unwrap_or(path), e.to_string()))?;
    let _ = std::fs::remove_file(path);
    Ok(())
}

/// Checks, before a run starts, that it can write `names` into `dir`: `dir` is a directory
/// or does not exist yet (it is created when the outputs are written, so a failed run leaves
/// none behind), under a writable directory, and each output is absent or a plain file.
pub fn check_output_dir(dir: &Path, names: &[&str]) -> Result<(), ReportError> {
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => Err(write_error(dir, "exists and is not a directory")),
        Ok(_) => {
            for name in names {
                plain_target(&dir.join(name))?;
            }
            probe(&dir.join(".promp-rollout-probe"))
        }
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
pub fn check_output_file(path: &Path) -> Result<(), ReportError> {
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
pub fn check_not_an_input(out: &Path, inputs: &[&Path], flag: &'static str) -> Result<(), crate::Error> {
    let Some(out) = target(out).and_then(|t| t.canonicalize().ok()) else { return Ok(()) };
    for input in inputs {
        if !is_stdio(input) && input.canonicalize().is_ok_and(|i| i == out) {
            return Err(crate::tasks::usage(flag, &format!("would overwrite the input {}", input.display())));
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
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    use std::io::Write as _;
    let err = |e: std::io::Error| write_error(path, e.to_string());
    if is_stdio(path) {
        let mut out = std::io::stdout().lock();
        return out.write_all(bytes).and_then(|()| out.flush()).map_err(err);
    }
    let t = plain_target(path)?;
    let tmp = tmp_path(&t);
    std::fs::write(&tmp, bytes).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        err(e)
    })?;
    std::fs::rename(&tmp, &t).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        err(e)
    })
}

/// Writes `(name, text)` files into `dir` (created if needed), all or nothing: each under a
/// `.tmp` name beside its target first, renamed into place once every one is written;
/// returns the paths written.
pub fn write_staged<N: AsRef<Path>>(dir: &Path, files: &[(N, String)]) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(|e| write_error(dir, e.to_string()))?;
    let mut staged: Vec<(PathBuf, PathBuf, PathBuf)> = Vec::new();
    let discard = |staged: &[(PathBuf, PathBuf, PathBuf)]| {
        staged.iter().for_each(|(t, _, _)| {
            let _ = std::fs::remove_file(t);
        })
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
        if let Err(e) = std::fs::write(&tmp, text.as_bytes()) {
            let _ = std::fs::remove_file(&tmp);
            discard(&staged);
            return Err(write_error(&path, e.to_string()));
        }
        staged.push((tmp, target, path));
    }
    let mut written = Vec::new();
    for (i, (tmp, target, path)) in staged.iter().enumerate() {
        if let Err(e) = std::fs::rename(tmp, target) {
            discard(&staged[i..]);
            return Err(write_error(path, e.to_string()));
        }
        written.push(path.clone());
    }
    Ok(written)
}
