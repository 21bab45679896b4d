//! How many rollout slots and recorded trajectories fit the adapter's limits, checked before
//! any buffer is created (a run that cannot fit gets [`EngineError::TooLarge`], never a
//! validation panic).

use super::super::EngineError;
use super::buffers::{self, WG};
use super::path::ModelPath;
use super::pipelines;
use crate::control::TimeTerms;

/// What a run asks for.
#[derive(Clone, Copy, Debug)]
pub(super) struct Want {
    /// Where the model is evaluated.
    pub path: ModelPath,
    /// The shadow PD reference (a second uploaded local model per slot on the host path).
    pub shadow: bool,
    /// Floats of the global linear model's block the device evaluates: non-zero exactly on
    /// [`ModelPath::GlobalLinearInShader`].
    pub global_block: usize,
    /// Recorded trajectories.
    pub rec: usize,
    /// Most slots per group the engine allows.
    pub max_group: usize,
}

/// Slots of one group (a multiple of [`WG`]) and recorded trajectories per group.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Capacity {
    pub cap: usize,
    pub rec_cap: usize,
}

/// The group and trajectory capacity of `terms` under the limits `lim`.
pub(super) fn capacity(lim: &wgpu::Limits, t: &TimeTerms<f32>, want: Want) -> Result<Capacity, EngineError> {
    let (n, d, steps) = (t.n, t.n / 2, t.steps);
    let too = |reason: String| EngineError::TooLarge { reason };
    if lim.max_storage_buffers_per_shader_stage < pipelines::BINDINGS - 1 {
        return Err(too(format!(
            "the adapter allows {} storage buffers per stage, the engine needs {}",
            lim.max_storage_buffers_per_shader_stage,
            pipelines::BINDINGS - 1
        )));
    }
    if lim.max_compute_invocations_per_workgroup < WG as u32 || lim.max_compute_workgroup_storage_size < 4096 {
        return Err(too("the adapter's workgroups are smaller than 64 invocations / 4 KiB".into()));
    }
    let bind = lim.max_storage_buffer_binding_size.min(lim.max_buffer_size);
    let terms_bytes = 4 * buffers::terms_len(t) as u64;
    let per_wg = 4 * (steps * 2 * d) as u64;
    if terms_bytes > bind || per_wg > bind {
        return Err(too(format!(
            "{steps} steps of dimension {n} need {} bytes per binding, the adapter allows {bind}",
            terms_bytes.max(per_wg)
        )));
    }
    let block = 4 * want.global_block as u64;
    if block >= bind {
        return Err(too(format!("the global model's {block} bytes do not fit the adapter's {bind}-byte bindings")));
    }
    let mut cap = (bind / (4 * buffers::roll_stride(n, d, t.plan.rank) as u64)) as usize;
    cap = cap
        .min(((bind - block) / (4 * buffers::scratch_stride(n, d, want.path.is_host(), want.shadow) as u64)) as usize);
    cap = cap.min((bind / per_wg) as usize * WG);
    cap = cap.min(lim.max_compute_workgroups_per_dimension as usize * WG).min(want.max_group);
    cap -= cap % WG;
    if cap == 0 {
        return Err(too(format!("not even {WG} rollouts fit the adapter's {bind}-byte bindings")));
    }
    let traj_bytes = 4 * buffers::traj_stride(steps, n, d) as u64;
    let rec_cap = (bind / traj_bytes) as usize;
    if want.rec > 0 && rec_cap == 0 {
        return Err(too(format!("one recorded trajectory needs {traj_bytes} bytes, the adapter allows {bind}")));
    }
    Ok(Capacity { cap, rec_cap: rec_cap.min(want.rec) })
}
