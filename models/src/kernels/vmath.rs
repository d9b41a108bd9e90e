//! `exp` and `erf` for f32 that the compiler can vectorize: straight-line arithmetic with no
//! call and no table, whose only conditionals (clamps, `exp`'s edge cases) become selects, so
//! a loop over a slice of them becomes SIMD code (libm's `expf`
//! and `erff` are calls, one element at a time: 5–9 % of a learned method's SIL episode went to
//! them). Plain multiply and add, never `mul_add`: without the `fma` target feature that is a
//! libm call, and with it another rounding; these give the same bits on every x86-64 build.
//!
//! Accuracy (KER-013, against libm's f64 functions over dense grids): [`exp`] within 2 ulp on
//! [-87, 88] (measured 0.97); [`erf`] within 5e-7 absolute (measured 4.2e-7, near |x| = 3.3,
//! where libm's erff is within 6e-8). Both propagate NaN.

/// Largest argument whose exponential is finite in f32 (ln(f32::MAX) rounded down).
const EXP_HI: f32 = 88.376_26;
/// Below this the result is flushed to 0 (e^-87.3 is the smallest normal f32).
const EXP_LO: f32 = -87.336_55;
/// 1.5 · 2²³: adding it rounds an f32 of magnitude < 2²² to the nearest integer (ties to even)
/// and leaves that integer in the low mantissa bits.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// e^x. Cody–Waite reduction x = n·ln2 + r, |r| ≤ ln2/2 (ln2 in two parts so n·ln2_hi is
/// exact), Cephes' degree-6 polynomial for e^r, and 2ⁿ built in the exponent bits. Below
/// `EXP_LO` it returns 0 (no subnormals), above `EXP_HI` +∞.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 in two parts: 355/512 = 0.693359375 has 9 significant bits, so n · LN2_HI is exact.
    const LN2_HI: f32 = 355.0 / 512.0;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let xc = x.clamp(EXP_LO, EXP_HI);
    let t = xc * LOG2E + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    // The integer n sits in t's low mantissa bits (|n| ≤ 128 < 2²²).
    let ni = (t.to_bits() as i32).wrapping_sub(ROUND_MAGIC.to_bits() as i32);
    let r = xc - n * LN2_HI - n * LN2_LO;
    let r2 = r * r;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 0.166_666_65;
    p = p * r + 0.5;
    let er = p * r2 + r + 1.0;
    // 2ⁿ in two factors, so that n = 128 (x just below EXP_HI) does not overflow the exponent.
    let half = ni >> 1;
    let s1 = f32::from_bits(((half + 127) as u32) << 23);
    let s2 = f32::from_bits(((ni - half + 127) as u32) << 23);
    let y = er * s1 * s2;
    // NaN in, NaN out (clamp keeps NaN, but the bit tricks above would not); below the range, 0.
    if x.is_nan() {
        x
    } else if x < EXP_LO {
        0.0
    } else if x > EXP_HI {
        f32::INFINITY
    } else {
        y
    }
}

/// erf(x): the odd/even rational approximation Eigen and XLA use for f32 (numerator of degree
/// 13, denominator 8 in x), on x clamped to [-4, 4], where erf is ±1 to f32 precision.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    // Coefficients of x, x³, …, x¹³ (numerator) and 1, x², …, x⁸ (denominator), as published.
    const ALPHA: [f32; 7] = [
        -1.609_603_332_624_15e-2_f64 as f32,
        -2.954_599_808_540_25e-3_f64 as f32,
        -7.349_906_303_268_55e-4_f64 as f32,
        -5.692_506_394_623_46e-5_f64 as f32,
        -2.101_024_020_825_08e-6_f64 as f32,
        2.770_681_424_959_02e-8_f64 as f32,
        -2.726_142_258_013_06e-10_f64 as f32,
    ];
    const BETA: [f32; 5] = [
        -1.426_473_905_141_89e-2_f64 as f32,
        -7.373_329_167_204_68e-3_f64 as f32,
        -1.682_826_974_382_03e-3_f64 as f32,
        -2.133_740_552_789_05e-4_f64 as f32,
        -1.456_607_184_649_96e-5_f64 as f32,
    ];
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let mut p = ALPHA[6];
    for a in ALPHA[..6].iter().rev() {
        p = p * x2 + a;
    }
    let mut q = BETA[4];
    for b in BETA[..4].iter().rev() {
        q = q * x2 + b;
    }
    x * p / q
}

/// Softmax of one row in place, max-shifted: `e^(x − max) / Σ`. The exponentials are one
/// vectorized pass; the sum then runs left to right, so the bits do not depend on the SIMD width.
#[inline(always)]
pub fn softmax_row(row: &mut [f32]) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    row.iter_mut().for_each(|v| *v = exp(*v - max));
    let sum: f32 = row.iter().fold(0.0, |s, &v| s + v);
    let inv = 1.0 / sum;
    row.iter_mut().for_each(|v| *v *= inv);
}
