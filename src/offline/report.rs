//! `isnet report`: the paper's analysis of a data set as Markdown with SVG
//! figures, regenerable by anyone.
//!
//! The figures are the paper's Fig. 2 (traverses, control and check points)
//! and Fig. 3 (check-point residual vectors drawn to scale), and the
//! displacements of the paper's second experiment (two interior check points
//! added as constraints).

use crate::analysis::diagnostics::{baseline_positions, single_traverse_smoothing};
use crate::analysis::views::{self, CheckPoints};
use crate::core::geodesy::metres_per_arcsec;
use crate::core::{
    model::Direction,
    survey::{ControlInput, ControlRole},
};
use crate::network::Network;
use crate::offline::dataset::{Dataset, DatasetError};
use crate::offline::simulate::Truth;
use std::fmt::Write as _;
use std::path::Path;

/// What the report found, for callers and tests.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSummary {
    /// RMS horizontal error of the area-survey adjustment against truth, metres.
    pub area_rms_m: Option<f64>,
    /// RMS horizontal error of the single-traverse baseline against truth, metres.
    pub baseline_rms_m: Option<f64>,
    /// Stations compared for the two RMS values.
    pub compared_stations: usize,
    /// The two interior check points constrained in the second experiment.
    pub experiment_points: Vec<String>,
    /// Largest station displacement of the second experiment, metres.
    pub experiment_max_shift_m: f64,
}

/// Equirectangular projection of the network's area onto an SVG canvas.
struct Canvas {
    lat_max: f64,
    lon_min: f64,
    cos_lat: f64,
    px_per_deg: f64,
    margin: f64,
    width: f64,
    height: f64,
}

impl Canvas {
    fn new(points: &[(f64, f64)], width: f64) -> Self {
        let (mut lat0, mut lat1, mut lon0, mut lon1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(lat, lon) in points {
            lat0 = lat0.min(lat);
            lat1 = lat1.max(lat);
            lon0 = lon0.min(lon);
            lon1 = lon1.max(lon);
        }
        let cos_lat = (0.5 * (lat0 + lat1)).to_radians().cos();
        let margin = 60.0;
        let span_x = ((lon1 - lon0) * cos_lat).max(1e-6);
        let px_per_deg = (width - 2.0 * margin) / span_x;
        let height = (lat1 - lat0) * px_per_deg + 2.0 * margin + 40.0;
        Self {
            lat_max: lat1,
            lon_min: lon0,
            cos_lat,
            px_per_deg,
            margin,
            width,
            height,
        }
    }

    fn xy(&self, lat: f64, lon: f64) -> (f64, f64) {
        (
            self.margin + (lon - self.lon_min) * self.cos_lat * self.px_per_deg,
            self.margin + (self.lat_max - lat) * self.px_per_deg,
        )
    }

    /// The `points` attribute of a traverse's polyline.
    fn path(&self, t: &crate::core::survey::Traverse) -> String {
        let pts: Vec<String> = t
            .points
            .iter()
            .map(|p| {
                let (x, y) = self.xy(p.lat, p.lon);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        pts.join(" ")
    }

    fn open(&self, title: &str) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.0} {h:.0}\" font-family=\"sans-serif\" font-size=\"11\">\n\
             <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{m}\" y=\"24\" font-size=\"15\" font-weight=\"bold\">{title}</text>\n",
            w = self.width,
            h = self.height,
            m = self.margin
        )
    }
}

/// Station positions (lat, lon) for a canvas.
fn positions(stations: &[views::StationView]) -> Vec<(f64, f64)> {
    stations.iter().map(|s| (s.lat, s.lon)).collect()
}

