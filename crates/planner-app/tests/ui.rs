//! `planner-app ui` end to end on a small simulated dataset: the API's
//! answers to bad input and to two pages, and the page itself in a real
//! headless browser (Debian's chromium driven through chromedriver's
//! WebDriver): draw an obstacle, save the scene, plan and see the path,
//! run and watch the error plot advance, stop and find the arm at rest,
//! a second page that only watches, and the server killed mid-run.
//!
//! The browser test needs `/usr/bin/chromedriver` (`apt-get install
//! chromium chromium-driver`; `cargo xtask test` installs them). Without
//! it the test says so and passes, unless `KSPACE_REQUIRE_BROWSER=1`
//! (set by `cargo xtask test`), when it fails.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

mod support;

/// A running `planner-app ui` on a fresh small dataset.
struct Ui {
    child: Child,
    /// `http://127.0.0.1:PORT`, without the token.
    url: String,
    /// The session token the server printed.
    token: String,
    /// The address the server printed, token included: what a user opens.
    page_url: String,
    dir: tempfile::TempDir,
}

/// The session token of each server the tests started, by its address
/// (`call` sends it with every request to that server).
static TOKENS: std::sync::Mutex<Vec<(String, String)>> = std::sync::Mutex::new(Vec::new());

fn token_for(url: &str) -> Option<String> {
    TOKENS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .iter()
        .find(|(base, _)| url.starts_with(base.as_str()))
        .map(|(_, t)| t.clone())
}

