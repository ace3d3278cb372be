//! Exact (Clopper–Pearson) binomial confidence intervals, for the Monte
//! Carlo's rates (issue 25): k events in n trials, the interval of rates p
//! that would not make k a surprise at either end.
//!
//! With α = 1 − confidence, the bounds are quantiles of beta
//! distributions: lower = B⁻¹(α/2; k, n − k + 1) (0 when k = 0), upper =
//! B⁻¹(1 − α/2; k + 1, n − k) (1 when k = n). The regularized incomplete
//! beta function I_x(a, b) is evaluated by its continued fraction (Lentz's
//! method, from the side where it converges, the other by symmetry) and
//! inverted by bisection on [0, 1], which cannot fail to converge and ends
//! at the resolution of an f64.

use serde::Serialize;

/// A rate and its interval: k of n, k/n, and [lower, upper].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rate {
    pub k: u64,
    pub n: u64,
    pub rate: f64,
    pub lower: f64,
    pub upper: f64,
}

impl Rate {
    /// k of n with its Clopper–Pearson interval at `confidence` (e.g. 0.95).
    pub fn clopper_pearson(k: u64, n: u64, confidence: f64) -> Self {
        let (lower, upper) = clopper_pearson(k, n, confidence);
        Self { k, n, rate: if n == 0 { f64::NAN } else { k as f64 / n as f64 }, lower, upper }
    }
}

/// The Clopper–Pearson interval of k events in n trials at `confidence`
/// (0 < confidence < 1). NaN bounds when n = 0 or k > n.
pub fn clopper_pearson(k: u64, n: u64, confidence: f64) -> (f64, f64) {
    if n == 0 || k > n || !(confidence > 0.0 && confidence < 1.0) {
        return (f64::NAN, f64::NAN);
    }
    let alpha = 1.0 - confidence;
    let (kf, nf) = (k as f64, n as f64);
    let lower = if k == 0 { 0.0 } else { beta_quantile(alpha / 2.0, kf, nf - kf + 1.0) };
    let upper = if k == n { 1.0 } else { beta_quantile(1.0 - alpha / 2.0, kf + 1.0, nf - kf) };
    (lower, upper)
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms: ~1e-15 relative).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // reflection: Γ(x)Γ(1 − x) = π / sin(πx)
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// ln Γ(b + a) − ln Γ(b), a, b > 0: for b ≥ 30 from Stirling's series
/// with the large terms cancelled by hand ((b − ½)·ln(1 + a/b) + a·ln(a + b)
/// − a), so that 10⁷ trials lose no digits to lnΓ(10⁷) ≈ 1.5×10⁸.
pub fn ln_gamma_ratio(a: f64, b: f64) -> f64 {
    if b < 30.0 {
        return ln_gamma(b + a) - ln_gamma(b);
    }
    // the series' tail: 1/(12x) − 1/(360x³) + 1/(1260x⁵) − 1/(1680x⁷)
    let tail = |x: f64| {
        let r = 1.0 / (x * x);
        (1.0 / 12.0 - r * (1.0 / 360.0 - r * (1.0 / 1260.0 - r / 1680.0))) / x
    };
    (b - 0.5) * (a / b).ln_1p() + a * (a + b).ln() - a + (tail(a + b) - tail(b))
}

/// The regularized incomplete beta function I_x(a, b), a, b > 0.
pub fn incomplete_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let (small, big) = if a < b { (a, b) } else { (b, a) };
    let ln_front = ln_gamma_ratio(small, big) - ln_gamma(small) + a * x.ln() + b * (-x).ln_1p();
    let front = ln_front.exp();
    // the continued fraction converges fast for x < (a + 1)/(a + b + 2)
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_fraction(x, a, b) / a
    } else {
        1.0 - front * beta_fraction(1.0 - x, b, a) / b
    }
}

/// The continued fraction of I_x(a, b) (modified Lentz).
fn beta_fraction(x: f64, a: f64, b: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let away = |v: f64| if v.abs() < TINY { TINY } else { v };
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 / away(1.0 - qab * x / qap);
    let mut h = d;
    // one term of the fraction: the factor it multiplies h by
    let term = |aa: f64, c: &mut f64, d: &mut f64| {
        *d = 1.0 / away(1.0 + aa * *d);
        *c = away(1.0 + aa / *c);
        *d * *c
    };
    // O(√max(a, b)) terms; 10⁷ trials need a few thousand
    for m in 1..=200_000 {
        let m = m as f64;
        let m2 = 2.0 * m;
        h *= term(m * (b - m) * x / ((qam + m2) * (a + m2)), &mut c, &mut d);
        let del = term(-(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)), &mut c, &mut d);
        h *= del;
        if (del - 1.0).abs() < 1e-16 {
            break;
        }
    }
    h
}

