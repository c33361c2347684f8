//! Typed helpers: the real app on port 0 with a temporary data directory,
//! and a small blocking HTTP client.

use isnet::http::Settings;
use serde_json::Value;
use std::net::SocketAddr;
use std::path::Path;

/// A running server.
pub struct TestApp {
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
    agent: ureq::Agent,
}

/// An answer: status, headers we care about, JSON body (Null when empty).
#[derive(Debug, Clone)]
pub struct Answer {
    pub status: u16,
    pub etag: Option<String>,
    pub body: Value,
}

impl Answer {
    /// The error code of an error answer.
    pub fn code(&self) -> &str {
        self.body["error"]["code"].as_str().unwrap_or("")
    }
}

/// A raw answer: status, content type, ETag and the body as text.
#[derive(Debug, Clone)]
pub struct TextAnswer {
    pub status: u16,
    pub content_type: Option<String>,
    pub etag: Option<String>,
    pub text: String,
}

/// Whether an outside tool (GDAL, promtool, Prometheus) is on the PATH.
/// Without it the test says it is skipped, unless `ISNET_TOOL_TESTS=require`
/// (set by `.ci/run`, which installs them) makes that a failure.
pub fn tool_available(tool: &str, package: &str) -> bool {
    let found = std::process::Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !found {
        assert_ne!(
            std::env::var("ISNET_TOOL_TESTS").as_deref(),
            Ok("require"),
            "`{tool}` is missing; .ci/run installs Debian's `{package}`"
        );
        eprintln!("skipped: no `{tool}` here (apt-get install {package}, as .ci/run does)");
    }
    found
}

impl TestApp {
    /// Starts the app on `data` (created if needed).
    pub fn start_on(data: &Path, settings: Settings) -> Self {
        Self::start_with(data, settings, isnet::http::auth::Access::default(), None)
    }

    /// Starts the app with access rules and an optional store size cap.
    pub fn start_with(
        data: &Path,
        settings: Settings,
        access: isnet::http::auth::Access,
        max_store_bytes: Option<u64>,
    ) -> Self {
        let (tx_addr, rx_addr) = std::sync::mpsc::channel();
        let (tx_stop, rx_stop) = tokio::sync::oneshot::channel::<()>();
        let dir = data.to_path_buf();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                let state = isnet::serve::open_state_with(&dir, settings, access, max_store_bytes)
                    .expect("store opens");
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
                tx_addr.send(listener.local_addr().unwrap()).unwrap();
                isnet::serve::serve_until(listener, state, async move {
                    let _ = rx_stop.await;
                })
                .await
                .unwrap();
            });
        });
        let addr = rx_addr.recv().expect("server started");
        let agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .build()
            .into();
        Self {
            addr,
            stop: Some(tx_stop),
            thread: Some(thread),
            agent,
        }
    }

    /// Starts the app with default settings.
    pub fn start(data: &Path) -> Self {
        Self::start_on(data, Settings::default())
    }

    /// Stops the server and waits for it.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{}", self.addr, path)
    }

    fn answer(resp: Result<ureq::http::Response<ureq::Body>, ureq::Error>) -> Answer {
        let mut resp = resp.expect("request went through");
        let status = resp.status().as_u16();
        let etag = resp
            .headers()
            .get("etag")
            .map(|v| v.to_str().unwrap().to_string());
        let text = resp.body_mut().read_to_string().unwrap_or_default();
        let body = if text.is_empty() {
            Value::Null
        } else {
            serde_json::from_str(&text).expect("JSON answer")
        };
        Answer { status, etag, body }
    }

    pub fn get(&self, path: &str) -> Answer {
        Self::answer(self.agent.get(&self.url(path)).call())
    }

    pub fn get_if_none_match(&self, path: &str, tag: &str) -> Answer {
        Self::answer(
            self.agent
                .get(&self.url(path))
                .header("If-None-Match", tag)
                .call(),
        )
    }

    /// A GET whose body is not JSON, with `If-None-Match` when given.
    pub fn get_text(&self, path: &str, if_none_match: Option<&str>) -> TextAnswer {
        let mut req = self.agent.get(&self.url(path));
        if let Some(tag) = if_none_match {
            req = req.header("If-None-Match", tag);
        }
        let mut resp = req.call().expect("request went through");
        let header = |name: &str| {
            resp.headers()
                .get(name)
                .map(|v| v.to_str().unwrap().to_string())
        };
        let (content_type, etag) = (header("content-type"), header("etag"));
        TextAnswer {
            status: resp.status().as_u16(),
            content_type,
            etag,
            text: resp.body_mut().read_to_string().unwrap_or_default(),
        }
    }

    /// Sends `body` with the given content type (CSV traverses).
    pub fn send_typed(&self, path: &str, content_type: &str, body: &[u8]) -> Answer {
        Self::answer(
            self.agent
                .post(&self.url(path))
                .header("Content-Type", content_type)
                .send(body),
        )
    }

    pub fn put(&self, path: &str, body: &Value) -> Answer {
        Self::answer(self.agent.put(&self.url(path)).send_json(body))
    }

    pub fn post(&self, path: &str, body: &Value) -> Answer {
        Self::answer(self.agent.post(&self.url(path)).send_json(body))
    }

    /// Sends raw bytes (for malformed bodies).
    pub fn send_raw(&self, method: &str, path: &str, body: &[u8]) -> Answer {
        let url = self.url(path);
        let req = match method {
            "PUT" => self.agent.put(&url),
            _ => self.agent.post(&url),
        };
        Self::answer(req.header("Content-Type", "application/json").send(body))
    }

    /// Sends a request with an `Authorization: Bearer` header.
    pub fn with_token(
        &self,
        method: &str,
        path: &str,
        token: &str,
        body: Option<&Value>,
    ) -> Answer {
        let url = self.url(path);
        let auth = format!("Bearer {token}");
        match method {
            "GET" => Self::answer(self.agent.get(&url).header("Authorization", &auth).call()),
            "DELETE" => Self::answer(
                self.agent
                    .delete(&url)
                    .header("Authorization", &auth)
                    .call(),
            ),
            "PUT" => Self::answer(
                self.agent
                    .put(&url)
                    .header("Authorization", &auth)
                    .send_json(body.unwrap_or(&Value::Null)),
            ),
            _ => Self::answer(
                self.agent
                    .post(&url)
                    .header("Authorization", &auth)
                    .send_json(body.unwrap_or(&Value::Null)),
            ),
        }
    }

    pub fn delete(&self, path: &str) -> Answer {
        Self::answer(self.agent.delete(&self.url(path)).call())
    }

    /// Puts a network, its control and its traverses, one request each,
    /// asserting success.
    pub fn load(&self, ds: &isnet::dataset::Dataset) {
        let net = &ds.network;
        let a = self.put(
            &format!("/v1/networks/{net}"),
            &serde_json::json!({"model": ds.config.model}),
        );
        assert!(a.status == 201 || a.status == 200, "{a:?}");
        for c in &ds.control {
            let a = self.put(
                &format!("/v1/networks/{net}/control/{}", c.station),
                &serde_json::to_value(c.body()).unwrap(),
            );
            assert!(a.status == 201 || a.status == 200, "{a:?}");
        }
        for t in &ds.traverses {
            let a = self.post(
                &format!("/v1/networks/{net}/traverses"),
                &serde_json::to_value(t).unwrap(),
            );
            assert_eq!(a.status, 201, "{a:?}");
        }
    }
}

impl Drop for TestApp {
    fn drop(&mut self) {
        self.shutdown();
    }
}