fn arrow(svg: &mut String, (x, y): (f64, f64), dx: f64, dy: f64, colour: &str) {
    let (x1, y1) = (x + dx, y + dy);
    let len = dx.hypot(dy);
    let _ = writeln!(
        svg,
        "<line x1=\"{x:.1}\" y1=\"{y:.1}\" x2=\"{x1:.1}\" y2=\"{y1:.1}\" stroke=\"{colour}\" stroke-width=\"2\"/>"
    );
    if len > 3.0 {
        let (ux, uy) = (dx / len, dy / len);
        let h = 7.0f64.min(len * 0.5);
        let (lx, ly) = (x1 - h * ux + 0.5 * h * uy, y1 - h * uy - 0.5 * h * ux);
        let (rx, ry) = (x1 - h * ux - 0.5 * h * uy, y1 - h * uy + 0.5 * h * ux);
        let _ = writeln!(
            svg,
            "<polygon points=\"{x1:.1},{y1:.1} {lx:.1},{ly:.1} {rx:.1},{ry:.1}\" fill=\"{colour}\"/>"
        );
    }
}

fn scale_bar(svg: &mut String, c: &Canvas, px_per_m: f64, metres: f64, label: &str) {
    let y = c.height - 30.0;
    let len = metres * px_per_m;
    let _ = writeln!(
        svg,
        "<line x1=\"{x0:.1}\" y1=\"{y:.1}\" x2=\"{x1:.1}\" y2=\"{y:.1}\" stroke=\"black\" stroke-width=\"3\"/>\n<text x=\"{x0:.1}\" y=\"{ty:.1}\">{label}</text>",
        x0 = c.margin,
        x1 = c.margin + len,
        ty = y + 16.0
    );
}

fn nice_metres(target: f64) -> f64 {
    let p = 10f64.powf(target.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|k| k * p)
        .find(|v| *v >= target)
        .unwrap_or(10.0 * p)
}

/// Fig. 2: traverses, stations, constraints and check points.
pub fn network_map(net: &Network) -> String {
    let stations = views::stations(net);
    let c = Canvas::new(&positions(&stations), 900.0);
    let mut svg = c.open(&format!("{}: traverses and control", net.name()));
    for t in net.traverses() {
        let colour = match t.direction {
            Direction::NS => "#1f77b4",
            Direction::EW => "#ff7f0e",
        };
        let _ = writeln!(
            svg,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.5\" opacity=\"0.7\"><title>{}</title></polyline>",
            c.path(t),
            t.id
        );
    }
    for s in &stations {
        let (x, y) = c.xy(s.lat, s.lon);
        match s.control.as_ref().map(|c| c.role) {
            Some(ControlRole::Constraint) => {
                let _ = writeln!(
                    svg,
                    "<polygon points=\"{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}\" fill=\"#2ca02c\"><title>{} (constraint)</title></polygon>",
                    x,
                    y - 7.0,
                    x - 6.0,
                    y + 5.0,
                    x + 6.0,
                    y + 5.0,
                    s.station
                );
            }
            Some(ControlRole::Check) => {
                let _ = writeln!(
                    svg,
                    "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"5\" fill=\"none\" stroke=\"#d62728\" stroke-width=\"2\"><title>{} (check)</title></circle>\n<text x=\"{:.1}\" y=\"{:.1}\" fill=\"#d62728\" font-size=\"9\">{}</text>",
                    s.station,
                    x + 6.0,
                    y - 6.0,
                    s.station
                );
            }
            None => {
                let _ = writeln!(
                    svg,
                    "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"2\" fill=\"#333\"><title>{}</title></circle>",
                    s.station
                );
            }
        }
    }
    let y = c.height - 22.0;
    let _ = writeln!(
        svg,
        "<g transform=\"translate({:.0},{y:.0})\"><line x1=\"0\" y1=\"0\" x2=\"24\" y2=\"0\" stroke=\"#1f77b4\" stroke-width=\"2\"/><text x=\"30\" y=\"4\">north-south run</text>\
         <line x1=\"140\" y1=\"0\" x2=\"164\" y2=\"0\" stroke=\"#ff7f0e\" stroke-width=\"2\"/><text x=\"170\" y=\"4\">east-west run</text>\
         <polygon points=\"290,-6 284,5 296,5\" fill=\"#2ca02c\"/><text x=\"302\" y=\"4\">constraint</text>\
         <circle cx=\"390\" cy=\"0\" r=\"5\" fill=\"none\" stroke=\"#d62728\" stroke-width=\"2\"/><text x=\"400\" y=\"4\">check point</text>\
         <circle cx=\"490\" cy=\"0\" r=\"2\" fill=\"#333\"/><text x=\"498\" y=\"4\">station</text></g>",
        c.margin
    );
    svg.push_str("</svg>\n");
    svg
}

