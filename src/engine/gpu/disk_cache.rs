//! The compiled pipelines kept across processes: a [`wgpu::PipelineCache`] stored in one file
//! per (adapter, driver, shader source) under `$XDG_CACHE_HOME/promp-rollout` (else
//! `~/.cache/promp-rollout`), so that only a machine's first process pays for the driver's
//! shader compilation (seconds on lavapipe).
//!
//! The file is `MAGIC`, the SHA-256 of the identity (wgpu's cache key of the adapter, the
//! driver's name and version, the crate version and the composed shader source), the SHA-256
//! of the payload, then the payload: wgpu's own header does not check the payload (its hash
//! field is reserved), so a file that is cut, corrupt, stale or of another machine is
//! ignored here and rewritten after the next compilation, never handed to the driver.
//! Writes go to a temporary file renamed over the old one, so concurrent processes never
//! read half a file. `PROMP_ROLLOUT_PIPELINE_CACHE=off` turns the cache off; any other value
//! is the directory to keep it in.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

const MAGIC: &[u8; 8] = b"PRPLC001";
const HEADER: usize = 8 + 32 + 32;

/// A device's pipeline cache and the file it persists to.
pub struct DiskCache {
    pub cache: wgpu::PipelineCache,
    path: PathBuf,
    identity: [u8; 32],
    /// Length of the payload last written (or read), to skip rewriting unchanged data.
    saved: Mutex<usize>,
}

/// Where the cache lives: `PROMP_ROLLOUT_PIPELINE_CACHE`, else `$XDG_CACHE_HOME/promp-rollout`,
/// else `$HOME/.cache/promp-rollout`; `None` when turned off or no directory is known.
pub fn directory() -> Option<PathBuf> {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    if let Some(p) = var("PROMP_ROLLOUT_PIPELINE_CACHE") {
        return (p.as_os_str() != "off").then_some(p);
    }
    var("XDG_CACHE_HOME").or_else(|| var("HOME").map(|h| h.join(".cache"))).map(|d| d.join("promp-rollout"))
}

/// The payload of `file` if it is whole and of `identity`.
pub fn verified(file: &[u8], identity: &[u8; 32]) -> Option<Vec<u8>> {
    if file.len() < HEADER || &file[..8] != MAGIC || &file[8..40] != identity {
        return None;
    }
    let payload = &file[HEADER..];
    (Sha256::digest(payload).as_slice() == &file[40..72]).then(|| payload.to_vec())
}

/// `payload` framed for [`verified`].
fn framed(payload: &[u8], identity: &[u8; 32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(identity);
    out.extend_from_slice(&Sha256::digest(payload));
    out.extend_from_slice(payload);
    out
}

impl DiskCache {
    /// The cache of `device` (opened with [`wgpu::Features::PIPELINE_CACHE`]) in `dir`,
    /// seeded from its file when that verifies; `None` where wgpu keeps no cache for the
    /// adapter's backend (only Vulkan has one).
    pub fn open(device: &wgpu::Device, info: &wgpu::AdapterInfo, shader: &str, dir: &Path) -> Option<Self> {
        let key = wgpu::util::pipeline_cache_key(info)?;
        let mut h = Sha256::new();
        for part in [key.as_str(), &info.driver, &info.driver_info, env!("CARGO_PKG_VERSION"), shader] {
            h.update(part.as_bytes());
            h.update([0]);
        }
        let identity: [u8; 32] = h.finalize().into();
        let hex: String = identity[..8].iter().map(|b| format!("{b:02x}")).collect();
        let path = dir.join(format!("{key}_{hex}.bin"));
        let data = std::fs::read(&path).ok().and_then(|f| verified(&f, &identity));
        // SAFETY: `data` is a payload `PipelineCache::get_data` returned for an adapter of
        // this cache key, driver and shader source (the identity hash in the file's header),
        // unaltered since (its SHA-256); with `fallback` wgpu starts empty where the driver
        // rejects it.
        let cache = unsafe {
            device.create_pipeline_cache(&wgpu::PipelineCacheDescriptor {
                label: Some("promp-rollout"),
                data: data.as_deref(),
                fallback: true,
            })
        };
        let saved = Mutex::new(data.map_or(0, |d| d.len()));
        Some(Self { cache, path, identity, saved })
    }

    /// Writes the cache's data to its file if it grew (after a compilation). Failures
    /// (read-only home, full disk) only cost the next process its warm start.
    pub fn save(&self) {
        let Some(data) = self.cache.get_data() else { return };
        let mut saved = self.saved.lock().unwrap_or_else(|p| p.into_inner());
        if data.len() == *saved {
            return;
        }
        let Some(dir) = self.path.parent() else { return };
        let tmp = self.path.with_extension(format!("tmp{}", std::process::id()));
        let written = std::fs::create_dir_all(dir)
            .and_then(|()| std::fs::write(&tmp, framed(&data, &self.identity)))
            .and_then(|()| std::fs::rename(&tmp, &self.path));
        match written {
            Ok(()) => *saved = data.len(),
            Err(_) => {
                let _ = std::fs::remove_file(&tmp);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_whole_files_of_the_same_identity_verify() {
        let (id, other) = ([7u8; 32], [8u8; 32]);
        let payload: Vec<u8> = (0..1000u32).map(|i| (i * 31 % 251) as u8).collect();
        let file = framed(&payload, &id);
        assert_eq!(verified(&file, &id), Some(payload.clone()));
        assert_eq!(verified(&file, &other), None, "another adapter, driver or shader");
        assert_eq!(verified(&file[..file.len() - 1], &id), None, "cut");
        let mut corrupt = file.clone();
        corrupt[HEADER + 500] ^= 1;
        assert_eq!(verified(&corrupt, &id), None, "one bit flipped");
        assert_eq!(verified(&file[..HEADER - 1], &id), None);
        assert_eq!(verified(b"", &id), None);
        let mut magic = file;
        magic[0] = b'X';
        assert_eq!(verified(&magic, &id), None);
    }
}
