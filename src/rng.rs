//! Counter-based random numbers: Philox4x32-10 (Salmon et al., SC'11, "Random123").
//!
//! Every draw is a pure function of `(seed, stream, rollout, step, lane)`, so a run gives the
//! same numbers whatever the thread count, batch split or backend. The generator uses only
//! 32-bit integer operations so that `shaders/rng.wgsl` can reproduce it bit for bit.
//!
//! Layout: key = `(seed_lo, seed_hi)`, counter = `(lane / 4, step, rollout, stream)`. One
//! Philox block gives four `u32`, turned into four standard normals by two Box–Muller pairs.
//!
//! Everything the GPU must reproduce (initial states, motor noise, demonstrations) uses the
//! keyed streams of [`Rng::normals`]. [`PhiloxRng`] is the same generator behind `rand`'s
//! [`RngCore`]/[`SeedableRng`] traits, walking the counter space of the host-only
//! [`Stream::Host`]: for draws that never happen on the GPU, and for library users who want
//! `rand`'s distributions.

use rand::{RngCore, SeedableRng};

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
    /// Host-only draws of [`PhiloxRng`]; no shader uses this stream.
    Host = 3,
    /// Weight samples of a ProMP ([`crate::promp::Promp::sample`]); `rollout` is the sample.
    PrompSample = 4,
    /// Torque noise of the demonstrations' tracking; `rollout` is the demonstration index,
    /// `step` the control step. Host only.
    DemoTorque = 5,
    /// Null replicates of the verdict's distribution test; `rollout` is the replicate.
    /// Host only.
    NullSample = 6,
    /// The plan law's weight sample `ξ` of `z = K₀ (y₀ − μ₀) + L₀ ξ`; `step` is 0.
    PlanSample = 7,
    /// Exploration torque of online runs (`rollouts.online_excitation`), D normals per
    /// (rollout, step).
    Excitation = 8,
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

/// A sequential generator for `rand`: Philox4x32-10 keyed like [`Rng::new`] (`seed`), run
/// over the counters `(block, step, rollout, Stream::Host)` of the host-only stream, with
/// `(block, step, rollout)` read as one 96-bit little-endian block index `0, 1, 2, …`.
///
/// Each block gives four `u32`, returned in order by [`RngCore::next_u32`]; `next_u64` is two
/// consecutive words, low first; `fill_bytes` writes consecutive words little-endian (a
/// partial last word is consumed whole). So the first block is
/// `Rng::new(seed).block(Stream::Host, 0, 0, 0)`.
///
/// Not for anything the GPU must reproduce: those draws use the keyed streams of
/// [`Rng::normals`], which do not depend on the order of the draws.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PhiloxRng {
    key: [u32; 2],
    /// Index of the next block to compute: `(block, step, rollout)`.
    counter: [u32; 3],
    /// The current block's words; `buf[pos..]` are still unused.
    buf: [u32; 4],
    pos: usize,
}

impl PhiloxRng {
    /// The generator of `seed` (the same key as `Rng::new(seed)`), at block 0.
    pub fn new(seed: u64) -> Self {
        Self { key: Rng::new(seed).key(), counter: [0; 3], buf: [0; 4], pos: 4 }
    }

    fn refill(&mut self) {
        let [c0, c1, c2] = self.counter;
        self.buf = philox4x32_10([c0, c1, c2, Stream::Host as u32], self.key);
        self.pos = 0;
        let (c0, carry) = c0.overflowing_add(1);
        let (c1, carry) = c1.overflowing_add(carry as u32);
        self.counter = [c0, c1, c2.wrapping_add(carry as u32)];
    }
}

impl RngCore for PhiloxRng {
    fn next_u32(&mut self) -> u32 {
        if self.pos == 4 {
            self.refill();
        }
        let x = self.buf[self.pos];
        self.pos += 1;
        x
    }

    fn next_u64(&mut self) -> u64 {
        let lo = self.next_u32() as u64;
        let hi = self.next_u32() as u64;
        (hi << 32) | lo
    }

    fn fill_bytes(&mut self, dst: &mut [u8]) {
        for chunk in dst.chunks_mut(4) {
            let word = self.next_u32().to_le_bytes();
            chunk.copy_from_slice(&word[..chunk.len()]);
        }
    }
}

impl SeedableRng for PhiloxRng {
    /// The `u64` seed, little-endian.
    type Seed = [u8; 8];