/// A plan's figure: the network's traverses (grey), the planned ones
/// (dashed red), and every station's error ellipse now (grey) and as
/// predicted after the plan (purple), all exaggerated by one factor that the
/// legend states. `net` is the network before the plan; `planned` the
/// validated planned traverses.
pub fn plan_map(
    net: &Network,
    planned: &[crate::core::survey::Traverse],
    plan: &crate::analysis::planning::Plan,
) -> String {
    let before = views::stations(net);
    let mut points: Vec<(f64, f64)> = positions(&before);
    points.extend(
        planned
            .iter()
            .flat_map(|t| t.points.iter().map(|p| (p.lat, p.lon))),
    );
    let c = Canvas::new(&points, 900.0);
    let mut svg = c.open(&format!(
        "{}: error ellipses now (grey) and after {} (purple)",
        net.name(),
        plan.planned.join(", ")
    ));
    for t in net.traverses() {
        let _ = writeln!(
            svg,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"#bbb\" stroke-width=\"1.2\"><title>{}</title></polyline>",
            c.path(t),
            t.id
        );
    }
    for t in planned {
        let _ = writeln!(
            svg,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"#d62728\" stroke-width=\"2\" stroke-dasharray=\"6 4\"><title>{} (planned)</title></polyline>",
            c.path(t),
            t.id
        );
    }
    // Exaggeration: the largest semi-major axis drawn 40 px long.
    let largest = plan
        .stations
        .iter()
        .map(|s| s.ellipse.semi_major_m)
        .chain(before.iter().map(|s| s.ellipse.semi_major_m))
        .fold(1e-9, f64::max);
    let metres_per_px = largest / 40.0;
    // The map's own scale is about px_per_deg per 111 km of latitude.
    let exaggeration = (1.0 / metres_per_px) / (c.px_per_deg / 111_000.0);
    let ellipse = |svg: &mut String,
                   lat: f64,
                   lon: f64,
                   e: &crate::core::geodesy::ErrorEllipse,
                   style: &str| {
        let (x, y) = c.xy(lat, lon);
        let _ = writeln!(
            svg,
            "<ellipse cx=\"{x:.1}\" cy=\"{y:.1}\" rx=\"{:.2}\" ry=\"{:.2}\" transform=\"rotate({:.1} {x:.1} {y:.1})\" {style}/>",
            e.semi_minor_m / metres_per_px,
            e.semi_major_m / metres_per_px,
            e.azimuth_deg
        );
    };
    for s in &before {
        ellipse(
            &mut svg,
            s.lat,
            s.lon,
            &s.ellipse,
            "fill=\"none\" stroke=\"#999\" stroke-width=\"1\"",
        );
    }
    let position: std::collections::HashMap<&str, (f64, f64)> = planned
        .iter()
        .flat_map(|t| {
            t.points
                .iter()
                .map(|p| (p.station.as_str(), (p.lat, p.lon)))
        })
        .collect();
    let known: std::collections::HashMap<&str, (f64, f64)> = before
        .iter()
        .map(|s| (s.station.as_str(), (s.lat, s.lon)))
        .collect();
    for s in &plan.stations {
        let Some(&(lat, lon)) = known
            .get(s.station.as_str())
            .or(position.get(s.station.as_str()))
        else {
            continue;
        };
        ellipse(
            &mut svg,
            lat,
            lon,
            &s.ellipse,
            "fill=\"#9467bd\" fill-opacity=\"0.25\" stroke=\"#9467bd\" stroke-width=\"1\"",
        );
    }
    let bar = nice_metres(largest);
    scale_bar(
        &mut svg,
        &c,
        1.0 / metres_per_px,
        bar,
        &format!(
            "ellipse axes: {bar} m (exaggerated {:.0}x); largest station sigma {:.2} m now, {:.2} m after",
            exaggeration, plan.largest_sigma_m.before, plan.largest_sigma_m.after
        ),
    );
    svg.push_str("</svg>\n");
    svg
}

