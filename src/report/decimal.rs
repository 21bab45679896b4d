//! `f64` to text exactly as `std`'s `Display` writes it (`format!("{v}")`: the shortest
//! digits that read back as `v`, never an exponent), about three times as fast: the digits
//! come from `zmij` (already built for `serde_json`), and only their layout is done here.
//! `rollouts.csv` is a million numbers by default; formatting them fell from 8 % to 3 % of
//! the default `batch-eval`'s CPU samples (`perf`).
//!
//! The two agree on the digits except in a tie: when `v` lies exactly halfway between the
//! two nearest shortest decimals, `zmij` takes the even last digit and `std` the one away
//! from zero (`681783623582237.25` prints as `…237.2` and `…237.3`). A tie needs the exact
//! decimal value of `v` to have at most 18 significant digits. `v = m·2⁻ᵏ` (`m` odd) has
//! `m·5ᵏ`'s digits, none of them trailing zeros, so every `v` with `m·5ᵏ ≥ 10¹⁸·⁵` goes
//! to `zmij`; the rest (integers, short binary fractions such as `0.25`: rare in the
//! rollouts) to `std`.

use std::fmt::Write as _;

/// Appends `v` to `out` as `write!(out, "{v}")` would (tested bit for bit against it).
pub fn push_f64(out: &mut String, v: f64) {
    if !v.is_finite() || may_tie(v) {
        // "NaN", "inf", "-inf" (diverged rows) and possible ties: std's own path.
        let _ = write!(out, "{v}");
        return;
    }
    let mut buffer = zmij::Buffer::new();
    let text = buffer.format_finite(v);
    if !text.as_bytes().contains(&b'e') {
        // `DDD.DDD`, `0.00DDD` as std writes them, or `DDD.0`, which std writes `DDD`.
        out.push_str(text.strip_suffix(".0").unwrap_or(text));
        return;
    }
    let text = match text.strip_prefix('-') {
        Some(rest) => {
            out.push('-');
            rest
        }
        None => text,
    };
    // `D.DDDe±X` (below 1e-5 or from 1e16 on): the same digits, laid out without exponent.
    let (mantissa, exponent) = match text.split_once('e') {
        // Cannot fail: zmij writes a decimal exponent.
        Some((m, e)) => (m, e.parse::<i32>().expect("zmij exponent")),
        None => (text, 0),
    };
    let (int, frac) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    // value = 0.{digits} × 10^point
    let mut digits = [0u8; 40];
    let mut len = 0;
    for &b in int.as_bytes().iter().chain(frac.as_bytes()) {
        digits[len] = b;
        len += 1;
    }
    let mut point = int.len() as i32 + exponent;
    let lead = digits[..len].iter().take_while(|&&b| b == b'0').count();
    if lead == len {
        out.push('0');
        return;
    }
    let mut digits = &digits[lead..len];
    point -= lead as i32;
    while let Some((&b'0', rest)) = digits.split_last() {
        digits = rest;
    }
    // Cannot fail: ASCII digits.
    let digits = std::str::from_utf8(digits).expect("ASCII digits");
    let n = digits.len() as i32;
    if point <= 0 {
        out.push_str("0.");
        (0..-point).for_each(|_| out.push('0'));
        out.push_str(digits);
    } else if point >= n {
        out.push_str(digits);
        (0..point - n).for_each(|_| out.push('0'));
    } else {
        out.push_str(&digits[..point as usize]);
        out.push('.');
        out.push_str(&digits[point as usize..]);
    }
}

/// Whether the exact decimal value of a finite `v` may have 18 or fewer significant
/// digits (see the module doc), with half a digit of margin for the logarithms.
fn may_tie(v: f64) -> bool {
    let bits = v.to_bits();
    let (biased, fraction) = ((bits >> 52) & 0x7ff, bits & ((1 << 52) - 1));
    // v = significand · 2^exponent, subnormals included.
    let (significand, exponent) =
        if biased == 0 { (fraction, -1074) } else { (fraction | (1 << 52), biased as i64 - 1075) };
    if significand == 0 {
        return true;
    }
    let zeros = significand.trailing_zeros();
    let (m, e) = (significand >> zeros, exponent + i64::from(zeros));
    e >= 0 || (m as f64).log10() + (-e) as f64 * (1.0 - std::f64::consts::LOG10_2) < 18.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::TestRng;

    fn check(v: f64) {
        let mut got = String::new();
        push_f64(&mut got, v);
        assert_eq!(got, format!("{v}"), "bits {:#018x}", v.to_bits());
    }

    #[test]
    fn equals_display_on_special_values() {
        for v in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            0.5,
            10.0,
            100.0,
            123456789.0,
            1e15,
            1e16,
            1e21,
            1e22,
            1.5e300,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            f64::EPSILON,
            5e-324,
            -5e-324,
            1e-5,
            1e-6,
            1e-7,
            0.000123,
            2.0f64.powi(53),
            2.0f64.powi(53) + 2.0,
            // A tie: std prints …237.3, zmij …237.2.
            f64::from_bits(0x430360a0f59410ea),
            0.25,
            -1.375,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            check(v);
        }
    }

    /// The fast path is the common one: rollout values are never short binary fractions.
    #[test]
    fn rollout_values_do_not_take_the_slow_path() {
        let mut rng = TestRng::new(3);
        let slow = (0..100_000).filter(|_| may_tie(rng.range(-20.0, 20.0))).count();
        assert_eq!(slow, 0);
        assert!(may_tie(f64::from_bits(0x430360a0f59410ea)) && may_tie(0.25) && may_tie(3.0));
    }

    /// Random bit patterns (every exponent) and values of the sizes a CSV holds.
    #[test]
    fn equals_display_on_random_values() {
        let mut rng = TestRng::new(7);
        for _ in 0..1_000_000 {
            let bits = ((rng.uniform() * 4294967296.0) as u64) << 32 | (rng.uniform() * 4294967296.0) as u64;
            check(f64::from_bits(bits));
            check(rng.range(-20.0, 20.0));
            check(rng.range(-1.0, 1.0) * 10f64.powi((rng.uniform() * 40.0) as i32 - 20));
            check((rng.range(0.0, 3.0) * 100.0).round() / 100.0);
        }
    }
}
