//! The page's HTTP fuzz: `planner-app ui` on a small simulated roadmap,
//! on loopback, sent mutated requests over raw TCP for a bounded time and
//! count: every route, with methods, paths, `Host`, `Origin`, token,
//! page-id and content-type headers, lengths and JSON bodies made hostile.
//! A finding is a 500 answer (a panic inside a handler answers so), a
//! request left unanswered for 10 s (the event stream aside), or a server
//! that stops answering its health check or exits. Refusals (4xx) are the
//! right answer to most of what it sends.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use crate::fuzz_cli::Rng;

/// The most requests one run sends, whatever its time.
const MAX_REQUESTS: usize = 20_000;

/// How long a request may wait for its answer (the server gives a body 5
/// s to arrive).
const ANSWER_SECS: u64 = 12;

/// What the HTTP fuzz did.
#[derive(Debug, Default)]
pub struct HttpOutcome {
    /// Requests sent.
    pub requests: usize,
    /// Answers by class: 2xx, 4xx, other (connection closed before an
    /// answer: a refused header, say).
    pub ok: usize,
    /// 4xx answers.
    pub refused: usize,
    /// Connections closed without an answer.
    pub closed: usize,
}

/// A running page server, killed when dropped.
struct Server {
    child: Child,
    addr: String,
    token: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

const ROUTES: [&str; 20] = [
    "/",
    "/app.js",
    "/style.css",
    "/api/events",
    "/api/info",
    "/api/state",
    "/api/robot",
    "/api/frame.jpg",
    "/api/observed",
    "/api/scene",
    "/api/scene/detect",
    "/api/goal",
    "/api/place",
    "/api/plan",
    "/api/run",
    "/api/run/confirm",
    "/api/stop",
    "/api/control",
    "/api/run/log.csv",
    "/api/run/result.json",
];

const METHODS: [&str; 8] = [
    "GET", "POST", "PUT", "DELETE", "PATCH", "OPTIONS", "HEAD", "BREW",
];

/// Values a body's number becomes.
const NUMBERS: [&str; 14] = [
    "0",
    "-1",
    "3",
    "1e308",
    "-1e308",
    "18446744073709551616",
    "1e-320",
    "NaN",
    "\"NaN\"",
    "null",
    "true",
    "\"x\"",
    "[]",
    "{}",
];

/// Starts the server on the roadmap `rm` and reads its address and token.
fn start(app: &Path, work: &Path, rm: &Path) -> Result<Server> {
    let mut child = Command::new(app)
        .args(["ui", "--roadmap"])
        .arg(rm)
        .arg("--scene")
        .arg(work.join("scene.json"))
        .args(["--port", "0", "--speed", "50", "--start", "3"])
        .current_dir(work)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("cannot start planner-app ui")?;
    let stdout = child.stdout.take().context("the server's output")?;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx
        .recv_timeout(Duration::from_secs(60))
        .context("the server did not say where it listens within 60 s")?;
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .with_context(|| format!("no address in {line:?}"))?;
    let (base, token) = url
        .split_once("/?token=")
        .with_context(|| format!("no token in {line:?}"))?;
    Ok(Server {
        child,
        addr: base.trim_start_matches("http://").to_owned(),
        token: token.to_owned(),
    })
}

/// One request's answer: its status (0: the connection closed without
/// one), or `None` when it waited past [`ANSWER_SECS`]. With `hang_up`,
/// the sending side is closed after the request (a short body then ends
/// at once, as a broken client's does; without it the server's body
/// timeout ends it).
fn send(addr: &str, request: &[u8], stream: bool, hang_up: bool) -> Result<Option<u16>> {
    let mut c = TcpStream::connect(addr).with_context(|| format!("cannot connect to {addr}"))?;
    c.set_read_timeout(Some(Duration::from_secs(ANSWER_SECS)))?;
    c.set_write_timeout(Some(Duration::from_secs(ANSWER_SECS)))?;
    // A write the server refused midway (it closed on a bad header) is
    // an answer too: read what it said.
    let _ = c.write_all(request);
    if hang_up {
        let _ = c.shutdown(std::net::Shutdown::Write);
    }
    let mut answer = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match c.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                answer.extend_from_slice(&buf[..n]);
                // The event stream never ends: its status line is enough.
                if stream && answer.windows(4).any(|w| w == b"\r\n\r\n") {
                    break;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return Ok(None);
            }
            Err(_) => break,
        }
    }
    let text = String::from_utf8_lossy(&answer);
    Ok(Some(
        text.split_whitespace()
            .nth(1)
            .and_then(|c| c.parse().ok())
            .unwrap_or(0),
    ))
}