/// Vectors (north, east metres) at stations drawn to scale over the network.
pub fn vector_map(
    net: &Network,
    title: &str,
    vectors: &[(String, f64, f64)],
    colour: &str,
) -> String {
    let stations = views::stations(net);
    let c = Canvas::new(&positions(&stations), 900.0);
    let at: std::collections::HashMap<&str, (f64, f64)> = stations
        .iter()
        .map(|s| (s.station.as_str(), (s.lat, s.lon)))
        .collect();
    let mut svg = c.open(title);
    for t in net.traverses() {
        let _ = writeln!(
            svg,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"#ccc\" stroke-width=\"1\"/>",
            c.path(t)
        );
    }
    let largest = vectors
        .iter()
        .map(|(_, n, e)| n.hypot(*e))
        .fold(0.0, f64::max)
        .max(1e-3);
    let px_per_m = 70.0 / largest;
    let bar = nice_metres(largest / 2.0);
    for (station, dn, de) in vectors {
        let Some(&(lat, lon)) = at.get(station.as_str()) else {
            continue;
        };
        let p = c.xy(lat, lon);
        let _ = writeln!(
            svg,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"black\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"9\">{station}</text>",
            p.0,
            p.1,
            p.0 + 5.0,
            p.1 + 12.0
        );
        arrow(&mut svg, p, de * px_per_m, -dn * px_per_m, colour);
    }
    scale_bar(
        &mut svg,
        &c,
        px_per_m,
        bar,
        &format!("{bar} m (vectors only; the map is not to this scale)"),
    );
    svg.push_str("</svg>\n");
    svg
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.2}"))
}

fn checkpoint_table(md: &mut String, table: &CheckPoints) {
    md.push_str("| station | published - adjusted north (m) | east (m) | sigma north (m) | sigma east (m) |\n|---|---:|---:|---:|---:|\n");
    for p in &table.points {
        let _ = writeln!(
            md,
            "| {} | {:.2} | {:.2} | {:.2} | {:.2} |",
            p.station, p.d_north_m, p.d_east_m, p.sigma_north_m, p.sigma_east_m
        );
    }
    let _ = writeln!(
        md,
        "\n| statistic | north (m) | east (m) |\n|---|---:|---:|"
    );
    let _ = writeln!(
        md,
        "| RMS | {} | {} |",
        fmt_opt(table.rms_north_m),
        fmt_opt(table.rms_east_m)
    );
    let _ = writeln!(
        md,
        "| mean | {} | {} |",
        fmt_opt(table.mean_north_m),
        fmt_opt(table.mean_east_m)
    );
    let _ = writeln!(
        md,
        "| RMS after removing the mean | {} | {} |",
        fmt_opt(table.rms_after_mean_north_m),
        fmt_opt(table.rms_after_mean_east_m)
    );
    if let Some(h) = &table.helmert {
        let _ = writeln!(
            md,
            "| RMS after the Helmert fit | {:.2} | {:.2} |",
            h.rms_north_m, h.rms_east_m
        );
        let _ = writeln!(
            md,
            "\nHelmert (4-parameter similarity) fit, adjusted to published, about the centroid of the {} check points:\n\n\
             | parameter | value | sigma |\n|---|---:|---:|\n\
             | shift north (m) | {:.3} | {:.3} |\n| shift east (m) | {:.3} | {:.3} |\n\
             | rotation (arcsec, north towards east) | {:.3} | {:.3} |\n| scale (ppm) | {:.2} | {:.2} |",
            h.points,
            h.shift_north_m,
            h.sigma_shift_north_m,
            h.shift_east_m,
            h.sigma_shift_east_m,
            h.rotation_arcsec,
            h.sigma_rotation_arcsec,
            h.scale_ppm,
            h.sigma_scale_ppm
        );
        md.push_str("\n| station | after fit north (m) | east (m) |\n|---|---:|---:|\n");
        for r in &h.residuals {
            let _ = writeln!(
                md,
                "| {} | {:.2} | {:.2} |",
                r.station, r.d_north_m, r.d_east_m
            );
        }
    }
}

