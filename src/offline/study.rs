//! When to switch the correlated model on: simulated surveys whose drift
//! noise is correlated in time (DESIGN.md section 8), adjusted with the
//! paper's diagonal weights and with the correlated model, judged by what a
//! user sees (sigma0^2, the global test) and by what only the truth shows:
//! the normalized estimation error squared (NEES) of the stations,
//! `(x^ - x)' C^-1 (x^ - x)` with the 2 x 2 covariance the adjustment
//! reports, whose mean is 2 when the reported covariances are right.

use crate::core::stats::GlobalTest;
use crate::offline::dataset::{self, DatasetError};
use crate::offline::simulate::{SurveyPlan, Truth, simulate};
use std::fmt::Write as _;

/// What one adjustment of one survey shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// A posteriori variance factor v'Pv / dof.
    pub sigma0_squared: f64,
    /// Whether the global test (two-sided, alpha 0.05) passed.
    pub passed: bool,
    /// Mean NEES over the stations (2 when the covariances are right).
    pub nees: f64,
}

/// One correlation time, over many surveys.
#[derive(Debug, Clone, PartialEq)]
pub struct TauRow {
    /// Correlation time of the simulated noise, minutes.
    pub tau_minutes: f64,
    /// Each survey adjusted with the diagonal model.
    pub diagonal: Vec<Outcome>,
    /// The same surveys adjusted with the correlated model at the true tau.
    pub correlated: Vec<Outcome>,
}

/// Means of a set of outcomes: sigma0^2, the global test's pass rate and
/// NEES.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Mean sigma0^2.
    pub sigma0_squared: f64,
    /// Fraction of surveys whose global test passed.
    pub pass_rate: f64,
    /// Mean of the surveys' mean NEES.
    pub nees: f64,
}

/// The means of `outcomes` (not empty).
///
/// ```
/// use isnet::offline::study::{Outcome, summarize};
/// let o = |s, p, n| Outcome { sigma0_squared: s, passed: p, nees: n };
/// let s = summarize(&[o(1.0, true, 2.0), o(3.0, false, 4.0)]);
/// assert_eq!((s.sigma0_squared, s.pass_rate, s.nees), (2.0, 0.5, 3.0));
/// ```
pub fn summarize(outcomes: &[Outcome]) -> Summary {
    let n = outcomes.len().max(1) as f64;
    Summary {
        sigma0_squared: outcomes.iter().map(|o| o.sigma0_squared).sum::<f64>() / n,
        pass_rate: outcomes.iter().filter(|o| o.passed).count() as f64 / n,
        nees: outcomes.iter().map(|o| o.nees).sum::<f64>() / n,
    }
}