    fn from_seed(seed: Self::Seed) -> Self {
        Self::new(u64::from_le_bytes(seed))
    }

    /// `PhiloxRng::new(state)`: the seed is the key itself (not hashed first as `rand`'s
    /// default does), so `seed_from_u64(s)` matches `Rng::new(s)`.
    fn seed_from_u64(state: u64) -> Self {
        Self::new(state)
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

/// The one deterministic generator of the unit tests: [`PhiloxRng`] through rand's API, with
/// the few shapes of test data they need.
#[cfg(test)]
pub(crate) struct TestRng(PhiloxRng);

#[cfg(test)]
impl TestRng {
    pub fn new(seed: u64) -> Self {
        Self(PhiloxRng::new(seed))
    }

    /// A raw 32-bit word.
    pub fn next_u32(&mut self) -> u32 {
        self.0.next_u32()
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        rand::Rng::random(&mut self.0)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        rand::Rng::random_range(&mut self.0, lo..hi)
    }

    /// Approximately standard normal (sum of 12 uniforms − 6): enough for test noise.
    pub fn normal(&mut self) -> f64 {
        (0..12).map(|_| self.uniform()).sum::<f64>() - 6.0
    }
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
    fn philox_rng_walks_the_host_stream() {
        let seed = 0x0123_4567_89ab_cdef;
        let keyed = Rng::new(seed);
        let mut a = PhiloxRng::seed_from_u64(seed);
        assert_eq!(a, PhiloxRng::from_seed(seed.to_le_bytes()));
        assert_eq!(a, PhiloxRng::new(seed));
        let words: Vec<u32> = (0..12).map(|_| a.next_u32()).collect();
        for b in 0..3 {
            assert_eq!(words[4 * b..4 * b + 4], keyed.block(Stream::Host, 0, 0, b as u32));
        }
        // Deterministic, and the seed matters.
        let mut again = PhiloxRng::seed_from_u64(seed);
        assert_eq!((0..12).map(|_| again.next_u32()).collect::<Vec<_>>(), words);
        assert_ne!(PhiloxRng::seed_from_u64(seed + 1).next_u32(), words[0]);
        // next_u64: two words, low first.
        let mut b = PhiloxRng::new(seed);
        assert_eq!(b.next_u64(), (words[1] as u64) << 32 | words[0] as u64);
        // The block index carries from `block` into `step` and `rollout`.
        let mut c = PhiloxRng::new(seed);
        c.counter = [u32::MAX, u32::MAX, 0];
        c.next_u32();
        assert_eq!(c.buf, keyed.block(Stream::Host, 0, u32::MAX, u32::MAX));
        assert_eq!(c.counter, [0, 0, 1]);
        c.pos = 4;
        c.next_u32();
        assert_eq!(c.buf, keyed.block(Stream::Host, 1, 0, 0));
    }

    #[test]
    fn philox_rng_fill_bytes_matches_next_u32() {
        let mut words = PhiloxRng::new(3);
        let mut bytes = PhiloxRng::new(3);
        let mut buf = [0u8; 23];
        bytes.fill_bytes(&mut buf);
        let expected: Vec<u8> = (0..6).flat_map(|_| words.next_u32().to_le_bytes()).collect();
        assert_eq!(buf[..], expected[..23]);
        // The partial last word was consumed whole: both are at word 6 now.
        assert_eq!(bytes.next_u32(), words.next_u32());
    }

    #[test]
    fn philox_rng_drives_rand_distributions() {
        use rand::Rng as _;
        let mut rng = PhiloxRng::seed_from_u64(11);
        let n = 20_000;
        let (mut sum, mut counts) = (0.0, [0usize; 6]);
        for _ in 0..n {
            let x: f64 = rng.random();
            assert!((0.0..1.0).contains(&x));
            sum += x;
            counts[rng.random_range(0..6)] += 1;
        }
        assert!((sum / n as f64 - 0.5).abs() < 0.01, "mean {}", sum / n as f64);
        assert!(counts.iter().all(|&c| (c as f64 - n as f64 / 6.0).abs() < 0.05 * n as f64), "{counts:?}");
        // random::<f64>() is built from next_u64: the same seed gives the same draws.
        let (mut a, mut b) = (PhiloxRng::seed_from_u64(11), PhiloxRng::seed_from_u64(11));
        assert_eq!(a.random::<f64>(), b.random::<f64>());
        assert_eq!(a.random_range(-1.0..1.0), b.random_range(-1.0..1.0));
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
