//! `runs.jsonl`: one JSON line per finished run, appended as runs finish; the sweep's source
//! of truth and its resume point. A line is written whole and flushed, so a killed sweep
//! loses at most the line it was writing: a truncated last line is ignored (and cut off
//! before the next append).

use super::SweepError;
use crate::config::Config;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// The file name of the run log in a sweep directory.
pub const RUNS_FILE: &str = "runs.jsonl";

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ok,
    /// The run stopped with an error (the row's `error`); an input error is not retried.
    Error,
}

/// One line of `runs.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// [`run_id`] of the run's resolved configuration.
    pub run_id: String,
    /// The point's position in the grid's expansion (0-based).
    pub index: usize,
    /// The varied keys and their values (dotted keys).
    pub point: serde_json::Map<String, serde_json::Value>,
    pub status: Status,
    /// The error's one line (`null` when the run finished).
    pub error: Option<String>,
    /// The run's `summary.json` object (`null` after an error).
    pub summary: Option<serde_json::Value>,
    /// The machine that ran it.
    pub host: String,
    /// The crate version that ran it.
    pub version: String,
}

impl Row {
    /// Whether it finished (an error row is a result too: the run was tried).
    pub fn ok(&self) -> bool {
        self.status == Status::Ok
    }
}

/// `value` with every object's keys sorted, for a hash that does not depend on field order.
fn canonical(value: serde_json::Value) -> serde_json::Value {
    match value {
        serde_json::Value::Object(m) => {
            let mut entries: Vec<(String, serde_json::Value)> = m.into_iter().collect();
            entries.sort_by(|a, b| a.0.cmp(&b.0));
            serde_json::Value::Object(entries.into_iter().map(|(k, v)| (k, canonical(v))).collect())
        }
        serde_json::Value::Array(a) => serde_json::Value::Array(a.into_iter().map(canonical).collect()),
        v => v,
    }
}

/// The run's identity: the first 16 hex digits of SHA-256 over the canonical JSON of its
/// resolved configuration (sorted keys; `output.dir` cleared, since where a run would write
/// does not change its numbers), a newline and the crate version. A file the config names
/// (`demos.file`, `promp.file`) enters by its path, not its contents.
pub fn run_id(config: &Config) -> String {
    let mut c = config.clone();
    c.output.dir.clear();
    // Invariant: a Config is plain data (numbers, strings, tables), which always serialises.
    let json = canonical(serde_json::to_value(&c).expect("a config serialises"));
    let mut h = Sha256::new();
    h.update(json.to_string().as_bytes());
    h.update(b"\n");
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    h.finalize()[..8].iter().map(|b| format!("{b:02x}")).collect()
}

/// This machine's name (for the rows; `unknown` where the kernel does not say).
pub fn host() -> String {
    std::env::var("HOSTNAME")
        .ok()
        .filter(|h| !h.is_empty())
        .or_else(|| std::fs::read_to_string("/proc/sys/kernel/hostname").ok().map(|h| h.trim().to_string()))
        .or_else(|| std::env::var("COMPUTERNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

fn io(path: &Path, e: impl std::fmt::Display) -> SweepError {
    SweepError::Read { path: path.display().to_string(), reason: e.to_string() }
}

/// The rows of `dir/runs.jsonl` (none when it does not exist), and whether its last line
/// was cut off. A line that does not parse anywhere but last is an error naming it.
pub fn read(dir: &Path) -> Result<(Vec<Row>, bool), SweepError> {
    read_lines(&dir.join(RUNS_FILE))
}

/// The JSON lines of `path` as `T`s (none when it does not exist), and whether its last
/// line was cut off (ignored); a bad line anywhere else is an error naming it. The reader
/// of every append-only log ([`RunLog`]): a sweep's rows, `reproduce`'s checkpoints.
pub fn read_lines<T: serde::de::DeserializeOwned>(path: &Path) -> Result<(Vec<T>, bool), SweepError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Vec::new(), false)),
        Err(e) => return Err(io(path, e)),
    };
    let mut rows = Vec::new();
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        // A last line without its newline was cut before its write ended: ignored.
        if i + 1 == lines.len() && !line.ends_with('\n') {
            return Ok((rows, true));
        }
        match serde_json::from_str::<T>(line) {
            Ok(row) => rows.push(row),
            Err(e) => return Err(io(path, format!("line {}: {} (not a line this log holds)", i + 1, e))),
        }
    }
    Ok((rows, false))
}

/// An open append-only log (a sweep's `runs.jsonl`, `reproduce`'s checkpoints), appended to
/// as runs finish; holds an exclusive lock so that two processes never write one file.
pub struct RunLog {
    file: std::sync::Mutex<std::fs::File>,
    path: PathBuf,
}

impl RunLog {
    /// Opens `dir/runs.jsonl` ([`RunLog::open_file`]).
    pub fn open(dir: &Path, truncate: bool) -> Result<Self, SweepError> {
        Self::open_file(&dir.join(RUNS_FILE), truncate)
    }

