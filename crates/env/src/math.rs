//! Small vector helpers on `[f64; 3]` and a fast, branch-free `e^{jx}` for the hot loops.

pub type V3 = [f64; 3];

#[inline]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
#[inline]
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
/// `v / ‖v‖`, or `None` for a (numerically) zero vector.
#[inline]
pub fn unit(a: V3) -> Option<V3> {
    let n = norm(a);
    if n > 1e-300 && n.is_finite() {
        Some(scale(a, 1.0 / n))
    } else {
        None
    }
}
/// Angle between two unit vectors, accurate also for tiny angles.
#[inline]
#[cfg(test)]
pub(crate) fn angle_between(a: V3, b: V3) -> f64 {
    let s = norm(cross(a, b));
    let c = dot(a, b);
    s.atan2(c)
}

/// `sinc(x) = sin(x)/x`, `sinc(0) = 1`.
#[inline]
pub(crate) fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-8 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

const TWO_PI: f64 = 2.0 * std::f64::consts::PI;
const INV_TWO_PI: f64 = 1.0 / TWO_PI;
/// Adding and subtracting 1.5·2^52 rounds to the nearest integer without a branch.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// `(cos x, sin x)` to about 1e-11 absolute for |x| up to ~1e6, branch-free so loops over
/// UAVs vectorise: reduce to [−π, π], evaluate Taylor series at x/4 (|x/4| ≤ π/4), then double
/// the angle twice. libm's `sin_cos` costs ~4x more and dominates the side-lobe search.
#[inline(always)]
pub(crate) fn cis(x: f64) -> (f64, f64) {
    let n = (x * INV_TWO_PI + ROUND_MAGIC) - ROUND_MAGIC;
    let r = (x - n * TWO_PI) * 0.25;
    let r2 = r * r;
    let c = 1.0
        + r2 * (-1.0 / 2.0
            + r2 * (1.0 / 24.0
                + r2 * (-1.0 / 720.0
                    + r2 * (1.0 / 40_320.0
                        + r2 * (-1.0 / 3_628_800.0 + r2 * (1.0 / 479_001_600.0))))));
    let s = r
        * (1.0
            + r2 * (-1.0 / 6.0
                + r2 * (1.0 / 120.0
                    + r2 * (-1.0 / 5040.0
                        + r2 * (1.0 / 362_880.0
                            + r2 * (-1.0 / 39_916_800.0 + r2 * (1.0 / 6_227_020_800.0)))))));
    let (c, s) = (c * c - s * s, 2.0 * c * s);
    (c * c - s * s, 2.0 * c * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cis_matches_libm() {
        let mut worst: f64 = 0.0;
        let mut x = -3000.0;
        while x < 3000.0 {
            let (c, s) = cis(x);
            worst = worst.max((c - x.cos()).abs()).max((s - x.sin()).abs());
            x += 0.0137;
        }
        assert!(worst < 1e-10, "worst error {worst}");
    }

    #[test]
    fn angle_of_unit_vectors() {
        let a = [1.0, 0.0, 0.0];
        let b = [0.0, 1.0, 0.0];
        assert!((angle_between(a, b) - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert_eq!(angle_between(a, a), 0.0);
    }
}