/// The p-quantile of Beta(a, b): the x with I_x(a, b) = p (bisection: I is
/// increasing in x; ends when the bracket is one f64 apart).
pub fn beta_quantile(p: f64, a: f64, b: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..1100 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if incomplete_beta(mid, a, b) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(f64::MIN_POSITIVE)
    }

    /// P(X ≥ k) for X ~ Binomial(n, p), summed term by term: the definition
    /// of the bounds, independent of the beta function.
    fn binomial_tail(k: u64, n: u64, p: f64) -> f64 {
        let mut ln_c = 0.0; // ln C(n, 0)
        let mut total = 0.0;
        for i in 0..=n {
            if i > 0 {
                ln_c += ((n - i + 1) as f64).ln() - (i as f64).ln();
            }
            if i >= k {
                total += (ln_c + i as f64 * p.ln() + (n - i) as f64 * (1.0 - p).ln()).exp();
            }
        }
        total
    }

    #[test]
    fn ln_gamma_matches_factorials() {
        let mut f = 1.0f64;
        for n in 1..30u32 {
            f *= n as f64;
            assert!(close(ln_gamma(n as f64 + 1.0), f.ln(), 1e-13), "{n}");
        }
        assert!(close(ln_gamma(0.5), std::f64::consts::PI.sqrt().ln(), 1e-13));
        // the ratio: Γ(b + 1)/Γ(b) = b, Γ(b + 3)/Γ(b) = b(b + 1)(b + 2)
        for b in [30.0, 47.5, 1e4, 3e5, 1e7, 1e12] {
            assert!(close(ln_gamma_ratio(1.0, b), f64::ln(b), 1e-14), "{b}");
            assert!(close(ln_gamma_ratio(3.0, b), (b * (b + 1.0) * (b + 2.0)).ln(), 1e-14), "{b}");
        }
        assert!(close(ln_gamma_ratio(2.5, 4.0), ln_gamma(6.5) - ln_gamma(4.0), 1e-14));
        assert!(close(ln_gamma_ratio(30.0, 20.0), ln_gamma(50.0) - ln_gamma(20.0), 1e-13));
    }

    /// No failure in n: the upper bound is 1 − (α/2)^(1/n) in closed form
    /// (≈ 3.69/n; the "3×10⁵ flights for below 10⁻⁵" is its
    /// one-sided cousin, 3.0/n); all successes mirror it.
    #[test]
    fn zero_events_have_the_closed_form_bound() {
        for n in [10u64, 1000, 300_000, 10_000_000] {
            let (lo, hi) = clopper_pearson(0, n, 0.95);
            let exact = -(0.025f64.ln() / n as f64).exp_m1();
            assert_eq!(lo, 0.0);
            assert!(close(hi, exact, 1e-9), "{n}: {hi} vs {exact}");
            let (lo, hi) = clopper_pearson(n, n, 0.95);
            assert!(close(lo, 1.0 - exact, 1e-12) && hi == 1.0, "{n}: {lo}");
        }
        let (_, hi) = clopper_pearson(0, 300_000, 0.95);
        assert!((hi - 1.2297e-5).abs() < 1e-9, "{hi}");
    }

    /// Each bound makes the count exactly a 2.5 % surprise: P(X ≥ k | lower)
    /// = P(X ≤ k | upper) = 0.025, summed from the binomial directly.
    #[test]
    fn the_bounds_are_the_binomial_tails() {
        for (k, n) in [(1u64, 10u64), (5, 10), (3, 50), (28, 1000), (997, 1000), (9972, 10_000)] {
            let (lo, hi) = clopper_pearson(k, n, 0.95);
            assert!(lo < k as f64 / n as f64 && hi > k as f64 / n as f64);
            let at_lo = binomial_tail(k, n, lo);
            let at_hi = 1.0 - binomial_tail(k + 1, n, hi);
            assert!(close(at_lo, 0.025, 1e-7), "{k}/{n}: P(X ≥ k | {lo}) = {at_lo}");
            assert!(close(at_hi, 0.025, 1e-7), "{k}/{n}: P(X ≤ k | {hi}) = {at_hi}");
        }
    }

    /// Textbook values (e.g. Clopper & Pearson's own charts, any table of
    /// exact intervals): 5 of 10 → [0.1871, 0.8129], 0 of 10 → [0, 0.3085];
    /// and a rate near 10⁻⁵ from 10⁷ flights has an interval of ±20 %.
    #[test]
    fn known_intervals() {
        let (lo, hi) = clopper_pearson(5, 10, 0.95);
        assert!((lo - 0.187_086).abs() < 1e-6 && (hi - 0.812_914).abs() < 1e-6, "{lo} {hi}");
        let (_, hi) = clopper_pearson(0, 10, 0.95);
        assert!((hi - 0.308_5).abs() < 1e-4, "{hi}");
        let r = Rate::clopper_pearson(100, 10_000_000, 0.95);
        assert!(r.lower > 0.8e-5 && r.lower < 0.85e-5 && r.upper > 1.2e-5 && r.upper < 1.23e-5, "{r:?}");
        // the interval of the complement is the complement of the interval
        let (a, b) = clopper_pearson(28, 10_000, 0.95);
        let (c, d) = clopper_pearson(9972, 10_000, 0.95);
        assert!(close(1.0 - b, c, 1e-9) && close(1.0 - a, d, 1e-9), "{a} {b} {c} {d}");
        assert!(clopper_pearson(0, 0, 0.95).0.is_nan());
    }
}