/// RMS horizontal distance (metres) of positions from the truth over the
/// stations both know.
fn rms_against_truth(positions: &[(String, f64, f64)], truth: &Truth) -> (f64, usize) {
    let mut sum = 0.0;
    let mut n = 0;
    for (s, lat, lon) in positions {
        let Some(t) = truth.stations.get(s) else {
            continue;
        };
        let (north, east) = metres_per_arcsec(t.lat);
        sum += ((lat - t.lat) * 3600.0 * north).powi(2) + ((lon - t.lon) * 3600.0 * east).powi(2);
        n += 1;
    }
    ((sum / n.max(1) as f64).sqrt(), n)
}

/// Builds the report of `dataset` (and `truth`, if given) into `out`:
/// `report.md`, `network.svg`, `checkpoints.svg` and `experiment.svg`.
pub fn write_report(
    dataset: &Dataset,
    truth: Option<&Truth>,
    out: &Path,
    source: &str,
) -> Result<ReportSummary, String> {
    let (net, _) = crate::offline::dataset::adjust(dataset, |_, _| {})
        .map_err(|e: DatasetError| e.to_string())?;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let out = Output(out);
    let q = views::quality(&net);
    let table = views::checkpoints(&net);
    out.write("network.svg", &network_map(&net))?;
    out.write("checkpoints.svg", &checkpoint_map(&net, &table))?;
    let mut md = String::new();
    header(&mut md, &net, &q, source);
    quality_section(&mut md, &net, &q);
    md.push_str("## Check points (the paper's Fig. 3)\n\n![check point residual vectors](checkpoints.svg)\n\n");
    checkpoint_table(&mut md, &table);
    let mut summary = baseline_section(&mut md, &net, truth);
    if let Some(experiment) = SecondExperiment::run(&net)? {
        out.write("experiment.svg", &experiment.map(&net))?;
        experiment.section(&mut md, &net);
        summary.experiment_points = experiment.names;
        summary.experiment_max_shift_m = experiment.max_shift_m;
    }
    out.write("report.md", &md)?;
    Ok(summary)
}

/// The report's directory.
struct Output<'a>(&'a Path);

impl Output<'_> {
    /// Writes file `name` of the report; the error names it.
    fn write(&self, name: &str, text: &str) -> Result<(), String> {
        let path = self.0.join(name);
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
    }
}

/// The paper's Fig. 3: the check points' published minus adjusted vectors.
fn checkpoint_map(net: &Network, table: &CheckPoints) -> String {
    let vectors: Vec<(String, f64, f64)> = table
        .points
        .iter()
        .map(|p| (p.station.clone(), p.d_north_m, p.d_east_m))
        .collect();
    vector_map(
        net,
        "Check points: published minus adjusted",
        &vectors,
        "#d62728",
    )
}

/// The title, what made the report, and the network's size.
fn header(md: &mut String, net: &Network, q: &views::Quality, source: &str) {
    let constraints = net
        .controls()
        .values()
        .filter(|c| c.role == ControlRole::Constraint)
        .count();
    let _ = writeln!(
        md,
        "# {}: area-survey adjustment\n\nGenerated by `isnet report {source}`. {} traverses, {} stations, {} constraint and {} check control points; \
         {} parameters, {} observations and {} prior observations.\n",
        net.name(),
        q.traverses,
        q.stations,
        constraints,
        net.controls().len() - constraints,
        q.parameters,
        q.observations,
        q.prior_observations
    );
    md.push_str("## The network (the paper's Fig. 2)\n\n![network](network.svg)\n\n");
}