impl Drop for Ui {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_ui(extra: &[&str]) -> Ui {
    let dir = tempfile::tempdir().expect("tempdir");
    support::small_image_roadmap(dir.path());
    serve_ui(dir, &[&["--start", "3"], extra].concat())
}

/// `planner-app ui` on the roadmap already in `dir`.
fn serve_ui(dir: tempfile::TempDir, extra: &[&str]) -> Ui {
    let d = |p: &str| dir.path().join(p).display().to_string();
    let mut child = Command::new(env!("CARGO_BIN_EXE_planner-app"))
        .args([
            "ui",
            "--roadmap",
            &d("image.kspr"),
            "--scene",
            &d("scene.json"),
            "--port",
            "0",
        ])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("starts");
    let stdout = child.stdout.take().expect("piped");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the server says where it listens");
    let page_url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .to_owned();
    let (base, token) = page_url
        .split_once("/?token=")
        .unwrap_or_else(|| panic!("no session token in {line:?}"));
    let (url, token) = (base.to_owned(), token.to_owned());
    assert_eq!(token.len(), 32, "a 128-bit token: {page_url}");
    TOKENS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .push((url.clone(), token.clone()));
    Ui {
        child,
        url,
        token,
        page_url,
        dir,
    }
}

/// An API call as the page makes it (the session token, JSON bodies):
/// the status and the JSON answer.
fn call(method: &str, url: &str, client: Option<&str>, body: Option<&str>) -> (u16, Value) {
    let mut req = ureq::request(method, url).timeout(Duration::from_secs(30));
    if let Some(t) = token_for(url) {
        req = req.set("x-kspace-token", &t);
    }
    if let Some(c) = client {
        req = req.set("x-client", c);
    }
    if method != "GET" {
        req = req.set("content-type", "application/json");
    }
    let res = match body {
        Some(b) => req.send_string(b),
        None => req.call(),
    };
    let resp = match res {
        Ok(r) => r,
        Err(ureq::Error::Status(_, r)) => r,
        Err(e) => panic!("{method} {url}: {e}"),
    };
    let status = resp.status();
    let text = resp.into_string().expect("a body");
    (
        status,
        serde_json::from_str(&text).unwrap_or(Value::String(text)),
    )
}

/// A page's event stream, opened: its secret id and the reader (dropping
/// it is the page going away).
fn open_page(url: &str) -> (String, impl BufRead) {
    let token = token_for(url).unwrap_or_default();
    let resp = ureq::get(&format!("{url}/api/events?token={token}"))
        .call()
        .expect("events");
    let mut r = BufReader::new(resp.into_reader());
    let mut line = String::new();
    loop {
        line.clear();
        r.read_line(&mut line).expect("an event");
        if let Some(data) = line.strip_prefix("data: ") {
            let v: Value = serde_json::from_str(data).expect("json");
            assert_eq!(v["type"], "hello", "{v}");
            return (v["client"].as_str().expect("an id").to_owned(), r);
        }
    }
}

fn wait_for(what: &str, secs: u64, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(
            t0.elapsed().as_secs() < secs,
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Reads a page's event stream until `n` `step` events have come, at
/// most `secs` (the stream's keep-alives come every half second).
fn wait_for_steps(page: &mut impl BufRead, n: usize, secs: u64) {
    let t0 = Instant::now();
    let (mut seen, mut line) = (0, String::new());
    while seen < n {
        assert!(
            t0.elapsed().as_secs() < secs,
            "{seen} of {n} steps in {secs} s"
        );
        line.clear();
        page.read_line(&mut line).expect("an event");
        if line.starts_with("data: ") && line.contains("\"type\":\"step\"") {
            seen += 1;
        }
    }
}

/// Whether `/api/robot`'s answer shows a joint moving.
fn moving(robot: &Value) -> bool {
    robot["qdot_rad_s"]
        .as_array()
        .is_some_and(|q| q.iter().any(|v| v.as_f64().is_some_and(|v| v.abs() > 1e-3)))
}

/// The recorded tool tip nearest to `p` (a goal a click there picks).
fn goal_near(url: &str, p: [f64; 2]) -> [f64; 2] {
    let (_, info) = call("GET", &format!("{url}/api/info"), None, None);
    let mut best = ([0.0, 0.0], f64::INFINITY);
    for q in info["coverage"].as_array().expect("coverage") {
        let (x, y) = (q[0].as_f64().expect("x"), q[1].as_f64().expect("y"));
        let d = (x - p[0]).hypot(y - p[1]);
        if d < best.1 {
            best = ([x, y], d);
        }
    }
    best.0
}

/// Where the test's goal is clicked, image pixels: right of the start.
const GOAL_AT: [f64; 2] = [470.0, 330.0];

#[test]
fn the_api_refuses_bad_input_and_stops_when_the_controller_leaves() {
    let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/worlds/box.json");
    let ui = start_ui(&["--world", &world.display().to_string()]);
    let u = |p: &str| format!("{}{p}", ui.url);
    let (controller, page) = open_page(&ui.url);
    let (watcher, watching) = open_page(&ui.url);

    // A malformed scene is refused and changes nothing.
    let (s, v) = call(
        "PUT",
        &u("/api/scene"),
        Some(controller.as_str()),
        Some("{\"image_size\": [640"),
    );
    assert_eq!(s, 400, "{v}");
    assert!(
        v["error"]
            .as_str()
            .is_some_and(|e| e.contains("not changed")),
        "{v}"
    );
    let (s, v) = call(
        "PUT",
        &u("/api/scene"),
        Some(controller.as_str()),
        Some(r#"{"image_size": [320, 240], "safety_margin_px": 0, "obstacles": []}"#),
    );
    assert_eq!(s, 400, "{v}");
    assert!(
        v["error"].as_str().is_some_and(|e| e.contains("640x480")),
        "{v}"
    );
    assert!(
        !ui.dir.path().join("scene.json").exists(),
        "nothing was saved"
    );

    // The world's box is proposed from the frame, as a valid scene.
    let (s, v) = call(
        "POST",
        &u("/api/scene/detect"),
        Some(controller.as_str()),
        None,
    );
    assert_eq!(s, 200, "{v}");
    let proposed = v["obstacles"].as_array().expect("obstacles").clone();
    assert_eq!(proposed.len(), 1, "the one box of the world: {v}");
    let scene = json!({"image_size": [640, 480], "safety_margin_px": 5, "obstacles": proposed});
    let (s, v) = call(
        "PUT",
        &u("/api/scene"),
        Some(controller.as_str()),
        Some(&scene.to_string()),
    );
    assert_eq!(s, 200, "{v}");
    let saved = std::fs::read_to_string(ui.dir.path().join("scene.json")).expect("saved");
    let saved = collision_polygon::Scene::from_json(&saved).expect("a valid scene");
    assert_eq!(saved.obstacles.len(), 1);
    // A scene file must not block the run below: back to an empty one.
    let empty = r#"{"image_size": [640, 480], "safety_margin_px": 0, "obstacles": []}"#;
    let (s, _) = call(
        "PUT",
        &u("/api/scene"),
        Some(controller.as_str()),
        Some(empty),
    );
    assert_eq!(s, 200);

    // A goal outside the dataset's coverage.
    let (s, v) = call(
        "POST",
        &u("/api/goal"),
        Some(controller.as_str()),
        Some(r#"{"x": 2, "y": 2}"#),
    );
    assert_eq!(s, 422, "{v}");
    assert!(
        v["error"].as_str().is_some_and(|e| e.contains("coverage")),
        "{v}"
    );

    // The second page watches: its changes are refused, its stop is not.
    let goal = goal_near(&ui.url, GOAL_AT);
    let pick = json!({"x": goal[0], "y": goal[1]}).to_string();
    let (s, v) = call("POST", &u("/api/goal"), Some(watcher.as_str()), Some(&pick));
    assert_eq!(s, 409, "{v}");
    assert!(
        v["error"]
            .as_str()
            .is_some_and(|e| e.contains("another page")),
        "{v}"
    );
    let (s, _) = call(
        "POST",
        &u("/api/goal"),
        Some(controller.as_str()),
        Some(&pick),
    );
    assert_eq!(s, 200);
    let (s, v) = call("POST", &u("/api/plan"), Some(watcher.as_str()), Some("{}"));
    assert_eq!(s, 409, "{v}");
    let (s, v) = call("POST", &u("/api/run"), Some(controller.as_str()), None);
    assert_eq!(s, 422, "no plan yet: {v}");
    let (s, v) = call(
        "POST",
        &u("/api/plan"),
        Some(controller.as_str()),
        Some("{\"roadmap\": 7}"),
    );
    assert_eq!(s, 400, "{v}");
    let (s, v) = call(
        "POST",
        &u("/api/plan"),
        Some(controller.as_str()),
        Some("{}"),
    );
    assert_eq!(s, 200, "{v}");
    assert!(
        v["waypoints"].as_array().is_some_and(|w| w.len() >= 2),
        "{v}"
    );

    // The controlling page goes away mid-run: the arm stops and rests.
    let (s, v) = call("POST", &u("/api/run"), Some(controller.as_str()), None);
    assert_eq!(s, 200, "{v}");
    let (s, v) = call("POST", &u("/api/run"), Some(controller.as_str()), None);
    assert_eq!(s, 409, "one run at a time: {v}");
    wait_for("the arm to move", 30, || {
        let (_, r) = call("GET", &u("/api/robot"), None, None);
        r["running"] == true && moving(&r)
    });
    drop(page);
    wait_for("the run to stop", 30, || {
        let (_, r) = call("GET", &u("/api/robot"), None, None);
        r["running"] == false
    });
    let (_, r) = call("GET", &u("/api/robot"), None, None);
    assert_eq!(r["at_rest"], true, "{r}");
    let (_, st) = call("GET", &u("/api/state"), None, None);
    let last = &st["last_run"];
    assert_eq!(last["success"], false, "{st}");
    assert!(
        last["failure"]
            .as_str()
            .is_some_and(|f| f.contains("stopped")),
        "{st}"
    );
    assert!(
        last["final_qdot_rad_s"]
            .as_array()
            .is_some_and(|q| q.iter().all(|v| v.as_f64().is_some_and(|v| v.abs() < 1e-6))),
        "{st}"
    );
    // Control is free now: the watcher takes it.
    let (s, _) = call("POST", &u("/api/control"), Some(watcher.as_str()), None);
    assert_eq!(s, 200);
    // The log is there to download.
    let (s, csv) = call("GET", &u("/api/run/log.csv"), None, None);
    assert_eq!(s, 200);
    assert!(
        csv.as_str().is_some_and(|c| c.starts_with("t_secs,")),
        "{csv}"
    );
    drop(watching);
}

// ----- the browser -----

const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

/// A headless Chromium session through chromedriver.
struct Browser {
    driver: Child,
    base: String,
    session: String,
    _profile: tempfile::TempDir,
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = ureq::delete(&format!("{}/session/{}", self.base, self.session)).call();
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

type Step<T> = Result<T, String>;

impl Browser {
    fn start(chromedriver: &Path) -> Browser {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let driver = Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts");
        let base = format!("http://127.0.0.1:{port}");
        let t0 = Instant::now();
        loop {
            if let Ok(r) = ureq::get(&format!("{base}/status")).call()
                && r.into_json::<Value>()
                    .is_ok_and(|v| v["value"]["ready"] == true)
            {
                break;
            }
            assert!(t0.elapsed().as_secs() < 30, "chromedriver did not start");
            std::thread::sleep(Duration::from_millis(100));
        }
        let profile = tempfile::tempdir().expect("tempdir");
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": std::env::var("KSPACE_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into()),
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                         "--disable-quic", "--no-first-run", "--disable-background-networking",
                         "--disable-component-update", "--disable-sync", "--window-size=1400,1100",
                         format!("--user-data-dir={}", profile.path().display())],
            }
        }}});
        let v: Value = ureq::post(&format!("{base}/session"))
            .send_json(caps)
            .map_err(|e| match e {
                ureq::Error::Status(_, r) => r.into_string().unwrap_or_default(),
                e => e.to_string(),
            })
            .expect("a session")
            .into_json()
            .expect("json");
        let session = v["value"]["sessionId"]
            .as_str()
            .expect("a session id")
            .to_owned();
        Browser {
            driver,
            base,
            session,
            _profile: profile,
        }
    }

    fn cmd(&self, method: &str, path: &str, body: Option<Value>) -> Step<Value> {
        let url = format!("{}/session/{}{path}", self.base, self.session);
        let req = ureq::request(method, &url).timeout(Duration::from_secs(60));
        let res = match body {
            Some(b) => req.send_json(b),
            None => req.call(),
        };
        match res {
            Ok(r) => r
                .into_json::<Value>()
                .map(|v| v["value"].clone())
                .map_err(|e| e.to_string()),
            Err(ureq::Error::Status(code, r)) => Err(format!(
                "{method} {path}: {code} {}",
                r.into_string().unwrap_or_default()
            )),
            Err(e) => Err(format!("{method} {path}: {e}")),
        }
    }

    fn goto(&self, url: &str) -> Step<()> {
        self.cmd("POST", "/url", Some(json!({ "url": url })))
            .map(drop)
    }

    fn find(&self, css: &str) -> Step<String> {
        let v = self.cmd(
            "POST",
            "/element",
            Some(json!({"using": "css selector", "value": css})),
        )?;
        v[ELEMENT]
            .as_str()
            .map(str::to_owned)
            .ok_or_else(|| format!("no element {css}"))
    }

    fn click(&self, css: &str) -> Step<()> {
        let id = self.find(css)?;
        self.cmd("POST", &format!("/element/{id}/click"), Some(json!({})))
            .map(drop)
    }

    fn js(&self, script: &str) -> Step<Value> {
        self.cmd(
            "POST",
            "/execute/sync",
            Some(json!({"script": script, "args": []})),
        )
    }

    fn text(&self, css: &str) -> Step<String> {
        let v = self.js(&format!(
            "return document.querySelector({css:?}).textContent;"
        ))?;
        Ok(v.as_str().unwrap_or_default().to_owned())
    }

    /// Waits until `script` returns something truthy; returns it.
    fn until(&self, what: &str, secs: u64, script: &str) -> Step<Value> {
        let t0 = Instant::now();
        loop {
            let v = self.js(script)?;
            let truthy = match &v {
                Value::Null => false,
                Value::Bool(b) => *b,
                Value::Number(n) => n.as_f64() != Some(0.0),
                Value::String(s) => !s.is_empty(),
                _ => true,
            };
            if truthy {
                return Ok(v);
            }
            if t0.elapsed().as_secs() >= secs {
                let message = self.text("#message").unwrap_or_default();
                return Err(format!(
                    "timed out after {secs} s waiting for {what}; the page says {message:?}"
                ));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The viewport position of image pixel `p` on the canvas.
    fn on_canvas(&self, p: [f64; 2]) -> Step<(i64, i64)> {
        let r = self.js(
            "const v = document.getElementById('view'); const r = v.getBoundingClientRect(); return [r.left, r.top, r.width / v.width, r.height / v.height];",
        )?;
        let f = |i: usize| r[i].as_f64().ok_or("no canvas rectangle");
        Ok((
            (f(0)? + p[0] * f(2)?).round() as i64,
            (f(1)? + p[1] * f(3)?).round() as i64,
        ))
    }

    /// Real mouse input: press at `from`, move, release at `to` (image
    /// pixels on the canvas); a click when they are the same.
    fn drag(&self, from: [f64; 2], to: [f64; 2]) -> Step<()> {
        let (x0, y0) = self.on_canvas(from)?;
        let (x1, y1) = self.on_canvas(to)?;
        let actions = json!({"actions": [{
            "type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"},
            "actions": [
                {"type": "pointerMove", "duration": 0, "origin": "viewport", "x": x0, "y": y0},
                {"type": "pointerDown", "button": 0},
                {"type": "pointerMove", "duration": 150, "origin": "viewport", "x": (x0 + x1) / 2, "y": (y0 + y1) / 2},
                {"type": "pointerMove", "duration": 150, "origin": "viewport", "x": x1, "y": y1},
                {"type": "pointerUp", "button": 0}
            ]
        }]});
        self.cmd("POST", "/actions", Some(actions))?;
        self.cmd("DELETE", "/actions", None).map(drop)
    }

    fn screenshot(&self, path: &Path) -> Step<()> {
        use base64::Engine as _;
        let v = self.cmd("GET", "/screenshot", None)?;
        let png = base64::engine::general_purpose::STANDARD
            .decode(v.as_str().ok_or("no screenshot")?)
            .map_err(|e| e.to_string())?;
        std::fs::write(path, png).map_err(|e| e.to_string())
    }
}

fn chromedriver() -> Option<PathBuf> {
    let p = PathBuf::from(
        std::env::var("KSPACE_CHROMEDRIVER").unwrap_or_else(|_| "/usr/bin/chromedriver".into()),
    );
    if p.exists() {
        return Some(p);
    }
    assert!(
        std::env::var("KSPACE_REQUIRE_BROWSER").is_err(),
        "KSPACE_REQUIRE_BROWSER is set and {} is missing (apt-get install chromium chromium-driver)",
        p.display()
    );
    eprintln!(
        "skipping the browser test: {} is missing (apt-get install chromium chromium-driver)",
        p.display()
    );
    None
}

/// Where the obstacle is drawn, image pixels: across the direct route to
/// the goal the test picks (so the lazy search invalidates edges), clear
/// of the start and goal poses.
const BOX_FROM: [f64; 2] = [403.0, 312.0];
const BOX_TO: [f64; 2] = [425.0, 338.0];

/// Screenshots of the flow's stages into `$KSPACE_UI_SHOTS`, when set
/// (to look at the page, or for the docs).
fn shot(b: &Browser, name: &str) -> Step<()> {
    match std::env::var_os("KSPACE_UI_SHOTS") {
        Some(dir) => b.screenshot(&Path::new(&dir).join(format!("{name}.png"))),
        None => Ok(()),
    }
}

fn page_flow(b: &Browser, ui: &mut Ui) -> Step<()> {
    b.goto(&ui.page_url)?;
    b.until(
        "the page to connect and control the robot",
        30,
        "return window.kspace && kspace.connected && kspace.controller === kspace.seat && kspace.drawn.frames > 0;",
    )?;
    let role = b.text("#role")?;
    if !role.contains("controls") {
        return Err(format!("the role reads {role:?}"));
    }

    // Draw a rectangle with the mouse, then save the scene.
    b.click("input[value=rectangle]")?;
    b.drag(BOX_FROM, BOX_TO)?;
    let rows = b.js("return document.querySelectorAll('#obstacles tbody tr').length;")?;
    if rows != json!(1) {
        return Err(format!("{rows} obstacles listed after drawing one"));
    }
    b.click("#save-scene")?;
    b.until(
        "the scene to be saved",
        20,
        "return document.getElementById('scene-status').textContent.includes('saved to');",
    )?;
    let saved =
        std::fs::read_to_string(ui.dir.path().join("scene.json")).map_err(|e| e.to_string())?;
    let scene = collision_polygon::Scene::from_json(&saved).map_err(|e| e.to_string())?;
    match scene.obstacles.as_slice() {
        [o] => match &o.shape {
            collision_polygon::Shape::Rectangle { center, size, .. } => {
                let want_c = [
                    (BOX_FROM[0] + BOX_TO[0]) / 2.0,
                    (BOX_FROM[1] + BOX_TO[1]) / 2.0,
                ];
                let want_s = [BOX_TO[0] - BOX_FROM[0], BOX_TO[1] - BOX_FROM[1]];
                let off = (center[0] - want_c[0])
                    .abs()
                    .max((center[1] - want_c[1]).abs());
                let off_s = (size[0] - want_s[0]).abs().max((size[1] - want_s[1]).abs());
                if off > 3.0 || off_s > 4.0 {
                    return Err(format!(
                        "saved rectangle {center:?} {size:?}, drawn {want_c:?} {want_s:?}"
                    ));
                }
            }
            other => return Err(format!("saved {other:?}, drawn a rectangle")),
        },
        other => return Err(format!("saved {} obstacles, drew 1", other.len())),
    }

    // A malformed scene from a file is refused; the saved one stays.
    let bad = ui.dir.path().join("bad-scene.json");
    std::fs::write(
        &bad,
        "{\"image_size\": [640, 480], \"obstacles\": [{\"type\": \"circle\"}]}",
    )
    .map_err(|e| e.to_string())?;
    let input = b.find("#load-scene")?;
    b.cmd(
        "POST",
        &format!("/element/{input}/value"),
        Some(json!({"text": bad.display().to_string()})),
    )?;
    b.until(
        "the page to refuse the malformed scene",
        20,
        "return document.getElementById('message').textContent.includes('not changed');",
    )?;
    if std::fs::read_to_string(ui.dir.path().join("scene.json")).map_err(|e| e.to_string())?
        != saved
    {
        return Err("a refused scene replaced the saved one".into());
    }

    // Pick the goal with a click, plan, and see the path drawn.
    b.click("input[value=goal]")?;
    let goal = goal_near(&ui.url, GOAL_AT);
    b.drag(goal, goal)?;
    b.until(
        "the goal to be picked",
        20,
        "return kspace.state && kspace.state.goal;",
    )?;
    b.click("#plan")?;
    b.until(
        "the path to be drawn",
        60,
        "return kspace.state && kspace.state.plan && kspace.drawn.pathSegments > 0;",
    )?;
    let info = b.text("#plan-info")?;
    if !(info.contains("waypoints") && info.contains("edges checked") && info.contains(" ms")) {
        return Err(format!("the plan's line reads {info:?}"));
    }
    let blocked = b.js("return kspace.state.plan.checked.filter((e) => e[4] === 1).length;")?;
    if blocked.as_u64().unwrap_or(0) == 0 {
        return Err(format!(
            "the drawn obstacle blocked no checked edge: {info:?}"
        ));
    }
    // The path's colour is on the canvas at its waypoints' tool tips.
    let hits = b.js("const c = document.getElementById('view').getContext('2d');
         return kspace.state.plan.waypoints.filter((w) => {
           const [x, y] = w[w.length - 1];
           const d = c.getImageData(Math.round(x), Math.round(y), 1, 1).data;
           return Math.abs(d[0] - 0) + Math.abs(d[1] - 229) + Math.abs(d[2] - 255) < 90;
         }).length;")?;
    if hits.as_u64().unwrap_or(0) == 0 {
        return Err("no waypoint of the path shows the path's colour on the canvas".into());
    }
    shot(b, "planned")?;

    // A second page watches.
    let first = b.cmd("GET", "/window", None)?;
    let second = b.cmd("POST", "/window/new", Some(json!({"type": "tab"})))?;
    b.cmd("POST", "/window", Some(json!({"handle": second["handle"]})))?;
    b.goto(&ui.page_url)?;
    b.until(
        "the second page to connect",
        30,
        "return window.kspace && kspace.connected;",
    )?;
    let role = b.text("#role")?;
    let plan_disabled = b.js("return document.getElementById('plan').disabled;")?;
    if !role.contains("watching") || plan_disabled != json!(true) {
        return Err(format!(
            "the second page reads {role:?}, plan disabled {plan_disabled}"
        ));
    }
    b.cmd("DELETE", "/window", None)?;
    b.cmd("POST", "/window", Some(json!({"handle": first})))?;

    // Run, watch the error plot advance, stop.
    b.click("#run")?;
    b.until(
        "the error plot to start",
        30,
        "return kspace.errorSeries.length >= 5;",
    )?;
    let n1 = b
        .js("return kspace.errorSeries.length;")?
        .as_u64()
        .unwrap_or(0);
    b.until(
        "the error plot to advance",
        20,
        &format!("return kspace.errorSeries.length > {n1};"),
    )?;
    shot(b, "running")?;
    b.click("#stop")?;
    b.until(
        "the run to end",
        20,
        "return document.getElementById('run-info').textContent.includes('run ended');",
    )?;
    shot(b, "stopped")?;
    let ended = b.text("#run-info")?;
    if !ended.contains("stopped from the page") || !ended.contains("the arm is at rest") {
        return Err(format!("the run's line reads {ended:?}"));
    }
    let (_, robot) = call("GET", &format!("{}/api/robot", ui.url), None, None);
    let still = robot["qdot_rad_s"]
        .as_array()
        .is_some_and(|q| q.iter().all(|v| v.as_f64().is_some_and(|v| v.abs() < 1e-6)));
    if robot["running"] != false || robot["at_rest"] != true || !still {
        return Err(format!("after stop the simulator reports {robot}"));
    }

    // Plan again from where the arm stopped, run, and kill the server.
    b.click("#plan")?;
    b.until(
        "the second plan",
        60,
        "return kspace.state && kspace.state.plan_is_current;",
    )?;
    b.click("#run")?;
    b.until(
        "the second run to start",
        30,
        "return kspace.errorSeries.length >= 3;",
    )?;
    let _ = ui.child.kill();
    let _ = ui.child.wait();
    b.until(
        "the page to say the connection is lost",
        30,
        "return document.getElementById('message').textContent.includes('Lost the connection');",
    )?;
    // A reply already on its way (the run's "Running") does not hide it.
    b.until(
        "the notice to stay over a late reply",
        5,
        "say('Running: STOP zeroes the arm at once.', 'info'); return document.getElementById('message').textContent.includes('Lost the connection');",
    )?;
    Ok(())
}

#[test]
fn the_page_draws_plans_runs_and_stops_in_a_real_browser() {
    let Some(driver) = chromedriver() else {
        return;
    };
    let mut ui = start_ui(&[]);
    let browser = Browser::start(&driver);
    if let Err(e) = page_flow(&browser, &mut ui) {
        let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ui-test-failure.png");
        match browser.screenshot(&shot) {
            Ok(()) => panic!("{e}\nscreenshot: {}", shot.display()),
            Err(s) => panic!("{e}\n(no screenshot: {s})"),
        }
    }
}

/// Picks the goal near [`GOAL_AT`], plans and starts a run, from the
/// controlling page.
fn goal_plan_run(url: &str, controller: &str) {
    let u = |p: &str| format!("{url}{p}");
    let goal = goal_near(url, GOAL_AT);
    let pick = json!({"x": goal[0], "y": goal[1]}).to_string();
    for (route, body) in [
        ("/api/goal", pick.as_str()),
        ("/api/plan", "{}"),
        ("/api/run", "{}"),
    ] {
        let (s, v) = call("POST", &u(route), Some(controller), Some(body));
        assert_eq!(s, 200, "{route}: {v}");
    }
}

/// The page on a recording seen through the shipped detector, with no
/// robot that moves: it shows the recording's frames and what the
/// detector finds in them, plans from there, and a run is a rehearsal
/// whose commands are checked and logged, never sent; the simulator's
/// shortcuts are refused with a reason.
#[test]
fn the_page_rehearses_on_a_recording_seen_through_the_detector() {
    let dir = tempfile::tempdir().expect("tempdir");
    let roadmap = support::small_image_roadmap(dir.path());
    let frames = dir.path().join("frames");
    let truth = support::record_node(&roadmap, 3, 80, &frames);
    let detector =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/detector/panda-sim.pt");
    let camera = format!("frames:{}", frames.display());
    // The start is where the camera sees the arm, not a node.
    let out = Command::new(env!("CARGO_BIN_EXE_planner-app"))
        .args([
            "ui",
            "--roadmap",
            &roadmap.display().to_string(),
            "--port",
            "0",
        ])
        .args([
            "--camera",
            &camera,
            "--detector",
            &detector.display().to_string(),
        ])
        .args(["--start", "3"])
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("leave --start out"),
        "{err}"
    );
    let ui = serve_ui(
        dir,
        &[
            "--camera",
            &camera,
            "--detector",
            &detector.display().to_string(),
            "--rehearse-secs",
            "1",
        ],
    );
    let u = |p: &str| format!("{}{p}", ui.url);
    let (controller, _page) = open_page(&ui.url);

    let (_, info) = call("GET", &u("/api/info"), None, None);
    assert_eq!(info["simulated"], false, "{info}");
    assert_eq!(info["rehearsal"], true, "{info}");
    assert!(info["confirm"].is_null(), "nothing real moves: {info}");
    assert!(
        info["camera"]
            .as_str()
            .is_some_and(|c| c.starts_with("frames:")),
        "{info}"
    );

    // The frame on show is the recording's.
    let resp = ureq::get(&u("/api/frame.jpg"))
        .set("x-kspace-token", &ui.token)
        .call()
        .expect("a frame");
    assert_eq!(resp.content_type(), "image/jpeg");

    // The observed start is what the detector found, near the truth.
    let (_, st) = call("GET", &u("/api/observed"), None, None);
    assert_eq!(st["lost_sight"], false, "{st}");
    let seen = st["observed"].as_array().expect("keypoints");
    assert_eq!(seen.len(), truth.len());
    for (p, t) in seen.iter().zip(&truth) {
        let (x, y) = (p[0].as_f64().expect("x"), p[1].as_f64().expect("y"));
        assert!((x - t[0]).hypot(y - t[1]) < 8.0, "{p} vs {t:?}");
    }

    // The simulator's shortcuts are refused, with a reason.
    let (s, v) = call(
        "POST",
        &u("/api/place"),
        Some(controller.as_str()),
        Some(r#"{"node": 5}"#),
    );
    assert_eq!(s, 422, "{v}");
    assert!(
        v["error"]
            .as_str()
            .is_some_and(|e| e.contains("only the simulated arm")),
        "{v}"
    );
    let (s, v) = call(
        "POST",
        &u("/api/scene/detect"),
        Some(controller.as_str()),
        None,
    );
    assert_eq!(s, 422, "{v}");

    // Plan and rehearse.
    goal_plan_run(&ui.url, &controller);
    wait_for("the rehearsal to end", 60, || {
        call("GET", &u("/api/state"), None, None).1["running"] == false
    });
    let (_, st) = call("GET", &u("/api/state"), None, None);
    let last = &st["last_run"];
    assert!(
        last["failure"]
            .as_str()
            .is_some_and(|f| f.contains("rehearsal ended")),
        "{last}"
    );
    assert_eq!(last["rehearsal"], true);
    let (s, csv) = call("GET", &u("/api/run/log.csv"), None, None);
    assert_eq!(s, 200);
    assert!(csv.as_str().is_some_and(|c| c.lines().count() > 5), "{csv}");
    let (_, r) = call("GET", &u("/api/robot"), None, None);
    assert_eq!(r["at_rest"], true, "{r}");
    assert_eq!(r["ground_truth"], false, "{r}");
}

/// The simulated arm seen through its rendered camera and the shipped
/// detector: the observed start is the detector's, and a run servos on
/// detected keypoints until stopped, leaving the arm at rest.
#[test]
fn the_page_sees_the_simulator_through_the_detector() {
    let detector =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/detector/panda-sim.pt");
    let ui = start_ui(&[
        "--camera",
        "sim-rgb",
        "--detector",
        &detector.display().to_string(),
        // Real time: the run (about 6 s) is still going when STOP comes.
        "--speed",
        "1",
    ]);
    let u = |p: &str| format!("{}{p}", ui.url);
    let (controller, mut page) = open_page(&ui.url);
    let (_, info) = call("GET", &u("/api/info"), None, None);
    assert_eq!(info["simulated"], true, "{info}");
    assert!(
        info["camera"]
            .as_str()
            .is_some_and(|c| c.contains("rendered camera")),
        "{info}"
    );
    let roadmap = ui.dir.path().join("image.kspr");
    let rm = lazy_prm::Roadmap::<kspace_types::Sample>::load(&roadmap).expect("roadmap");
    let truth: Vec<[f64; 2]> = rm.nodes()[3].image.points().collect();
    let (_, st) = call("GET", &u("/api/state"), None, None);
    let seen = st["observed"].as_array().expect("keypoints");
    let worst = seen
        .iter()
        .zip(&truth)
        .map(|(p, t)| (p[0].as_f64().expect("x") - t[0]).hypot(p[1].as_f64().expect("y") - t[1]))
        .fold(0.0, f64::max);
    // The detector's, not the simulator's exact (0.5 px noise) keypoints.
    assert!(worst < 8.0 && worst > 0.0, "worst keypoint {worst} px off");

    goal_plan_run(&ui.url, &controller);
    // A few control steps on detected keypoints, seen on the page's event
    // stream, then STOP.
    wait_for_steps(&mut page, 5, 60);
    call("POST", &u("/api/stop"), Some(controller.as_str()), None);
    wait_for("the run to stop", 60, || {
        call("GET", &u("/api/robot"), None, None).1["running"] == false
    });
    let (_, st) = call("GET", &u("/api/state"), None, None);
    assert_eq!(
        st["last_run"]["failure"], "stopped from the page",
        "the run did not servo: {}",
        st["last_run"]
    );
    let (_, csv) = call("GET", &u("/api/run/log.csv"), None, None);
    assert!(csv.as_str().is_some_and(|c| c.lines().count() > 3), "{csv}");
    let (_, r) = call("GET", &u("/api/robot"), None, None);
    assert_eq!(r["at_rest"], true, "{r}");
}

/// One raw HTTP/1.1 request to the server at `url`, headers as given (so
/// that `Host` and `Origin` can lie): the status and the body.
fn raw(url: &str, request: &str) -> (u16, String) {
    use std::io::Write;
    let addr = url.trim_start_matches("http://");
    let mut s = std::net::TcpStream::connect(addr).expect("connects");
    s.set_read_timeout(Some(Duration::from_secs(30)))
        .expect("timeout");
    s.write_all(request.as_bytes()).expect("sends");
    let mut answer = String::new();
    let _ = s.read_to_string(&mut answer);
    let status = answer
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = answer
        .split_once("\r\n\r\n")
        .map_or(String::new(), |(_, b)| b.to_owned());
    (status, body)
}

/// A `PUT /api/scene` of `scene` with the given extra header lines.
fn put_scene_raw(url: &str, host: &str, headers: &str, scene: &str) -> (u16, String) {
    raw(
        url,
        &format!(
            "PUT /api/scene HTTP/1.1\r\nHost: {host}\r\n{headers}Content-Length: {}\r\nConnection: close\r\n\r\n{scene}",
            scene.len()
        ),
    )
}

/// Regression (hostile input round 2): a foreign web page, through DNS
/// rebinding (`Host: evil.example:PORT`), read the controlling page's id
/// from the event stream, overwrote the `--scene` file, and planned and
/// ran; without rebinding it could still take control with an id the
/// server never issued, or post `text/plain`. Each step of that attack is
/// refused now, and the scene file stays as it was.
#[test]
fn a_foreign_page_cannot_read_or_drive_the_page() {
    let ui = start_ui(&[]);
    let u = |p: &str| format!("{}{p}", ui.url);
    let host = ui.url.trim_start_matches("http://").to_owned();
    let (controller, page) = open_page(&ui.url);
    let (watcher, watching) = open_page(&ui.url);
    let empty = r#"{"image_size": [640, 480], "safety_margin_px": 0, "obstacles": []}"#;
    let (s, _) = call(
        "PUT",
        &u("/api/scene"),
        Some(controller.as_str()),
        Some(empty),
    );
    assert_eq!(s, 200);
    let scene_file = ui.dir.path().join("scene.json");
    let before = std::fs::read(&scene_file).expect("the scene was saved");
    let hostile = r#"{"image_size": [640, 480], "safety_margin_px": 0, "obstacles": [{"type": "circle", "center": [300, 200], "radius": 100}]}"#;
    let token = format!("x-kspace-token: {}\r\n", ui.token);
    let as_controller = format!("x-client: {controller}\r\n");
    let json = "content-type: application/json\r\n";

    // The page's own request goes through: the checks below refuse what
    // differs from it, nothing else.
    let (s, b) = put_scene_raw(
        &ui.url,
        &host,
        &format!("{token}{as_controller}{json}"),
        empty,
    );
    assert_eq!(s, 200, "{b}");

    // A foreign Host, even with the token and the controller's id.
    for foreign in ["evil.example", "evil.example:1", "localhost.evil.example"] {
        let h = format!("{foreign}:{}", host.rsplit(':').next().unwrap_or("80"));
        let (s, b) = put_scene_raw(
            &ui.url,
            &h,
            &format!("{token}{as_controller}{json}"),
            hostile,
        );
        assert_eq!(s, 403, "{foreign}: {b}");
        assert!(b.contains("answers to localhost"), "{b}");
        // Nor may it read the event stream (the ids) or the state.
        let (s, _) = raw(
            &ui.url,
            &format!(
                "GET /api/events?token={} HTTP/1.1\r\nHost: {h}\r\nConnection: close\r\n\r\n",
                ui.token
            ),
        );
        assert_eq!(s, 403);
    }
    // A foreign Origin.
    let (s, b) = put_scene_raw(
        &ui.url,
        &host,
        &format!("{token}{as_controller}{json}Origin: http://evil.example:8080\r\n"),
        hostile,
    );
    assert_eq!(s, 403, "{b}");
    // No token, or a wrong one: for changes, reads and the event stream.
    let (s, b) = put_scene_raw(&ui.url, &host, &format!("{as_controller}{json}"), hostile);
    assert_eq!(s, 401, "{b}");
    assert!(b.contains("session token"), "{b}");
    let wrong = format!("x-kspace-token: {}\r\n", "0".repeat(32));
    let (s, _) = put_scene_raw(
        &ui.url,
        &host,
        &format!("{wrong}{as_controller}{json}"),
        hostile,
    );
    assert_eq!(s, 401);
    for route in ["/api/state", "/api/events", "/api/frame.jpg"] {
        let (s, _) = raw(
            &ui.url,
            &format!("GET {route} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"),
        );
        assert_eq!(s, 401, "{route}");
    }
    // A text/plain body (a form's, which needs no preflight).
    let (s, b) = put_scene_raw(
        &ui.url,
        &host,
        &format!("{token}{as_controller}content-type: text/plain\r\n"),
        hostile,
    );
    assert_eq!(s, 415, "{b}");
    // The ids: the controller's is told to it alone; others see seats.
    let (_, st) = call("GET", &u("/api/state"), None, None);
    assert!(
        !st.to_string().contains(&controller),
        "the state shows the controller's id: {st}"
    );
    let seat = st["controller"].as_u64().expect("the controller's seat");
    // A stolen seat, a watcher's own id, a phantom id: none changes anything.
    for id in [seat.to_string(), watcher.clone(), "f".repeat(32)] {
        let (s, v) = call("PUT", &u("/api/scene"), Some(id.as_str()), Some(hostile));
        assert_eq!(s, 409, "{id}: {v}");
    }
    let (s, v) = call(
        "POST",
        &u("/api/control"),
        Some("f".repeat(32).as_str()),
        None,
    );
    assert_eq!(s, 409, "a phantom id cannot take control: {v}");
    // Once the controller has gone, a phantom still cannot; a live page can.
    drop(page);
    wait_for("control to be free", 30, || {
        call("GET", &u("/api/state"), None, None).1["controller"].is_null()
    });
    let (s, _) = call("POST", &u("/api/control"), Some(controller.as_str()), None);
    assert_eq!(s, 409, "the page that left holds no seat");
    let (s, _) = call(
        "POST",
        &u("/api/control"),
        Some("f".repeat(32).as_str()),
        None,
    );
    assert_eq!(s, 409);
    let (s, v) = call(
        "POST",
        &u("/api/run"),
        Some("f".repeat(32).as_str()),
        Some("{\"confirm\": true}"),
    );
    assert!(s == 400 || s == 409, "{v}");
    let (s, _) = call("POST", &u("/api/control"), Some(watcher.as_str()), None);
    assert_eq!(s, 200);
    assert_eq!(
        std::fs::read(&scene_file).expect("still there"),
        before,
        "the scene file was changed"
    );

    // Proposals one at a time: of three at once, some are turned away.
    let statuses: Vec<u16> = std::thread::scope(|s| {
        let calls: Vec<_> = (0..3)
            .map(|_| {
                s.spawn(|| {
                    call(
                        "POST",
                        &u("/api/scene/detect"),
                        Some(watcher.as_str()),
                        None,
                    )
                    .0
                })
            })
            .collect();
        calls
            .into_iter()
            .map(|c| c.join().expect("a call"))
            .collect()
    });
    assert!(
        statuses.contains(&200) && statuses.contains(&429),
        "{statuses:?}"
    );

    // A body that never arrives is given up after 5 s (408).
    let t0 = Instant::now();
    let (s, b) = raw(
        &ui.url,
        &format!(
            "PUT /api/scene HTTP/1.1\r\nHost: {host}\r\n{token}{json}Content-Length: 100\r\n\r\n{{\"ima"
        ),
    );
    assert_eq!(s, 408, "{b}");
    assert!(t0.elapsed() < Duration::from_secs(15));

    // Connections that never finish their headers are closed after the
    // header timeout (10 s), not held.
    let mut idle: Vec<std::net::TcpStream> = (0..20)
        .map(|i| {
            use std::io::Write;
            let mut c = std::net::TcpStream::connect(&host).expect("connects");
            if i % 2 == 0 {
                c.write_all(b"GET /api/state HTTP/1.1\r\nHost: ")
                    .expect("half a request");
            }
            c
        })
        .collect();
    // Each read waits for the server to close its connection (after 10
    // s), at most 20 s.
    for c in &mut idle {
        c.set_read_timeout(Some(Duration::from_secs(20)))
            .expect("timeout");
        let mut buf = [0u8; 256];
        match c.read(&mut buf) {
            Ok(0) => {}
            Ok(n) => {
                let text = String::from_utf8_lossy(&buf[..n]).to_string();
                assert!(text.starts_with("HTTP/1.1 408"), "{text}");
            }
            Err(e) => assert!(
                !matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ),
                "a connection without its headers is still held open"
            ),
        }
    }
    drop(watching);
}