/// Simulates `surveys` surveys of `plan` (seeds `plan.seed`, `plan.seed + 1`,
/// ...) for each correlation time in `taus_minutes`, and adjusts each with
/// both models. `progress(done, total)` is called after each survey.
pub fn correlation_study(
    plan: &SurveyPlan,
    taus_minutes: &[f64],
    surveys: usize,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<TauRow>, DatasetError> {
    let total = taus_minutes.len() * surveys;
    let mut rows = Vec::new();
    for (t, &tau) in taus_minutes.iter().enumerate() {
        let mut row = TauRow {
            tau_minutes: tau,
            diagonal: Vec::new(),
            correlated: Vec::new(),
        };
        for k in 0..surveys {
            let mut p = plan.clone();
            p.seed = plan.seed + k as u64;
            p.model.correlation.tau_minutes = Some(tau);
            let (mut ds, truth) = simulate(&p);
            row.correlated.push(outcome(&ds, &truth)?);
            ds.config.model.correlation.tau_minutes = None;
            row.diagonal.push(outcome(&ds, &truth)?);
            progress(t * surveys + k + 1, total);
        }
        rows.push(row);
    }
    Ok(rows)
}

/// Adjusts `ds` (batch, converged) and compares it with `truth`.
fn outcome(ds: &dataset::Dataset, truth: &Truth) -> Result<Outcome, DatasetError> {
    let (net, _) = dataset::adjust(ds, |_, _| {})?;
    let s = net.solution();
    let sigma0_squared = s.sigma0_squared().unwrap_or(f64::NAN);
    let mut sum = 0.0;
    let mut n = 0usize;
    for id in s.params().stations() {
        let Some(t) = truth.stations.get(&**id) else {
            continue;
        };
        let i = s.params().station(id).expect("listed station");
        // Errors and covariance in arcseconds: NEES has no unit.
        let e = [s.value(i) - t.lat * 3600.0, s.value(i + 1) - t.lon * 3600.0];
        let c = s.station_cofactor(i);
        let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
        if !(det.is_finite() && det > 0.0) {
            continue;
        }
        sum += (c[1][1] * e[0] * e[0] - 2.0 * c[0][1] * e[0] * e[1] + c[0][0] * e[1] * e[1]) / det;
        n += 1;
    }
    Ok(Outcome {
        sigma0_squared,
        passed: GlobalTest::new(s.vtpv(), s.dof()).passed,
        nees: sum / n.max(1) as f64,
    })
}

/// The median time between consecutive points of a traverse of `plan`,
/// minutes: the scale tau is to be read against.
pub fn point_spacing_minutes(plan: &SurveyPlan) -> f64 {
    let (ds, _) = simulate(plan);
    let mut gaps: Vec<f64> = ds
        .traverses
        .iter()
        .filter_map(|t| crate::core::survey::Traverse::from_input(t, |_| false).ok())
        .flat_map(|t| {
            t.points
                .windows(2)
                .map(|w| (w[1].elapsed_s - w[0].elapsed_s) / 60.0)
                .collect::<Vec<_>>()
        })
        .collect();
    gaps.sort_by(f64::total_cmp);
    gaps.get(gaps.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The study as a Markdown section: a table per correlation time, what it
/// means for a user, and the figure `figure` (file name beside the
/// Markdown) of [`figure`]. `spacing_minutes` is the surveys' median time
/// between points ([`point_spacing_minutes`]).
pub fn section(rows: &[TauRow], surveys: usize, spacing_minutes: f64, figure: &str) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "## Correlated observations: when to switch the model on\n\n\
         {surveys} simulated surveys per correlation time, their drift noise drawn with the \
         covariance of DESIGN.md section 8, each adjusted with the paper's diagonal weights and \
         with `model.correlation.tau_minutes` at the true tau. Expected of a right model: \
         sigma0^2 about 1, the global test (alpha 0.05) passed in about 95 % of surveys, \
         mean NEES 2 (the station errors against the truth, in units of the covariance the \
         adjustment reports).\n"
    );
    md.push_str(
        "| tau (min) | model | mean sigma0^2 | global test passed | mean NEES |\n|---|---|---|---|---|\n",
    );
    for row in rows {
        for (name, outcomes) in [("diagonal", &row.diagonal), ("correlated", &row.correlated)] {
            let s = summarize(outcomes);
            let _ = writeln!(
                md,
                "| {} | {name} | {:.3} | {:.0} % | {:.2} |",
                row.tau_minutes,
                s.sigma0_squared,
                100.0 * s.pass_rate,
                s.nees
            );
        }
    }
    let _ = writeln!(md, "\n![sigma0^2 and NEES against tau]({figure})\n");
    let failing: Vec<String> = rows
        .iter()
        .filter(|r| summarize(&r.diagonal).pass_rate < 0.8)
        .map(|r| format!("{}", r.tau_minutes))
        .collect();
    let diagonal: Vec<Summary> = rows.iter().map(|r| summarize(&r.diagonal)).collect();
    if let (Some(first), Some(last)) = (rows.first(), rows.last()) {
        let (d0, d1) = (diagonal[0], diagonal[diagonal.len() - 1]);
        let _ = writeln!(
            md,
            "Points of these surveys are {spacing_minutes:.0} minutes apart (median). With \
             correlated drift the diagonal model's sigma0^2 falls below 1 ({:.2} at tau = {} min, \
             {:.2} at {} min) and its NEES leaves 2 ({:.2} and {:.2}): the covariances it reports \
             do not describe the errors it makes. Its global test passes in fewer than 80 % of \
             surveys at tau = {} min. The correlated model keeps sigma0^2, the global test and \
             NEES where a right model puts them at every tau. Switch it on \
             (`model.correlation.tau_minutes`) when a run's drift stays correlated over a point \
             spacing or more; a tau well below the spacing is the diagonal model.\n",
            d0.sigma0_squared,
            first.tau_minutes,
            d1.sigma0_squared,
            last.tau_minutes,
            d0.nees,
            d1.nees,
            if failing.is_empty() {
                "none of these".to_string()
            } else {
                failing.join(", ")
            }
        );
    }
    md
}

/// A panel of [`figure`]: title, the value of a right model, the value.
type Panel = (&'static str, f64, fn(&Summary) -> f64);

/// Two panels against the correlation time (log scale): mean sigma0^2 and
/// mean NEES of each model, with the values a right model gives (1 and 2)
/// as dashed lines.
pub fn figure(rows: &[TauRow]) -> String {
    let (w, h, margin) = (760.0, 360.0, 56.0);
    let panel_w = (w - 3.0 * margin) / 2.0;
    let panel_h = h - 2.0 * margin - 24.0;
    let taus: Vec<f64> = rows.iter().map(|r| r.tau_minutes.log10()).collect();
    let (t0, t1) = (
        taus.iter().copied().fold(f64::INFINITY, f64::min) - 0.2,
        taus.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 0.2,
    );
    let mut svg = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">
<rect width="{w}" height="{h}" fill="white"/>
"#
    );
    let panels: [Panel; 2] = [
        ("mean sigma0^2", 1.0, |s| s.sigma0_squared),
        ("mean NEES", 2.0, |s| s.nees),
    ];
    for (p, (title, expected, value)) in panels.iter().enumerate() {
        let x0 = margin + p as f64 * (panel_w + margin);
        let series: Vec<[f64; 2]> = rows
            .iter()
            .map(|r| {
                [
                    value(&summarize(&r.diagonal)),
                    value(&summarize(&r.correlated)),
                ]
            })
            .collect();
        let top = series.iter().flatten().copied().fold(*expected, f64::max) * 1.15;
        let x = |t: f64| x0 + (t - t0) / (t1 - t0) * panel_w;
        // Pixels to a tenth, so that a last-bit change of a mean does not
        // change the file.
        let y = |v: f64| ((margin + panel_h - v / top * panel_h) * 10.0).round() / 10.0;
        let _ = writeln!(
            svg,
            r##"<rect x="{x0}" y="{margin}" width="{panel_w}" height="{panel_h}" fill="none" stroke="#444"/>
<text x="{}" y="{}" text-anchor="middle" font-weight="bold">{title}</text>
<line x1="{x0}" x2="{}" y1="{ey}" y2="{ey}" stroke="#888" stroke-dasharray="4 3"/>
<text x="{}" y="{}" text-anchor="end" fill="#666">{expected}</text>
<text x="{}" y="{}" text-anchor="end">0</text>
<text x="{}" y="{}" text-anchor="end">{top:.2}</text>
<text x="{}" y="{}" text-anchor="middle">tau (minutes, log scale)</text>"##,
            x0 + panel_w / 2.0,
            margin - 10.0,
            x0 + panel_w,
            x0 - 6.0,
            y(*expected) + 4.0,
            x0 - 6.0,
            y(0.0) + 4.0,
            x0 - 6.0,
            y(top) + 4.0,
            x0 + panel_w / 2.0,
            margin + panel_h + 34.0,
            ey = y(*expected),
        );
        for (k, row) in rows.iter().enumerate() {
            let _ = writeln!(
                svg,
                r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
                x(taus[k]),
                margin + panel_h + 16.0,
                row.tau_minutes
            );
        }
        for (m, colour) in [(0usize, "#c0392b"), (1, "#2471a3")] {
            let points: Vec<String> = series
                .iter()
                .zip(&taus)
                .map(|(s, &t)| format!("{:.1},{:.1}", x(t), y(s[m])))
                .collect();
            let _ = writeln!(
                svg,
                r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="2"/>"#,
                points.join(" ")
            );
            for pt in &points {
                let (px, py) = pt.split_once(',').expect("formatted pair");
                let _ = writeln!(
                    svg,
                    r#"<circle cx="{px}" cy="{py}" r="3.5" fill="{colour}"/>"#
                );
            }
        }
    }
    let _ = writeln!(
        svg,
        r##"<rect x="{margin}" y="{}" width="12" height="12" fill="#c0392b"/><text x="{}" y="{}">diagonal model (the paper's)</text>
<rect x="{}" y="{}" width="12" height="12" fill="#2471a3"/><text x="{}" y="{}">correlated model at the true tau</text>
</svg>"##,
        h - 26.0,
        margin + 18.0,
        h - 16.0,
        margin + 260.0,
        h - 26.0,
        margin + 278.0,
        h - 16.0,
    );
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The correlated model adjusts correlated data consistently: over 20
    /// small surveys with tau = 120 min its mean NEES is near 2 and its mean
    /// sigma0^2 near 1, while the diagonal model's NEES is off. The bounds
    /// are wide for 20 surveys (a mean of 20 NEES of ~30 stations each has a
    /// relative spread of a few per cent; sigma0^2 with ~150 dof, about 12 %
    /// per survey, 3 % over 20).
    #[test]
    fn the_correlated_model_is_consistent_on_correlated_data() {
        let plan = SurveyPlan {
            ns_routes: 2,
            ew_routes: 2,
            between: 2,
            seed: 11,
            ..SurveyPlan::default()
        };
        let rows = correlation_study(&plan, &[120.0], 20, |_, _| {}).unwrap();
        let corr = summarize(&rows[0].correlated);
        let diag = summarize(&rows[0].diagonal);
        assert!(
            (corr.sigma0_squared - 1.0).abs() < 0.15,
            "correlated sigma0^2 {corr:?}"
        );
        assert!((corr.nees - 2.0).abs() < 0.5, "correlated NEES {corr:?}");
        assert!(
            (diag.nees - 2.0).abs() > (corr.nees - 2.0).abs(),
            "diagonal {diag:?} against correlated {corr:?}"
        );
        let md = section(&rows, 20, point_spacing_minutes(&plan), "correlation.svg");
        assert!(md.contains("| 120 | correlated |"));
        let svg = figure(&rows);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    }
}