/// The global test, the largest |w| and the traverses that failed their
/// innovation test.
fn quality_section(md: &mut String, net: &Network, q: &views::Quality) {
    let _ = writeln!(
        md,
        "## Adjustment quality\n\n- v'Pv = {:.2} with {} degrees of freedom: sigma0^2 = {}.\n- Global test (chi-square, two-sided, alpha {}): bounds {} to {}; **{}**.",
        q.vtpv,
        q.dof,
        fmt_opt(q.sigma0_squared),
        q.global_test.alpha,
        fmt_opt(q.global_test.lower),
        fmt_opt(q.global_test.upper),
        if q.global_test.passed {
            "passed"
        } else {
            "failed"
        }
    );
    if let Some(w) = &q.max_abs_w {
        let _ = writeln!(
            md,
            "- Largest standardized residual |w| = {:.2} ({} at {}, {}); the critical value is {}.",
            w.value,
            w.traverse,
            w.station,
            w.component.name(),
            crate::core::stats::W_CRITICAL
        );
    }
    let failed: Vec<String> = views::traverse_summaries(net)
        .into_iter()
        .filter(|t| !t.arrival.innovation.passed)
        .map(|t| t.id)
        .collect();
    let _ = writeln!(
        md,
        "- Traverses failing their innovation test on arrival (alpha {}): {}.\n",
        crate::core::stats::INNOVATION_ALPHA,
        if failed.is_empty() {
            "none".into()
        } else {
            failed.join(", ")
        }
    );
}

/// The area survey against the single-traverse baseline, both against the
/// truth when there is one; the summary's RMS fields.
fn baseline_section(md: &mut String, net: &Network, truth: Option<&Truth>) -> ReportSummary {
    let smoothed = single_traverse_smoothing(net);
    let smoothable = smoothed.iter().filter(|t| t.smoothable).count();
    let baseline = baseline_positions(&smoothed);
    let _ = writeln!(
        md,
        "\n## Area survey against single-traverse smoothing\n\nEach traverse smoothed on its own (closures at control on both ends spread linearly in time): {smoothable} of {} traverses run control to control.",
        smoothed.len()
    );
    let mut summary = ReportSummary {
        area_rms_m: None,
        baseline_rms_m: None,
        compared_stations: 0,
        experiment_points: vec![],
        experiment_max_shift_m: 0.0,
    };
    let Some(truth) = truth else {
        md.push_str("\n(No truth given: run with `--truth` to compare against it.)\n");
        return summary;
    };
    let constrained = |s: &str| {
        net.controls()
            .get(s)
            .is_some_and(|c| c.role == ControlRole::Constraint)
    };
    let area: Vec<(String, f64, f64)> = views::stations(net)
        .into_iter()
        .filter(|s| baseline.contains_key(&s.station) && !constrained(&s.station))
        .map(|s| (s.station, s.lat, s.lon))
        .collect();
    let base: Vec<(String, f64, f64)> = area
        .iter()
        .map(|(s, _, _)| (s.clone(), baseline[s].0, baseline[s].1))
        .collect();
    let (ra, n) = rms_against_truth(&area, truth);
    let (rb, _) = rms_against_truth(&base, truth);
    let _ = writeln!(
        md,
        "\nAgainst the simulation's truth, over the {n} stations that are not constraints:\n\n| solution | RMS horizontal error (m) |\n|---|---:|\n| single-traverse smoothing | {rb:.2} |\n| area-survey adjustment | {ra:.2} |\n\nThe area survey is **{:.1} times** closer to the truth.",
        rb / ra
    );
    summary.area_rms_m = Some(ra);
    summary.baseline_rms_m = Some(rb);
    summary.compared_stations = n;
    summary
}

/// The paper's second experiment: two interior check points added as
/// constraints and the network re-solved.
struct SecondExperiment {
    /// The two check points, north one first.
    names: Vec<String>,
    /// Every station's shift (north, east metres), largest first.
    moves: Vec<(String, f64, f64)>,
    /// The stations that move by 5 cm or more, largest first.
    significant: Vec<(String, f64, f64)>,
    /// The largest shift, metres.
    max_shift_m: f64,
}

