//! Small statistics for learning curves: trailing moving averages, the "episodes to stable"
//! criterion, and mean ± spread across seeds.

/// Defaults of the stability criterion (see [`episodes_to_stable`]).
pub const STABLE_TOLERANCE: f64 = 0.05;
/// Moving-average window as a fraction of the run length (at least one episode).
pub const SMOOTHING_FRACTION: f64 = 0.05;

/// The moving-average window for a run of `len` episodes.
pub fn smoothing_window(len: usize) -> usize {
    ((len as f64 * SMOOTHING_FRACTION).round() as usize).max(1)
}

/// Trailing moving average: `out[i]` is the mean of `xs[i+1-w ..= i]` (fewer at the start).
pub fn moving_average(xs: &[f64], window: usize) -> Vec<f64> {
    let w = window.max(1);
    let mut out = Vec::with_capacity(xs.len());
    let mut sum = 0.0;
    for (i, &x) in xs.iter().enumerate() {
        sum += x;
        if i >= w {
            sum -= xs[i - w];
        }
        out.push(sum / (i + 1).min(w) as f64);
    }
    out
}

/// "Stable": the first episode index after which the moving average never again leaves a band
/// of ± `tolerance` × (its range over the whole run) around its final value.
///
/// Why the range and not the final value itself (the issue's example "within 5 % of its final
/// value"): episode rewards here are differences of terms and cross zero, so a tolerance
/// relative to the final value is meaningless near zero and flips with the sign. The range
/// makes the criterion scale- and sign-free; a flat curve (range 0) is stable from the start.
pub fn episodes_to_stable(smoothed: &[f64], tolerance: f64) -> Option<usize> {
    let last = *smoothed.last()?;
    let (lo, hi) = smoothed
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
    let band = tolerance * (hi - lo);
    let last_outside = smoothed.iter().rposition(|&x| (x - last).abs() > band);
    Some(last_outside.map_or(0, |i| i + 1))
}

/// Mean and spread (population standard deviation) of equally long series, index by index.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl Band {
    /// Series of different lengths are cut to the shortest (a seed that finished early).
    pub fn across(series: &[Vec<f64>]) -> Band {
        let len = series.iter().map(Vec::len).min().unwrap_or(0);
        let mut mean = Vec::with_capacity(len);
        let mut std = Vec::with_capacity(len);
        for i in 0..len {
            let (m, s) = mean_std(series.iter().map(|s| s[i]));
            mean.push(m);
            std.push(s);
        }
        Band { mean, std }
    }
    pub fn lower(&self) -> Vec<f64> {
        self.mean
            .iter()
            .zip(&self.std)
            .map(|(m, s)| m - s)
            .collect()
    }
    pub fn upper(&self) -> Vec<f64> {
        self.mean
            .iter()
            .zip(&self.std)
            .map(|(m, s)| m + s)
            .collect()
    }

    /// How much the mean curve still moves over its last `fraction` of episodes (its range
    /// there) against the seed spread there (the mean std): a curve has flattened within the
    /// budget when the first is at most the second. (NaN, NaN) for an empty band.
    pub fn tail_drift(&self, fraction: f64) -> (f64, f64) {
        let len = self.mean.len();
        let tail_len = ((len as f64 * fraction).ceil() as usize).max(1).min(len);
        let start = len - tail_len;
        let tail = &self.mean[start..];
        if tail.is_empty() {
            return (f64::NAN, f64::NAN);
        }
        let (lo, hi) = tail
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
                (lo.min(x), hi.max(x))
            });
        (hi - lo, mean_std(self.std[start..].iter().copied()).0)
    }
}

/// Mean and population standard deviation; (NaN, NaN) for no values.
pub fn mean_std(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = values.clone().count();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.clone().sum::<f64>() / n as f64;
    let var = values.map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_is_trailing() {
        let ma = moving_average(&[1.0, 3.0, 5.0, 7.0], 2);
        assert_eq!(ma, vec![1.0, 2.0, 4.0, 6.0]);
        assert_eq!(moving_average(&[2.0, 4.0], 0), vec![2.0, 4.0]);
    }

    #[test]
    fn stable_is_first_index_after_the_last_excursion() {
        // Rises from 0 to 10, settles: band = 0.5 around 10.
        let curve = [0.0, 5.0, 9.0, 9.6, 10.2, 9.8, 10.0];
        assert_eq!(episodes_to_stable(&curve, 0.05), Some(3));
        assert_eq!(episodes_to_stable(&[1.0, 1.0, 1.0], 0.05), Some(0));
        assert_eq!(episodes_to_stable(&[], 0.05), None);
        // Negative rewards work the same way.
        let neg: Vec<f64> = curve.iter().map(|x| -x - 100.0).collect();
        assert_eq!(episodes_to_stable(&neg, 0.05), Some(3));
    }

    #[test]
    fn band_is_mean_and_population_std_cut_to_shortest() {
        let b = Band::across(&[vec![1.0, 2.0, 9.0], vec![3.0, 4.0]]);
        assert_eq!(b.mean, vec![2.0, 3.0]);
        assert_eq!(b.std, vec![1.0, 1.0]);
        assert_eq!(b.lower(), vec![1.0, 2.0]);
        assert_eq!(b.upper(), vec![3.0, 4.0]);
    }

    #[test]
    fn tail_drift_is_the_mean_curves_range_and_the_mean_spread_of_the_tail() {
        let b = Band {
            mean: vec![0.0, 0.0, 0.0, 1.0, 1.5],
            std: vec![9.0, 9.0, 9.0, 0.5, 1.5],
        };
        assert_eq!(b.tail_drift(0.4), (0.5, 1.0));
        assert_eq!(b.tail_drift(0.0).0, 0.0, "at least the last episode");
        let empty = Band::across(&[]);
        assert!(empty.tail_drift(0.2).0.is_nan());
    }
}
