//! `isnet post`: the field client. Puts the network and its control, then
//! posts the traverses in order with a progress bar, stopping at the first
//! error with the server's message. A survey CSV (traverses only) goes to
//! an existing network, or to a new one with the paper's model. Re-running after an interruption skips
//! what the server already has (identical re-posts answer 200).

use crate::core::survey::TraverseInput;
use crate::offline::csv_in::SurveyTraverse;
use crate::offline::dataset::Dataset;
use crate::service::journal::TraverseAccepted;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};

/// What a run of the client did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PostSummary {
    /// Traverses the server accepted now (201).
    pub posted: usize,
    /// Traverses the server already had (200).
    pub skipped: usize,
    /// Control records sent.
    pub control: usize,
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into()
}

fn send(
    agent: &ureq::Agent,
    token: Option<&str>,
    method: &str,
    url: &str,
    body: &Value,
) -> Result<(u16, Value), String> {
    let mut req = match method {
        "PUT" => agent.put(url),
        _ => agent.post(url),
    };
    if let Some(t) = token {
        req = req.header("Authorization", &format!("Bearer {t}"));
    }
    let mut resp = req
        .send_json(body)
        .map_err(|e| format!("{method} {url}: {e}"))?;
    let status = resp.status().as_u16();
    let value: Value = resp.body_mut().read_json().unwrap_or(Value::Null);
    if status >= 400 {
        let msg = value["error"]["message"]
            .as_str()
            .unwrap_or("no message")
            .to_string();
        let code = value["error"]["code"].as_str().unwrap_or("unknown");
        return Err(format!("{method} {url}: {status} {code}: {msg}"));
    }
    Ok((status, value))
}

/// Posts a data set to the server at `base` (e.g. `http://127.0.0.1:8080`),
/// with the bearer `token` if the server wants one.
pub fn post(
    dataset: &Dataset,
    base: &str,
    quiet: bool,
    token: Option<&str>,
) -> Result<PostSummary, String> {
    let agent = agent();
    let base = base.trim_end_matches('/');
    let net = &dataset.network;
    let mut summary = PostSummary::default();
    let model = serde_json::to_value(dataset.config.model).expect("model serializes");
    send(
        &agent,
        token,
        "PUT",
        &format!("{base}/v1/networks/{net}"),
        &json!({ "model": model }),
    )?;
    summary.control = put_control(&agent, base, dataset, token)?;
    let to = Destination {
        agent: &agent,
        base,
        network: net,
        token,
    };
    post_traverses(&to, &dataset.traverses, &[], quiet, &mut summary)?;
    Ok(summary)
}

/// Posts a survey read from CSV (the traverses only, see
/// [`crate::offline::csv_in::parse_survey`]) to network `network`, which is created
/// with the paper's model if the server does not have it yet (an existing
/// network keeps its own model and control).
pub fn post_survey(
    survey: &[SurveyTraverse],
    network: &str,
    base: &str,
    quiet: bool,
    token: Option<&str>,
) -> Result<PostSummary, String> {
    let agent = agent();
    let base = base.trim_end_matches('/');
    let url = format!("{base}/v1/networks/{network}");
    let mut req = agent.get(&url);
    if let Some(t) = token {
        req = req.header("Authorization", &format!("Bearer {t}"));
    }
    let status = req
        .call()
        .map_err(|e| format!("GET {url}: {e}"))?
        .status()
        .as_u16();
    match status {
        200 => {}
        404 => {
            send(&agent, token, "PUT", &url, &json!({}))?;
        }
        other => return Err(format!("GET {url}: {other}")),
    }
    let mut summary = PostSummary::default();
    let traverses: Vec<TraverseInput> = survey.iter().map(|t| t.traverse.clone()).collect();
    let lines: Vec<&[u64]> = survey.iter().map(|t| t.lines.as_slice()).collect();
    let to = Destination {
        agent: &agent,
        base,
        network,
        token,
    };
    post_traverses(&to, &traverses, &lines, quiet, &mut summary)?;
    Ok(summary)
}

fn put_control(
    agent: &ureq::Agent,
    base: &str,
    dataset: &Dataset,
    token: Option<&str>,
) -> Result<usize, String> {
    let net = &dataset.network;
    for c in &dataset.control {
        let body = serde_json::to_value(c.body()).expect("control serializes");
        send(
            agent,
            token,
            "PUT",
            &format!("{base}/v1/networks/{net}/control/{}", c.station),
            &body,
        )?;
    }
    Ok(dataset.control.len())
}

/// Where traverses go.
struct Destination<'a> {
    /// The HTTP client.
    agent: &'a ureq::Agent,
    /// The server's base URL, without a trailing slash.
    base: &'a str,
    /// The network.
    network: &'a str,
    /// The bearer token, if the server wants one.
    token: Option<&'a str>,
}

/// Posts `traverses` in order with the progress bar, counting in `summary`
/// what the server took (201) and already had (200). `lines` (empty for a
/// JSON data set) gives the CSV line of each traverse's points, so that the
/// server's complaint about a point says where it is in the file.
fn post_traverses(
    to: &Destination,
    traverses: &[TraverseInput],
    lines: &[&[u64]],
    quiet: bool,
    summary: &mut PostSummary,
) -> Result<(), String> {
    let Destination {
        agent,
        base,
        network: net,
        token,
    } = *to;
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(traverses.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:>8} [{bar:40}] {pos}/{len} traverses ({elapsed}, eta {eta})",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    bar.set_message("posting");
    for (k, t) in traverses.iter().enumerate() {
        let body = serde_json::to_value(t).expect("traverse serializes");
        let (status, answer) = send(
            agent,
            token,
            "POST",
            &format!("{base}/v1/networks/{net}/traverses"),
            &body,
        )
        .map_err(|e| {
            bar.abandon();
            let line = lines
                .get(k)
                .zip(crate::offline::csv_in::point_index(&e))
                .and_then(|(lines, i)| lines.get(i));
            match line {
                Some(l) => format!("{e} (CSV line {l})"),
                None => e,
            }
        })?;
        if status == 201 {
            summary.posted += 1;
            let accepted: TraverseAccepted = serde_json::from_value(answer).map_err(|e| {
                bar.abandon();
                format!("traverse {}: the server's answer does not read: {e}", t.id)
            })?;
            let innovation = accepted.arrival.innovation;
            if !innovation.passed {
                bar.println(format!(
                    "warning: traverse {} fails its innovation test (v'Pv {:.2}, dof {}, p {:.2e})",
                    t.id, innovation.vtpv, innovation.dof, innovation.p_value
                ));
            }
        } else {
            summary.skipped += 1;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(())
}