/// A page's event stream, held open for the run: its secret id.
fn open_page(server: &Server) -> Result<(String, TcpStream)> {
    let mut c = TcpStream::connect(&server.addr)?;
    c.set_read_timeout(Some(Duration::from_secs(30)))?;
    write!(
        c,
        "GET /api/events?token={} HTTP/1.1\r\nHost: {}\r\n\r\n",
        server.token, server.addr
    )?;
    let mut r = BufReader::new(c.try_clone()?);
    let mut line = String::new();
    for _ in 0..200 {
        line.clear();
        r.read_line(&mut line)?;
        // The hello: {"type":"hello","client":"<32 hex digits>",...}
        if let Some(data) = line.strip_prefix("data: ")
            && let Some((_, rest)) = data.split_once("\"client\":\"")
            && let Some((id, _)) = rest.split_once('"')
        {
            return Ok((id.to_owned(), c));
        }
    }
    bail!("the event stream sent no hello")
}

/// A hostile request.
fn request(rng: &mut Rng, server: &Server, page: &str) -> (Vec<u8>, bool) {
    let route = rng.pick(&ROUTES);
    let method = if rng.below(3) == 0 {
        rng.pick(&METHODS)
    } else if matches!(route, "/api/scene") {
        rng.pick(&["GET", "PUT"])
    } else if route.starts_with("/api/")
        && !route.contains('.')
        && !matches!(
            route,
            "/api/events" | "/api/info" | "/api/state" | "/api/robot" | "/api/observed"
        )
    {
        "POST"
    } else {
        "GET"
    };
    let mut path = route.to_owned();
    match rng.below(16) {
        0 => path.push_str("/%2e%2e/%00"),
        1 => path.push_str(&"x".repeat(rng.below(20_000))),
        2 => path = format!("{path}?token={}", server.token),
        3 => path = format!("{path}?token=&token={}", "0".repeat(32)),
        _ => {}
    }
    // Most requests are the page's own, so that the handlers behind the
    // guard see most of the hostile bodies; the rest lie about one thing.
    let host = match rng.below(20) {
        0 => "evil.example".to_owned(),
        1 => format!(
            "evil.example:{}",
            server.addr.rsplit(':').next().unwrap_or("1")
        ),
        2 => String::new(),
        3 => "[::1".to_owned(),
        _ => server.addr.clone(),
    };
    let mut headers = String::new();
    if rng.below(30) != 0 {
        headers.push_str(&format!("Host: {host}\r\n"));
    }
    match rng.below(20) {
        0 => headers.push_str("Origin: http://evil.example\r\n"),
        1 | 2 => headers.push_str(&format!("Origin: http://{}\r\n", server.addr)),
        3 => headers.push_str("Origin: null\r\n"),
        _ => {}
    }
    match rng.below(16) {
        0 => {}
        1 => headers.push_str(&format!("x-kspace-token: {}\r\n", "f".repeat(32))),
        2 => headers.push_str("x-kspace-token: \r\n"),
        _ => headers.push_str(&format!("x-kspace-token: {}\r\n", server.token)),
    }
    match rng.below(8) {
        0 => {}
        1 => headers.push_str(&format!("x-client: {}\r\n", "a".repeat(rng.below(200)))),
        2 => headers.push_str("x-client: 1\r\n"),
        _ => headers.push_str(&format!("x-client: {page}\r\n")),
    }
    match rng.below(16) {
        0 => {}
        1 => headers.push_str("content-type: text/plain\r\n"),
        2 => headers.push_str("content-type: application/json; charset=\u{1}\r\n"),
        _ => headers.push_str("content-type: application/json\r\n"),
    }
    let body = body(rng, route);
    let length = match rng.below(24) {
        0 => Some(body.len() + 100),
        1 => Some(usize::MAX),
        2 => None,
        _ => Some(body.len()),
    };
    if let Some(n) = length {
        headers.push_str(&format!("content-length: {n}\r\n"));
    }
    headers.push_str("connection: close\r\n");
    let mut req = format!("{method} {path} HTTP/1.1\r\n{headers}\r\n").into_bytes();
    req.extend_from_slice(&body);
    (req, route == "/api/events")
}

