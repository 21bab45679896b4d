//! Counter-based random numbers: Philox4x32-10 (Salmon et al., SC'11, "Random123").
//!
//! Every draw is a pure function of `(seed, stream, rollout, step, lane)`, so a run gives the
//! same numbers whatever the thread count, batch split or backend. The generator uses only
//! 32-bit integer operations so that `shaders/rng.wgsl` can reproduce it bit for bit.
//!
//! Layout: key = `(seed_lo, seed_hi)`, counter = `(lane / 4, step, rollout, stream)`. One
//! Philox block gives four `u32`, turned into four standard normals by two Box–Muller pairs.

use crate::scalar::Real;

const M0: u32 = 0xD251_1F53;
const M1: u32 = 0xCD9E_8D57;
const W0: u32 = 0x9E37_79B9;
const W1: u32 = 0xBB67_AE85;

/// Independent purposes of random draws; each has its own counter space.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Stream {
    /// Initial rollout states `y_0 ~ N(μ_0, Σ_0)`; `step` is 0.
    InitialState = 0,
    /// Motor noise `ε` of the ProMP controller, one block set per (rollout, step).
    ControlNoise = 1,
    /// Via-point noise of demonstrations; `rollout` is the demonstration index.
    Demo = 2,
}

#[inline(always)]
fn mulhilo(a: u32, b: u32) -> (u32, u32) {
    let p = (a as u64) * (b as u64);
    ((p >> 32) as u32, p as u32)
}

/// Philox4x32 with 10 rounds: the raw block function.
#[inline]
pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let mut c = counter;
    let mut k = key;
    for round in 0..10 {
        if round > 0 {
            k[0] = k[0].wrapping_add(W0);
            k[1] = k[1].wrapping_add(W1);
        }
        let (hi0, lo0) = mulhilo(M0, c[0]);
        let (hi1, lo1) = mulhilo(M1, c[2]);
        c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0];
    }
    c
}

/// Uniform in the open interval (0, 1) from the top 24 bits of `x`.
///
/// 24 bits so that the value is exact in `f32` and `f64` alike: the f32 mirror, the GPU and
/// the f64 reference see the same uniforms. The smallest value is 2⁻²⁵, which bounds a
/// Box–Muller normal by about 5.9 in magnitude (a 4e-9 tail, irrelevant for rollouts).
#[inline(always)]
pub fn uniform_open<T: Real>(x: u32) -> T {
    T::of(((x >> 8) as f64 + 0.5) * (1.0 / 16_777_216.0))
}

/// The seeded generator. Cheap to copy; holds only the key.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rng {
    key: [u32; 2],
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self { key: [seed as u32, (seed >> 32) as u32] }
    }

    /// The Philox key `(seed_lo, seed_hi)` (uploaded to the shaders).
    pub fn key(&self) -> [u32; 2] {
        self.key
    }

    /// The raw block number `block` for `(stream, rollout, step)`.
    #[inline]
    pub fn block(&self, stream: Stream, rollout: u32, step: u32, block: u32) -> [u32; 4] {
        philox4x32_10([block, step, rollout, stream as u32], self.key)
    }

    /// Fills `out[j]` with standard normal lane `j` of `(stream, rollout, step)`.
    ///
    /// Box–Muller with the angle reduced to (-π, π) so that `sin`/`cos` stay accurate in f32.
    pub fn normals<T: Real>(&self, stream: Stream, rollout: u32, step: u32, out: &mut [T]) {
        for (b, chunk) in out.chunks_mut(4).enumerate() {
            let z = box_muller4::<T>(self.block(stream, rollout, step, b as u32));
            chunk.copy_from_slice(&z[..chunk.len()]);
        }
    }
}

/// Four standard normals from one Philox block.
#[inline]
pub fn box_muller4<T: Real>(u: [u32; 4]) -> [T; 4] {
    let pair = |a: u32, b: u32| -> (T, T) {
        let r = (T::of(-2.0) * uniform_open::<T>(a).ln()).sqrt();
        let theta = T::two_pi() * (uniform_open::<T>(b) - T::of(0.5));
        (r * theta.cos(), r * theta.sin())
    };
    let (z0, z1) = pair(u[0], u[1]);
    let (z2, z3) = pair(u[2], u[3]);
    [z0, z1, z2, z3]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Known-answer vectors of the Random123 distribution (kat_vectors, philox4x32_10).
    #[test]
    fn philox_known_answers() {
        assert_eq!(philox4x32_10([0; 4], [0; 2]), [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8]);
        assert_eq!(philox4x32_10([u32::MAX; 4], [u32::MAX; 2]), [0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd]);
        assert_eq!(
            philox4x32_10([0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344], [0xa4093822, 0x299f31d0]),
            [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1]
        );
    }

    #[test]
    fn normals_have_unit_moments() {
        let rng = Rng::new(7);
        let n = 200_000usize;
        let (mut s1, mut s2, mut s4) = (0.0, 0.0, 0.0);
        let mut buf = [0.0f64; 8];
        for r in 0..(n / 8) as u32 {
            rng.normals(Stream::ControlNoise, r, 3, &mut buf);
            for &z in &buf {
                s1 += z;
                s2 += z * z;
                s4 += z * z * z * z;
            }
        }
        let nf = n as f64;
        assert!((s1 / nf).abs() < 0.01, "mean {}", s1 / nf);
        assert!((s2 / nf - 1.0).abs() < 0.01, "var {}", s2 / nf);
        assert!((s4 / nf - 3.0).abs() < 0.06, "kurtosis {}", s4 / nf);
    }

    #[test]
    fn lanes_streams_and_seeds_differ() {
        let a = Rng::new(1).block(Stream::ControlNoise, 0, 0, 0);
        assert_ne!(a, Rng::new(2).block(Stream::ControlNoise, 0, 0, 0));
        assert_ne!(a, Rng::new(1).block(Stream::InitialState, 0, 0, 0));
        assert_ne!(a, Rng::new(1).block(Stream::ControlNoise, 1, 0, 0));
        assert_ne!(a, Rng::new(1).block(Stream::ControlNoise, 0, 1, 0));
        assert_ne!(a, Rng::new(1).block(Stream::ControlNoise, 0, 0, 1));
    }
}
