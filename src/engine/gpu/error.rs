//! wgpu errors as [`EngineError`]s: one-line messages and validation error scopes.

use super::super::EngineError;

/// `s` on one line (wgpu's messages span several).
pub(super) fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Runs `f` in a validation error scope of `device`; a panic inside wgpu/naga (a
/// shader-translation bug) becomes an error too, so a bad shader never takes the process down.
pub(super) fn scoped<T>(device: &wgpu::Device, what: &str, f: impl FnOnce() -> T) -> Result<T, EngineError> {
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    let out = match out {
        Ok(v) => v,
        Err(_) => {
            drop(pollster::block_on(scope.pop()));
            return Err(EngineError::Gpu { reason: format!("{what}: the shader translator panicked") });
        }
    };
    match pollster::block_on(scope.pop()) {
        Some(e) => Err(EngineError::Gpu { reason: format!("{what}: {}", one_line(&e.to_string())) }),
        None => Ok(out),
    }
}
