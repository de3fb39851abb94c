//! Mean and 95% confidence interval (Student's t) of a small sample.

/// Two-sided 97.5% quantiles of Student's t for 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// `(mean, half-width of the 95% CI)`; the half-width is 0 for fewer than 2 values.
pub fn mean_ci(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, t975(n - 1) * (var / n as f64).sqrt())
}

/// The two-sided 97.5% quantile of Student's t with `df` degrees of
/// freedom: the table up to 30, then the Cornish-Fisher expansion around
/// the normal quantile (within 1e-4 of the exact value from 31 on: 2.0227
/// at 39, 2.0086 at 50, 1.9840 at 100).
fn t975(df: usize) -> f64 {
    if let Some(&t) = T975.get(df.wrapping_sub(1)) {
        return t;
    }
    let (z, v): (f64, f64) = (1.959_964, df as f64);
    let (z3, z5, z7) = (z * z * z, z.powi(5), z.powi(7));
    z + (z3 + z) / (4.0 * v)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * v * v)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * v * v * v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_sample() {
        let (m, h) = mean_ci(&[1.0, 2.0, 3.0, 4.0]);
        assert!((m - 2.5).abs() < 1e-12);
        // s = 1.2910, s/sqrt(4) = 0.6455, t(3) = 3.182
        assert!((h - 3.182 * 0.645_497).abs() < 1e-3, "{h}");
        assert_eq!(mean_ci(&[7.0]), (7.0, 0.0));
    }

    #[test]
    fn the_quantile_past_the_table_is_students_not_the_normal() {
        for (df, exact) in [
            (30, 2.0423),
            (31, 2.0395),
            (39, 2.0227),
            (50, 2.0086),
            (100, 1.9840),
        ] {
            assert!((t975(df) - exact).abs() < 5e-4, "t975({df}) = {}", t975(df));
        }
        assert!(t975(100_000) > 1.95996 && t975(100_000) < 1.9601);
    }
}