impl SecondExperiment {
    /// Runs the experiment; `None` with fewer than two check points in the
    /// solution.
    fn run(net: &Network) -> Result<Option<Self>, String> {
        let chosen = Self::choose(net);
        if chosen.is_empty() {
            return Ok(None);
        }
        let mut second = net.clone();
        for c in &chosen {
            let input = ControlInput {
                lat: c.lat,
                lon: c.lon,
                sigma_arcsec: None,
                sigma_lat_arcsec: Some(second.model().control_sigma_arcsec),
                sigma_lon_arcsec: Some(second.model().control_sigma_arcsec),
                role: ControlRole::Constraint,
            };
            second
                .put_control(&c.station, &input)
                .map_err(|e| e.to_string())?;
        }
        second.solve().map_err(|e| e.to_string())?;
        let mut moves: Vec<(String, f64, f64)> = views::stations(net)
            .into_iter()
            .filter_map(|a| {
                let b = views::station(&second, &a.station)?;
                let (north, east) = metres_per_arcsec(a.lat);
                Some((
                    a.station,
                    (b.lat - a.lat) * 3600.0 * north,
                    (b.lon - a.lon) * 3600.0 * east,
                ))
            })
            .collect();
        moves.sort_by(|x, y| y.1.hypot(y.2).total_cmp(&x.1.hypot(x.2)));
        let significant = moves
            .iter()
            .filter(|m| m.1.hypot(m.2) >= 0.05)
            .cloned()
            .collect();
        Ok(Some(Self {
            names: chosen.iter().map(|c| c.station.clone()).collect(),
            max_shift_m: moves.first().map_or(0.0, |m| m.1.hypot(m.2)),
            moves,
            significant,
        }))
    }

    /// One check point in each half, nearest the middle of its half, as the
    /// paper chose one update point in the north and one in the south; none
    /// with fewer than two check points in the solution.
    fn choose(net: &Network) -> Vec<crate::core::survey::ControlPoint> {
        let checks: Vec<_> = net
            .controls()
            .values()
            .filter(|c| {
                c.role == ControlRole::Check
                    && net.solution().params().station(&c.station).is_some()
            })
            .cloned()
            .collect();
        if checks.len() < 2 {
            return Vec::new();
        }
        let lats = checks.iter().map(|c| c.lat);
        let (lo, hi) = (
            lats.clone().fold(f64::MAX, f64::min),
            lats.fold(f64::MIN, f64::max),
        );
        let mid_lat = 0.5 * (lo + hi);
        let mid_lon = checks.iter().map(|c| c.lon).sum::<f64>() / checks.len() as f64;
        let pick = |target_lat: f64, north: bool| {
            checks
                .iter()
                .filter(|c| (c.lat >= mid_lat) == north)
                .min_by(|a, b| {
                    let d = |c: &crate::core::survey::ControlPoint| {
                        (c.lat - target_lat).abs() + (c.lon - mid_lon).abs()
                    };
                    d(a).total_cmp(&d(b))
                })
                .cloned()
        };
        let (north_target, south_target) = (0.5 * (mid_lat + hi), 0.5 * (mid_lat + lo));
        [pick(north_target, true), pick(south_target, false)]
            .into_iter()
            .flatten()
            .collect()
    }

    /// The figure of the significant shifts.
    fn map(&self, net: &Network) -> String {
        vector_map(
            net,
            &format!(
                "Station shifts when {} are constrained",
                self.names.join(" and ")
            ),
            &self.significant,
            "#9467bd",
        )
    }

    /// The report's section: what was constrained and what moved.
    fn section(&self, md: &mut String, net: &Network) {
        let _ = writeln!(
            md,
            "\n## The paper's second experiment\n\nThe interior check points {} are added as constraints (sigma {}\") and the network is re-solved. \
             Stations that move by 5 cm or more:\n\n![shifts](experiment.svg)\n\n| station | north (m) | east (m) | shift (m) |\n|---|---:|---:|---:|",
            self.names.join(" and "),
            net.model().control_sigma_arcsec
        );
        for (s, n, e) in self.significant.iter().take(25) {
            let _ = writeln!(md, "| {s} | {n:.2} | {e:.2} | {:.2} |", n.hypot(*e));
        }
        let _ = writeln!(
            md,
            "\n{} of {} stations move by 5 cm or more; the rest by less.",
            self.significant.len(),
            self.moves.len()
        );
    }
}