    /// Opens (creating its directory and the file) `path` for appending; `truncate` starts
    /// it empty. A cut last line is removed first, so that the next line starts on a line of
    /// its own.
    pub fn open_file(path: &Path, truncate: bool) -> Result<Self, SweepError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        }
        let path = path.to_path_buf();
        let file = loop {
            let file = std::fs::OpenOptions::new()
                .read(true)
                .append(true)
                .create(true)
                .open(&path)
                .map_err(|e| io(&path, e))?;
            if let Err(e) = file.try_lock() {
                return Err(match e {
                    std::fs::TryLockError::WouldBlock => SweepError::Busy { path: path.display().to_string() },
                    std::fs::TryLockError::Error(e) => io(&path, e),
                });
            }
            // A file replaced under its name between the open and the lock is not the log:
            // lock the one the name holds now.
            if same_file(&file, &path) {
                break file;
            }
        };
        let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
        let keep = if truncate { 0 } else { text.rfind('\n').map_or(0, |i| i + 1) };
        if keep < text.len() {
            file.set_len(keep as u64).map_err(|e| io(&path, e))?;
        }
        Ok(Self { file: std::sync::Mutex::new(file), path })
    }

    /// Replaces the whole log by `text` (lines as [`RunLog::append`] writes them), still under
    /// the lock: written beside it and renamed over it, so that a crash leaves the old log or
    /// the new one, never a part; the lock moves to the new file.
    pub fn replace(&mut self, text: &str) -> Result<(), SweepError> {
        let tmp = self.path.with_extension("jsonl.tmp");
        // Registered: an interrupt before the rename removes it (files.rs).
        let mut options = std::fs::OpenOptions::new();
        options.read(true).append(true).create(true).truncate(false);
        let new = crate::files::open_temporary(&tmp, &options).map_err(|e| io(&tmp, e))?;
        let written = new
            .lock()
            .and_then(|()| new.set_len(0))
            .and_then(|()| (&new).write_all(text.as_bytes()))
            .and_then(|()| new.sync_data());
        if let Err(e) = written {
            crate::files::discard_temporary(&tmp);
            return Err(io(&tmp, e));
        }
        crate::files::rename_temporary(&tmp, &self.path).map_err(|e| io(&self.path, e))?;
        *self.file.get_mut().unwrap_or_else(|e| e.into_inner()) = new;
        Ok(())
    }

    /// Appends `row` as one line and flushes it to the disk.
    pub fn append(&self, row: &Row) -> Result<(), SweepError> {
        let mut line = serde_json::to_string(row).map_err(|e| io(&self.path, e))?;
        line.push('\n');
        self.append_line(&line)
    }

    /// Appends `line` (one row's JSON and its newline, as [`RunLog::append`] writes it).
    pub fn append_line(&self, line: &str) -> Result<(), SweepError> {
        let mut f = self.file.lock().unwrap_or_else(|e| e.into_inner());
        f.write_all(line.as_bytes()).and_then(|()| f.sync_data()).map_err(|e| io(&self.path, e))
    }
}

/// Whether the open `file` is the file `path` names now.
fn same_file(file: &std::fs::File, path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt as _;
        match (file.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = (file, path);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(i: usize) -> Row {
        Row {
            run_id: format!("{i:016x}"),
            index: i,
            point: serde_json::Map::new(),
            status: Status::Ok,
            error: None,
            summary: Some(serde_json::json!({"dist_error": 0.5})),
            host: "h".into(),
            version: "v".into(),
        }
    }

    #[test]
    fn the_id_is_the_resolved_config_and_the_version() {
        let c = Config::embedded();
        // Golden: a change here changes every recorded sweep's ids, say so in the CHANGELOG.
        assert_eq!(run_id(&c), "ef9e6d38e3dda48f");
        assert_eq!(run_id(&c).len(), 16);
        let mut moved = c.clone();
        moved.output.dir = "elsewhere".into();
        assert_eq!(run_id(&moved), run_id(&c), "the output directory is not part of a run");
        let mut other = c.clone();
        other.seed = 2;
        assert_ne!(run_id(&other), run_id(&c));
        let mut set = c.clone();
        set.set(&["seed=1".parse().unwrap()]).unwrap();
        assert_eq!(run_id(&set), run_id(&c), "a setting to the value it had is the same run");
    }

    #[test]
    fn a_cut_last_line_is_ignored_and_removed_before_the_next() {
        let dir = std::env::temp_dir().join(format!("promp-runs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let log = RunLog::open(&dir, false).unwrap();
        log.append(&row(0)).unwrap();
        log.append(&row(1)).unwrap();
        drop(log);
        let full = std::fs::read_to_string(dir.join(RUNS_FILE)).unwrap();
        let cut = &full[..full.len() - 10];
        std::fs::write(dir.join(RUNS_FILE), cut).unwrap();
        let (rows, truncated) = read(&dir).unwrap();
        assert_eq!((rows, truncated), (vec![row(0)], true));
        let log = RunLog::open(&dir, false).unwrap();
        log.append(&row(2)).unwrap();
        assert_eq!(read(&dir).unwrap(), (vec![row(0), row(2)], false));
        assert!(matches!(RunLog::open(&dir, false), Err(SweepError::Busy { .. })), "one writer per directory");
        drop(log);
        std::fs::write(dir.join(RUNS_FILE), format!("not json\n{}", serde_json::to_string(&row(1)).unwrap())).unwrap();
        let e = read(&dir).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