/// A body for `route`: its JSON, with hostile values, depth or bytes.
fn body(rng: &mut Rng, route: &str) -> Vec<u8> {
    let n = |rng: &mut Rng| rng.pick(&NUMBERS).to_owned();
    let json = match route {
        "/api/goal" if rng.below(2) == 0 => format!(r#"{{"x": {}, "y": {}}}"#, n(rng), n(rng)),
        "/api/goal" | "/api/place" => format!(r#"{{"node": {}}}"#, n(rng)),
        "/api/plan" => format!(r#"{{"roadmap": {}}}"#, n(rng)),
        "/api/run" => format!(r#"{{"confirm": {}}}"#, n(rng)),
        "/api/scene" => format!(
            r#"{{"image_size": [640, 480], "safety_margin_px": {}, "obstacles": [{{"type": "rectangle", "center": [{}, 200], "size": [{}, 40], "angle_deg": {}}}]}}"#,
            n(rng),
            n(rng),
            n(rng),
            n(rng)
        ),
        _ => "{}".to_owned(),
    };
    let mut bytes = json.into_bytes();
    match rng.below(10) {
        0 => bytes = "[".repeat(100_000).into_bytes(),
        1 => bytes.truncate(rng.below(bytes.len().max(1))),
        2 => bytes.extend_from_slice(&[0xFF, 0xFE, 0x00, 0xC3]),
        3 => bytes = format!(r#"{{"x": "{}"}}"#, "a".repeat(200_000)).into_bytes(),
        _ => {}
    }
    bytes
}

/// Runs the HTTP fuzz against `app`'s page for `secs` seconds from `seed`.
pub fn run(root: &Path, app: &Path, secs: u64, seed: u64) -> Result<HttpOutcome> {
    let work = root.join("target/fuzz/http");
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).with_context(|| format!("cannot create {}", work.display()))?;
    let rm = work.join("rm.kspr");
    for step in [
        vec![
            "dataset", "collect", "--small", "--frames", "600", "--out", "ds",
        ],
        vec![
            "roadmap",
            "build",
            "--metric",
            "image",
            "--k",
            "6",
            "--dataset",
            "ds",
            "--out",
            "rm.kspr",
        ],
    ] {
        let out = Command::new(app)
            .args(&step)
            .current_dir(&work)
            .output()
            .context("cannot start planner-app")?;
        if !out.status.success() {
            bail!(
                "making the HTTP fuzz's roadmap: planner-app {} failed:\n{}",
                step.join(" "),
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
    let mut server = start(app, &work, &rm)?;
    let (page, _stream) = open_page(&server)?;
    let health = format!(
        "GET /api/info HTTP/1.1\r\nHost: {}\r\nx-kspace-token: {}\r\nconnection: close\r\n\r\n",
        server.addr, server.token
    );
    let mut rng = Rng(seed | 1);
    let deadline = Instant::now() + Duration::from_secs(secs);
    let mut o = HttpOutcome::default();
    while Instant::now() < deadline && o.requests < MAX_REQUESTS {
        let (req, stream) = request(&mut rng, &server, &page);
        o.requests += 1;
        let finding = |what: &str| {
            let dir = root.join("target/fuzz/artifacts/http");
            std::fs::create_dir_all(&dir).ok();
            let saved = dir.join(format!("finding-{seed}-{}.http", o.requests));
            std::fs::write(&saved, &req).ok();
            anyhow::anyhow!(
                "the HTTP fuzz found a failure: {what} (request {} of seed {seed}, saved to {})",
                o.requests,
                saved.display()
            )
        };
        let hang_up = rng.below(40) != 0;
        match send(&server.addr, &req, stream, hang_up)? {
            None => return Err(finding(&format!("no answer within {ANSWER_SECS} s"))),
            Some(500..=599) => return Err(finding("a 5xx answer")),
            Some(0) => o.closed += 1,
            Some(200..=299) => o.ok += 1,
            Some(_) => o.refused += 1,
        }
        if o.requests % 50 == 0 {
            if let Some(status) = server.child.try_wait()? {
                return Err(finding(&format!("the server exited ({status})")));
            }
            if send(&server.addr, health.as_bytes(), false, true)? != Some(200) {
                return Err(finding("the server stopped answering its health check"));
            }
        }
    }
    if let Some(status) = server.child.try_wait()? {
        bail!("the page server exited during the HTTP fuzz ({status})");
    }
    // Ctrl-C's way out: the server stops any run and exits cleanly.
    let _ = Command::new("kill")
        .args(["-INT", &server.child.id().to_string()])
        .status();
    let t0 = Instant::now();
    while server.child.try_wait()?.is_none() {
        if t0.elapsed() > Duration::from_secs(20) {
            bail!("the page server did not stop within 20 s of Ctrl-C after the HTTP fuzz");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(o)
}
