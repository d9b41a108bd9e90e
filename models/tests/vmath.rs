//! KER-013: the vectorizable `exp` and `erf` (`kernels::vmath`) against f64 references.

use aeronav_models::kernels::vmath;

/// Distance in units in the last place of `reference` (as f32) between `y` and `reference`.
fn ulps(y: f32, reference: f64) -> f64 {
    let r = reference as f32;
    let ulp = (f32::from_bits(r.to_bits() + 1) - r) as f64;
    (y as f64 - reference).abs() / ulp
}

/// `n + 1` evenly spaced points from `lo` to `hi` (the callers add a finer grid near 0, where
/// an even grid over the whole range is sparse in ulps).
fn grid(lo: f32, hi: f32, n: usize) -> impl Iterator<Item = f32> {
    (0..=n).map(move |i| lo + (hi - lo) * (i as f32 / n as f32))
}

#[test]
fn ker_013_exp_within_2_ulp_and_edges() {
    let mut worst = 0.0f64;
    let mut at = 0.0f32;
    for x in grid(-87.0, 88.0, 2_000_000).chain(grid(-1.0, 1.0, 200_000)) {
        let u = ulps(vmath::exp(x), libm::exp(f64::from(x)));
        if u > worst {
            worst = u;
            at = x;
        }
    }
    println!("exp: worst {worst:.3} ulp at {at}");
    assert!(worst <= 2.0, "exp: {worst} ulp at {at}");
    assert_eq!(vmath::exp(0.0), 1.0);
    assert_eq!(vmath::exp(f32::NEG_INFINITY), 0.0);
    assert_eq!(vmath::exp(-100.0), 0.0);
    assert_eq!(vmath::exp(f32::INFINITY), f32::INFINITY);
    assert_eq!(vmath::exp(89.0), f32::INFINITY);
    assert!(vmath::exp(88.3).is_finite());
    assert!(vmath::exp(f32::NAN).is_nan());
}

#[test]
fn ker_013_erf_within_5e_7_and_edges() {
    let mut worst = 0.0f64;
    let mut at = 0.0f32;
    for x in grid(-6.0, 6.0, 2_000_000).chain(grid(-1e-3, 1e-3, 20_000)) {
        let e = (f64::from(vmath::erf(x)) - libm::erf(f64::from(x))).abs();
        if e > worst {
            worst = e;
            at = x;
        }
        assert_eq!(vmath::erf(-x), -vmath::erf(x), "odd at {x}");
    }
    println!("erf: worst {worst:e} absolute at {at}");
    assert!(worst <= 5e-7, "erf: {worst:e} at {at}");
    assert_eq!(vmath::erf(0.0), 0.0);
    assert_eq!(vmath::erf(f32::INFINITY), 1.0);
    assert_eq!(vmath::erf(f32::NEG_INFINITY), -1.0);
    assert!(vmath::erf(f32::NAN).is_nan());
}
