// Counter-based random numbers: Philox4x32-10 and Box–Muller, bit-identical (u32 stream) to
// src/rng.rs. 32-bit integer operations only; the 32×32→64 multiply goes through 16-bit halves.
//
// Layout as in src/rng.rs: key = (seed_lo, seed_hi), counter = (block, step, rollout, stream).

const PHILOX_M0: u32 = 0xD2511F53u;
const PHILOX_M1: u32 = 0xCD9E8D57u;
const PHILOX_W0: u32 = 0x9E3779B9u;
const PHILOX_W1: u32 = 0xBB67AE85u;

const STREAM_INITIAL_STATE: u32 = 0u;
const STREAM_CONTROL_NOISE: u32 = 1u;
const STREAM_PLAN_SAMPLE: u32 = 7u;
const STREAM_EXCITATION: u32 = 8u;

// High 32 bits of the 64-bit product a·b (the low half is the wrapping product a * b).
fn mul_hi(a: u32, b: u32) -> u32 {
    let al = a & 0xffffu;
    let ah = a >> 16u;
    let bl = b & 0xffffu;
    let bh = b >> 16u;
    let ll = al * bl;
    let hl = ah * bl;
    let lh = al * bh;
    let hh = ah * bh;
    // At most 0xffff + 0xffff + 0xfffe0001 = 0xffffffff: no overflow.
    let cross = (ll >> 16u) + (hl & 0xffffu) + lh;
    return hh + (hl >> 16u) + (cross >> 16u);
}

fn philox4x32_10(counter: vec4<u32>, key: vec2<u32>) -> vec4<u32> {
    var c = counter;
    var k = key;
    for (var rnd = 0u; rnd < 10u; rnd++) {
        if rnd > 0u {
            k = k + vec2<u32>(PHILOX_W0, PHILOX_W1);
        }
        let hi0 = mul_hi(PHILOX_M0, c.x);
        let lo0 = PHILOX_M0 * c.x;
        let hi1 = mul_hi(PHILOX_M1, c.z);
        let lo1 = PHILOX_M1 * c.z;
        c = vec4<u32>(hi1 ^ c.y ^ k.x, lo1, hi0 ^ c.w ^ k.y, lo0);
    }
    return c;
}

fn rng_block(key: vec2<u32>, stream: u32, rollout: u32, step: u32, block: u32) -> vec4<u32> {
    return philox4x32_10(vec4<u32>(block, step, rollout, stream), key);
}

// Uniform in (0, 1): ((x >> 8) + 0.5) / 2^24 = (2v + 1) / 2^25, rounded to f32 to nearest
// with ties to even exactly as the f64 → f32 cast of src/rng.rs does (done in integers so it
// does not depend on the rounding of the u32 → f32 conversion).
fn uniform_open(x: u32) -> f32 {
    let m = ((x >> 8u) << 1u) | 1u;
    var r = m;
    if m >= 0x1000000u {
        let q = m >> 1u;
        r = (q + (q & 1u)) << 1u;
    }
    return f32(r) * 2.98023223876953125e-8;
}

const TWO_PI: f32 = 6.283185307179586;

// Four standard normals from one block: two Box–Muller pairs, angle in (−π, π).
fn box_muller4(u: vec4<u32>) -> vec4<f32> {
    let r0 = sqrt(-2.0 * log(uniform_open(u.x)));
    let t0 = TWO_PI * (uniform_open(u.y) - 0.5);
    let r1 = sqrt(-2.0 * log(uniform_open(u.z)));
    let t1 = TWO_PI * (uniform_open(u.w) - 0.5);
    return vec4<f32>(r0 * cos(t0), r0 * sin(t0), r1 * cos(t1), r1 * sin(t1));
}

// Standard normal lanes 0..count of (stream, rollout, step), count ≤ 16.
fn rng_normals(key: vec2<u32>, stream: u32, rollout: u32, step: u32, count: u32) -> array<f32, 16> {
    var out: array<f32, 16>;
    for (var b = 0u; b * 4u < count; b++) {
        let z = box_muller4(rng_block(key, stream, rollout, step, b));
        out[4u * b] = z.x;
        out[4u * b + 1u] = z.y;
        out[4u * b + 2u] = z.z;
        out[4u * b + 3u] = z.w;
    }
    return out;
}
