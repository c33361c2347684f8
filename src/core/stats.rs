//! Chi-square tests of the adjustment (DESIGN.md section 6).

use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Significance level of the global test (two-sided).
pub const GLOBAL_TEST_ALPHA: f64 = 0.05;
/// Significance level of the innovation test of an arriving traverse.
pub const INNOVATION_ALPHA: f64 = 0.01;
/// Critical value of the w-test (Baarda data snooping, alpha 0.001 two-sided).
pub const W_CRITICAL: f64 = 3.29;
/// Redundancy number below which an observation is uncontrolled and has no w.
pub const MIN_REDUNDANCY: f64 = 1e-6;
/// Non-centrality of Baarda's minimal detectable bias (DESIGN.md section 9):
/// the w-test at alpha_0 = 0.001 two-sided (its 3.29) with power 0.80,
/// 3.29 + 0.84 = 4.13.
pub const MDB_DELTA_0: f64 = 4.13;

/// Minimal detectable bias of an uncorrelated observation of sigma `sigma`
/// and redundancy number `r` (DESIGN.md section 9): `delta_0 sigma /
/// sqrt(r)`, in the unit of `sigma`; `None` when the observation is
/// uncontrolled (r below [`MIN_REDUNDANCY`]): no bias of it can be detected.
///
/// ```
/// use isnet::core::stats::minimal_detectable_bias;
/// // Half the observation checked by the others: the MDB is 4.13 sqrt(2) sigma.
/// let mdb = minimal_detectable_bias(0.5, 2.0).unwrap();
/// assert!((mdb - 4.13 * 2.0 * 2f64.sqrt()).abs() < 1e-12);
/// assert_eq!(minimal_detectable_bias(1e-9, 2.0), None);
/// ```
pub fn minimal_detectable_bias(r: f64, sigma: f64) -> Option<f64> {
    (r >= MIN_REDUNDANCY).then(|| MDB_DELTA_0 * sigma / r.sqrt())
}

/// Minimal detectable bias of an observation with correlated neighbours
/// (DESIGN.md section 9): `delta_0 / sqrt((P Q_vv P)_ii)`, in the unit of the
/// observation when `pqvvp` is in its inverse square; `None` when it is
/// uncontrolled (redundancy `r` below [`MIN_REDUNDANCY`]). For a diagonal
/// P it is [`minimal_detectable_bias`]: `(P Q_vv P)_ii = r / sigma^2`.
///
/// ```
/// use isnet::core::stats::{minimal_detectable_bias, minimal_detectable_bias_correlated};
/// let (r, sigma) = (0.3, 1.5);
/// let diagonal = minimal_detectable_bias(r, sigma).unwrap();
/// let general = minimal_detectable_bias_correlated(r, r / (sigma * sigma)).unwrap();
/// assert!((diagonal - general).abs() < 1e-12 * diagonal);
/// ```
pub fn minimal_detectable_bias_correlated(r: f64, pqvvp: f64) -> Option<f64> {
    (r >= MIN_REDUNDANCY && pqvvp > 0.0).then(|| MDB_DELTA_0 / pqvvp.sqrt())
}

/// Upper-tail probability P(chi2_dof > value); 1 for dof 0.
///
/// ```
/// // The median of chi-square with 2 dof is 2 ln 2.
/// let p = isnet::core::stats::chi_square_sf(2.0 * 2f64.ln(), 2);
/// assert!((p - 0.5).abs() < 1e-12);
/// ```
pub fn chi_square_sf(value: f64, dof: usize) -> f64 {
    if dof == 0 {
        return 1.0;
    }
    let d = ChiSquared::new(dof as f64).expect("positive dof");
    d.sf(value.max(0.0))
}

/// Quantile of chi-square with `dof` degrees of freedom.
///
/// ```
/// let q = isnet::core::stats::chi_square_quantile(0.95, 2);
/// assert!((q - (-2.0 * 0.05f64.ln())).abs() < 1e-9);
/// ```
pub fn chi_square_quantile(p: f64, dof: usize) -> f64 {
    if dof == 0 {
        return 0.0;
    }
    ChiSquared::new(dof as f64)
        .expect("positive dof")
        .inverse_cdf(p)
}

/// The global test of v'Pv against chi-square with dof degrees of freedom.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GlobalTest {
    /// Significance level, two-sided.
    pub alpha: f64,
    /// Lower critical value of v'Pv; null without redundancy.
    pub lower: Option<f64>,
    /// Upper critical value of v'Pv; null without redundancy.
    pub upper: Option<f64>,
    /// Whether v'Pv lies between them (true without redundancy).
    pub passed: bool,
}

impl GlobalTest {
    /// Tests `vtpv` with `dof` degrees of freedom at [`GLOBAL_TEST_ALPHA`].
    ///
    /// ```
    /// let t = isnet::core::stats::GlobalTest::new(100.0, 100);
    /// assert!(t.passed);
    /// assert!((t.lower.unwrap() - 74.22).abs() < 0.01 && (t.upper.unwrap() - 129.56).abs() < 0.01);
    /// ```
    pub fn new(vtpv: f64, dof: i64) -> Self {
        if dof <= 0 {
            return Self {
                alpha: GLOBAL_TEST_ALPHA,
                lower: None,
                upper: None,
                passed: true,
            };
        }
        let dof = dof as usize;
        let lower = chi_square_quantile(GLOBAL_TEST_ALPHA / 2.0, dof);
        let upper = chi_square_quantile(1.0 - GLOBAL_TEST_ALPHA / 2.0, dof);
        Self {
            alpha: GLOBAL_TEST_ALPHA,
            lower: Some(lower),
            upper: Some(upper),
            passed: (lower..=upper).contains(&vtpv),
        }
    }
}

/// The innovation test of one arriving traverse.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Innovation {
    /// The traverse's increment of v'Pv.
    pub vtpv: f64,
    /// Its degrees of freedom: rows minus new station parameters.
    pub dof: usize,
    /// P(chi2_dof > vtpv).
    pub p_value: f64,
    /// Whether the traverse passed at [`INNOVATION_ALPHA`].
    pub passed: bool,
}

impl Innovation {
    /// Tests an increment of v'Pv with `dof` degrees of freedom.
    pub fn new(vtpv: f64, dof: usize) -> Self {
        let p_value = chi_square_sf(vtpv, dof);
        Self {
            vtpv,
            dof,
            p_value,
            passed: p_value >= INNOVATION_ALPHA,
        }
    }
}
