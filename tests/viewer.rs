//! The built-in viewer in a real browser: headless Chromium (Debian's `chromium`) driven
//! through the Chrome DevTools protocol over `--remote-debugging-pipe` (fd 3 in, fd 4 out,
//! messages ended by NUL), so the test needs no WebSocket client and no npm package.
//!
//! Against `rotorwatch serve --demo` (with an API token) it checks the asset tree (site,
//! machine, point and direction, the worst alarm first), that the demo's ball alarm shows
//! at danger in the list and on its page within seconds of the API, acknowledging from the
//! alarm panel (refused with the API's own message without a token, done with one), the
//! machine page, the channel page's two spectra with every defect family's cursor (read
//! back pixel by pixel), labels that never overlap, the readout, a harmonic set, a zoom
//! that fetches more points of the visible range, the waveform, a live refresh, and that
//! no console error or uncaught exception occurs. Screenshots land in `target/viewer/`.
//!
//! Without Chromium the test says why and passes, unless `ROTORWATCH_REQUIRE_DATA=1`.

mod common;
mod stack;

use serde_json::{Value, json};
use stack::{Demo, get_json, root, tool, wait_for};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// Headless Chromium with a DevTools pipe.
struct Browser {
    child: Child,
    to: std::io::PipeWriter,
    from: Receiver<Value>,
    next_id: u64,
    /// Events received while waiting for answers.
    events: Vec<Value>,
    _profile: tempfile::TempDir,
}

impl Browser {
    fn launch(chromium: &Path) -> Browser {
        let profile = tempfile::tempdir().expect("a profile directory");
        let (to_chrome_r, to_chrome_w) = std::io::pipe().expect("a pipe");
        let (from_chrome_r, from_chrome_w) = std::io::pipe().expect("a pipe");
        // Chromium reads DevTools commands from descriptor 3 and writes to 4. The shell
        // moves the pipes there (they arrive as its stdin and stdout) and execs Chromium
        // with stdin and stdout on /dev/null: no descriptor juggling in this process.
        let mut cmd = Command::new("/bin/sh");
        cmd.arg("-c")
            .arg(r#"exec "$0" "$@" 3<&0 4>&1 </dev/null >/dev/null"#)
            .arg(chromium)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-extensions",
                "--hide-scrollbars",
                "--mute-audio",
                "--remote-debugging-pipe",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdin(Stdio::from(to_chrome_r))
            .stdout(Stdio::from(from_chrome_w))
            .stderr(Stdio::null());
        let child = cmd.spawn().expect("chromium starts");
        // The parent's copies of the child's ends went into `cmd`, dropped with it.
        drop(cmd);
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(from_chrome_r);
            let mut buf = Vec::new();
            while let Ok(n) = r.read_until(0, &mut buf) {
                if n == 0 {
                    break;
                }
                if buf.last() == Some(&0) {
                    buf.pop();
                }
                if let Ok(v) = serde_json::from_slice::<Value>(&buf)
                    && tx.send(v).is_err()
                {
                    break;
                }
                buf.clear();
            }
        });
        Browser {
            child,
            to: to_chrome_w,
            from: rx,
            next_id: 0,
            events: Vec::new(),
            _profile: profile,
        }
    }

    /// One DevTools command (on a page's session when `session` is set): its result.
    fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.to
            .write_all(&bytes)
            .unwrap_or_else(|e| panic!("{method}: the DevTools pipe is closed: {e}"));
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.from.recv_timeout(left) {
                Ok(v) if v["id"] == id => {
                    if let Some(e) = v.get("error") {
                        panic!("{method}: {e}");
                    }
                    return v["result"].clone();
                }
                Ok(v) => {
                    if v.get("method").is_some() {
                        self.events.push(v);
                    }
                }
                Err(RecvTimeoutError::Timeout) => panic!("{method}: no answer in 30 s"),
                Err(RecvTimeoutError::Disconnected) => panic!("{method}: chromium exited"),
            }
        }
    }

    /// Evaluates `js` in the page, awaiting a promise; its value.
    fn eval(&mut self, session: &str, js: &str) -> Value {
        let r = self.call(
            Some(session),
            "Runtime.evaluate",
            json!({"expression": js, "returnByValue": true, "awaitPromise": true}),
        );
        if let Some(e) = r.get("exceptionDetails") {
            panic!("{js}: {e}");
        }
        r["result"]["value"].clone()
    }

    /// Console errors, failed assertions, uncaught exceptions and browser log errors
    /// (a failed request among them) seen so far.
    fn errors(&self) -> Vec<String> {
        self.events
            .iter()
            .filter_map(|e| {
                let p = &e["params"];
                match e["method"].as_str()? {
                    "Runtime.consoleAPICalled"
                        if matches!(p["type"].as_str(), Some("error" | "assert")) =>
                    {
                        Some(format!("console.{}: {}", p["type"], p["args"]))
                    }
                    "Runtime.exceptionThrown" => Some(format!(
                        "uncaught: {}",
                        p["exceptionDetails"]["exception"]["description"]
                    )),
                    "Log.entryAdded" if p["entry"]["level"] == "error" => {
                        Some(format!("log: {} {}", p["entry"]["text"], p["entry"]["url"]))
                    }
                    _ => None,
                }
            })
            .collect()
    }

    fn screenshot(&mut self, session: &str, path: &Path) -> usize {
        let r = self.call(
            Some(session),
            "Page.captureScreenshot",
            json!({"format": "png", "captureBeyondViewport": true}),
        );
        let png = base64_decode(r["data"].as_str().expect("screenshot data"));
        assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "a PNG");
        std::fs::create_dir_all(path.parent().unwrap()).expect("target/viewer");
        std::fs::write(path, &png).expect("the screenshot file");
        png.len()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for c in s.bytes().filter_map(val) {
        acc = (acc << 6) | u32::from(c);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}

/// Pixels of each chart canvas: drawn at all, near the trace colour, and exactly each
/// defect family's cursor colour (cursors sit on pixel centres, so they are not blended).
/// The colours are the palette's, written out here so that the page cannot grade itself.
const CANVAS_PIXELS: &str = r##"((ids) => {
  const rgb = h => [1, 3, 5].map(i => parseInt(h.slice(i, i + 2), 16));
  const families = { ftf: "#9467bd", bsf: "#0f8b8d", "2xbsf": "#2ca02c", bpfo: "#d62728", bpfi: "#ff7f0e" };
  const trace = rgb("#1d3557");
  const out = {};
  for (const id of ids) {
    const c = document.getElementById(id);
    if (!c || !c.width || !c.height) { out[id] = null; continue; }
    const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
    const fam = {}; for (const k in families) fam[k] = 0;
    const pal = Object.entries(families).map(([k, v]) => [k, rgb(v)]);
    let drawn = 0, near_trace = 0;
    for (let i = 0; i < d.length; i += 4) {
      if (d[i + 3] === 0) continue;
      drawn++;
      const dist = q => Math.abs(d[i] - q[0]) + Math.abs(d[i + 1] - q[1]) + Math.abs(d[i + 2] - q[2]);
      if (dist(trace) < 60) near_trace++;
      if (d[i + 3] === 255) for (const [k, q] of pal) if (dist(q) < 12) fam[k]++;
    }
    out[id] = { width: c.width, height: c.height, drawn, near_trace, families: fam };
  }
  return out;
})"##;

fn pixels(b: &mut Browser, s: &str, ids: &[&str]) -> Value {
    b.eval(s, &format!("{CANVAS_PIXELS}({})", json!(ids)))
}

/// Opaque pixels of canvas `id` within `tol` (sum of the channel differences) of each
/// named colour, and the coloured ones (neither white nor grey) of the whole canvas.
const COLOUR_PIXELS: &str = r##"((id, colours, tol) => {
  const rgb = h => [1, 3, 5].map(i => parseInt(h.slice(i, i + 2), 16));
  const c = document.getElementById(id);
  if (!c || !c.width || !c.height) return null;
  const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
  const want = Object.entries(colours).map(([k, v]) => [k, rgb(v)]);
  const out = { coloured: 0 }; for (const [k] of want) out[k] = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i + 3] !== 255) continue;
    const mx = Math.max(d[i], d[i + 1], d[i + 2]), mn = Math.min(d[i], d[i + 1], d[i + 2]);
    if (mx - mn > 40) out.coloured++;
    for (const [k, q] of want) if (Math.abs(d[i] - q[0]) + Math.abs(d[i + 1] - q[1]) + Math.abs(d[i + 2] - q[2]) <= tol) out[k]++;
  }
  return out;
})"##;

fn colour_pixels(b: &mut Browser, s: &str, id: &str, colours: Value, tol: u32) -> Value {
    b.eval(
        s,
        &format!("{COLOUR_PIXELS}({}, {colours}, {tol})", json!(id)),
    )
}

/// The alarm level colours of the palette, written out so that the page cannot grade
/// itself.
fn level_colours() -> Value {
    json!({"ok": "#2a7f2a", "alert": "#c77700", "danger": "#b00020"})
}

/// A click as a user makes it: the pointer moves there, presses and releases.
fn click_at(b: &mut Browser, s: &str, x: f64, y: f64) {
    for (kind, button, count) in [
        ("mouseMoved", "none", 0),
        ("mousePressed", "left", 1),
        ("mouseReleased", "left", 1),
    ] {
        b.call(
            Some(s),
            "Input.dispatchMouseEvent",
            json!({"type": kind, "x": x, "y": y, "button": button, "clickCount": count}),
        );
    }
}

/// A screenshot of the element `selector` only (CSS pixels of the document).
fn screenshot_of(b: &mut Browser, s: &str, selector: &str, path: &Path) {
    let r = b.eval(
        s,
        &format!(
            "(() => {{ const e = document.querySelector({}); e.scrollIntoView({{block: 'start'}}); const r = e.getBoundingClientRect();
              return {{x: r.left + scrollX, y: r.top + scrollY, width: r.width, height: r.height, scale: 1}}; }})()",
            json!(selector)
        ),
    );
    let png = b.call(
        Some(s),
        "Page.captureScreenshot",
        json!({"format": "png", "captureBeyondViewport": true, "clip": r}),
    );
    let png = base64_decode(png["data"].as_str().expect("screenshot data"));
    std::fs::create_dir_all(path.parent().unwrap()).expect("target/viewer");
    std::fs::write(path, &png).expect("the screenshot file");
}

/// The trend as the page holds it: points (of the uPlot data and non-null means), the x
/// scale in ms, the chosen span in ms, limit lines, transitions drawn and labelled.
const TREND_STATE: &str = r#"(() => { const t = window.rotorwatch && rotorwatch.charts.trend; if (!t || !t.u || !t.xr) return null;
  const u = t.u;
  return { points: t.points, data: u.data[0].length, means: u.data[1].filter(v => v !== null && isFinite(v)).length,
    x: [u.scales.x.min * 1e3, u.scales.x.max * 1e3], span: [t.xr[0] * 1e3, t.xr[1] * 1e3],
    first: u.data[0].length ? u.data[0][0] * 1e3 : null, last: u.data[0].length ? u.data[0][u.data[0].length - 1] * 1e3 : null,
    limits: t.limits.map(l => l.label), marks: t.marks.length, drawn_marks: t.drawnMarks, mark_labels: (t.labels || []).map(l => l.text),
    ylabel: u.axes[1].label, info: document.getElementById("trend-info").textContent }; })()"#;

/// The waterfall's rows and its coloured pixels inside the rows.
const WATERFALL_STATE: &str = r##"(() => { const w = window.rotorwatch && rotorwatch.charts.waterfall, c = document.getElementById("waterfall");
  if (!w || !c || !w.rows) return null;
  const d = c.getContext("2d").getImageData(w.left, w.top, w.width, w.rows * w.rowH).data;
  let coloured = 0; for (let i = 0; i < d.length; i += 4) { const mx = Math.max(d[i], d[i + 1], d[i + 2]), mn = Math.min(d[i], d[i + 1], d[i + 2]); if (d[i + 3] === 255 && mx - mn > 40) coloured++; }
  return { rows: w.rows, ids: w.ids.length, area: w.width * w.rows * w.rowH, coloured,
    options: document.querySelectorAll("#snap-pick option").length - 1, info: document.getElementById("wf-info").textContent }; })()"##;

/// The trend has points and its limit lines drawn in the level colours.
fn assert_trend_drawn(b: &mut Browser, s: &str, what: &str, t: &Value) {
    assert!(
        t["data"].as_u64() == t["points"].as_u64() && t["means"] == t["data"],
        "{what}: every trend point has its mean: {t}"
    );
    let labels: Vec<&str> = t["limits"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for z in ["A/B 1.4 mm/s", "B/C 2.8 mm/s", "C/D 4.5 mm/s"] {
        assert!(
            labels
                .iter()
                .any(|l| l.contains("ISO 20816") && l.contains(z)),
            "{what}: the ISO 20816 limit {z} is labelled: {labels:?}"
        );
    }
    assert_eq!(t["ylabel"], "velocity RMS, mm/s", "{what}: the y axis");
    // A dashed line across the plot is several hundred pixels of exactly its colour
    // (lines sit on pixel centres).
    let px = colour_pixels(b, s, "trend", level_colours(), 12);
    for k in ["ok", "alert", "danger"] {
        assert!(
            px[k].as_u64() > Some(300),
            "{what}: the {k}-coloured limit line is drawn: {px}"
        );
    }
}

fn spectra_ok(px: &Value) -> Result<(), String> {
    for id in ["raw", "env"] {
        let c = &px[id];
        if c.is_null() {
            return Err(format!("no canvas #{id}"));
        }
        let drawn = c["drawn"].as_u64().unwrap_or(0);
        let trace = c["near_trace"].as_u64().unwrap_or(0);
        // A blank canvas has 0 drawn pixels; axes and labels alone give no trace pixels.
        if drawn < 2000 || trace < 300 {
            return Err(format!("#{id} holds no spectrum: {c}"));
        }
        for (fam, n) in c["families"].as_object().unwrap() {
            // A full-height cursor is about 200 pixels; 60 allows for overlaps.
            if n.as_u64().unwrap_or(0) < 60 {
                return Err(format!("#{id}: no {fam} cursor: {c}"));
            }
        }
    }
    Ok(())
}

fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target"))
        .join("viewer")
}

/// A page target in a fresh browser, with the error collector proven to work.
fn open_page(chromium: &Path) -> (Browser, String) {
    let mut b = Browser::launch(chromium);
    let target = b.call(None, "Target.createTarget", json!({"url": "about:blank"}));
    let attached = b.call(
        None,
        "Target.attachToTarget",
        json!({"targetId": target["targetId"], "flatten": true}),
    );
    let session = attached["sessionId"]
        .as_str()
        .expect("a session")
        .to_string();
    for m in ["Runtime.enable", "Log.enable", "Page.enable"] {
        b.call(Some(&session), m, json!({}));
    }
    b.call(
        Some(&session),
        "Emulation.setDeviceMetricsOverride",
        json!({"width": 1280, "height": 1000, "deviceScaleFactor": 1, "mobile": false}),
    );
    // The error collector works: a console error on the blank page is seen, then cleared.
    b.eval(&session, "console.error('probe'), 1");
    wait_for("the probe console error", Duration::from_secs(5), || {
        let _ = b.eval(&session, "1");
        (!b.errors().is_empty()).then_some(())
    });
    b.events.clear();
    (b, session)
}

fn navigate(b: &mut Browser, s: &str, port: u16, hash: &str) {
    b.call(
        Some(s),
        "Page.navigate",
        json!({"url": format!("http://127.0.0.1:{port}/{hash}")}),
    );
}

const TOKEN: &str = "viewer-ack-token-0123456789";

/// The demo's ball alarm (the verdict rule) once the API has it at danger.
fn ball_danger(port: u16) -> Option<Value> {
    let (_, v) = get_json(port, "/api/v1/alarms")?;
    v["alarms"]
        .as_array()?
        .iter()
        .find(|a| a["channel"] == "demo-ball" && a["level"] == "danger")
        .cloned()
}

#[test]
fn viewer_shows_alarms_assets_spectra_and_waveform_in_chromium() {
    let Some(chromium) = tool("chromium") else {
        return;
    };
    let t0 = Instant::now();
    let demo = Demo::start_with_env(0.0, &[("ROTORWATCH_API_TOKEN", TOKEN)]);
    let port = demo.port;
    wait_for("the envelope spectra", Duration::from_secs(60), || {
        ["demo-healthy", "demo-ball"]
            .iter()
            .all(|c| {
                get_json(
                    port,
                    &format!("/api/v1/channels/{c}/spectrum?kind=envelope"),
                )
                .is_some_and(|(s, _)| s == 200)
            })
            .then_some(())
    });
    let (mut b, session) = open_page(&chromium);
    let s = session.as_str();

    // The asset tree, open while the ball alarm rises.
    navigate(&mut b, s, port, "");
    let rows = wait_for("both channels listed", Duration::from_secs(20), || {
        let v = b.eval(
            s,
            "[...document.querySelectorAll('#channels tr.ch')].map(tr => [...tr.cells].map(td => td.textContent))",
        );
        let rows = v.as_array()?.clone();
        let ids: Vec<&str> = rows.iter().filter_map(|r| r[1].as_str()).collect();
        (ids.contains(&"demo-healthy") && ids.contains(&"demo-ball")).then_some(rows)
    });
    for r in &rows {
        let cells: Vec<&str> = r
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_str)
            .collect();
        assert!(
            cells.contains(&"demo-compressor"),
            "machine shown: {cells:?}"
        );
        assert!(cells.contains(&"600.0"), "speed in r/min shown: {cells:?}");
        assert!(cells.contains(&"live"), "stream state shown: {cells:?}");
        assert!(
            cells.iter().any(|c| c.contains("bearing · radial")),
            "point and direction shown: {cells:?}"
        );
    }
    let group = b.eval(
        s,
        "document.querySelector('#channels tr.group').textContent",
    );
    assert!(
        group
            .as_str()
            .is_some_and(|g| g.contains("demo-site") && g.contains("demo-compressor")),
        "grouped by site and machine: {group}"
    );

    // The ball alarm: at danger in the list within a few seconds of the API.
    let alarm = wait_for("the ball alarm at danger", Duration::from_secs(120), || {
        ball_danger(port)
    });
    let t_api = Instant::now();
    wait_for("danger in the list", Duration::from_secs(8), || {
        let v = b.eval(
            s,
            "[...document.querySelectorAll('#channels tr.ch')].map(tr => [tr.dataset.id, tr.cells[0].textContent])",
        );
        let first = v.as_array()?.first()?.clone();
        (first == json!(["demo-ball", "danger"])).then_some(())
    });
    let list_delay = t_api.elapsed();
    let active = b.eval(
        s,
        "[...document.querySelectorAll('#active tr[data-alarm]')].map(tr => tr.cells[0].textContent + ' ' + tr.cells[1].textContent)",
    );
    assert_eq!(
        active[0], "danger demo-ball",
        "the active alarms, worst first, on top of the page: {active}"
    );
    b.screenshot(s, &target_dir().join("assets.png"));

    // The alarm panel: the history with its evidence; acknowledging without a token
    // fails with the API's own message, with the token it succeeds.
    navigate(&mut b, s, port, "#/alarms");
    let id = alarm["id"].as_i64().unwrap();
    wait_for("the alarm panel", Duration::from_secs(10), || {
        let n = b.eval(
            s,
            &format!("document.querySelectorAll('button.ack[data-id=\"{id}\"]').length"),
        );
        let h = b.eval(s, "document.querySelectorAll('#history tr').length");
        (n == 1 && h.as_u64() > Some(1)).then_some(())
    });
    let evidence = b.eval(s, "document.getElementById('history').textContent");
    assert!(
        evidence.as_str().is_some_and(|e| e.contains("danger")),
        "the history shows the rise to danger: {evidence}"
    );
    let (status, body) =
        stack::request(port, "POST", &format!("/api/v1/alarms/{id}/ack"), &[], b"")
            .expect("the ack route answers");
    assert_eq!(status, 401);
    let api_message = serde_json::from_str::<Value>(&body).unwrap()["error"]["message"]
        .as_str()
        .unwrap()
        .to_string();
    b.eval(
        s,
        &format!("document.querySelector('button.ack[data-id=\"{id}\"]').click(), 1"),
    );
    let refused = wait_for("the refusal", Duration::from_secs(10), || {
        let t = b.eval(
            s,
            "(document.getElementById('ack-result') || {}).textContent || ''",
        );
        t.as_str()
            .filter(|t| t.contains("not acknowledged"))
            .map(String::from)
    });
    assert!(
        refused.contains(&api_message),
        "the page shows the API's message {api_message:?}: {refused:?}"
    );
    b.eval(
        s,
        &format!(
            "document.getElementById('token-input').value = '{TOKEN}', document.getElementById('token-set').click(), 1"
        ),
    );
    let kept = b.eval(
        s,
        "[sessionStorage.getItem('rotorwatch.token'), localStorage.length]",
    );
    assert_eq!(
        kept,
        json!([TOKEN, 0]),
        "the token is kept for the session only"
    );
    wait_for("the ack button again", Duration::from_secs(10), || {
        let n = b.eval(
            s,
            &format!("document.querySelectorAll('button.ack[data-id=\"{id}\"]').length"),
        );
        (n == 1).then_some(())
    });
    b.eval(
        s,
        &format!("document.querySelector('button.ack[data-id=\"{id}\"]').click(), 1"),
    );
    wait_for("the acknowledgement", Duration::from_secs(10), || {
        let t = b.eval(
            s,
            "(document.getElementById('ack-result') || {}).textContent || ''",
        );
        t.as_str()
            .is_some_and(|t| t.contains(&format!("alarm {id} acknowledged")))
            .then_some(())
    });
    let acked = get_json(port, "/api/v1/alarms").and_then(|(_, v)| {
        v["alarms"]
            .as_array()?
            .iter()
            .find(|a| a["id"] == id)
            .map(|a| a["acked"].clone())
    });
    assert_eq!(
        acked,
        Some(json!(true)),
        "the API has the alarm acknowledged"
    );
    b.screenshot(s, &target_dir().join("alarms.png"));

    // The machine's page: every point.
    navigate(&mut b, s, port, "#/machine/demo-compressor");
    wait_for(
        "both points of the machine",
        Duration::from_secs(10),
        || {
            let n = b.eval(s, "document.querySelectorAll('.card.point canvas').length");
            (n.as_u64() >= Some(2)).then_some(())
        },
    );
    std::thread::sleep(Duration::from_secs(1));
    b.screenshot(s, &target_dir().join("machine.png"));

    // The channel page: danger, both spectra with every family's cursor, the waveform.
    let t_page = Instant::now();
    navigate(&mut b, s, port, "#/channel/demo-ball");
    let px = wait_for("both spectra drawn", Duration::from_secs(20), || {
        let title = b.eval(
            s,
            "(document.getElementById('title') || {}).textContent || ''",
        );
        if !title.as_str()?.starts_with("danger demo-ball") {
            return None;
        }
        let px = pixels(&mut b, s, &["raw", "env", "wave"]);
        spectra_ok(&px).ok().map(|_| px)
    });
    let page_delay = t_page.elapsed();
    let wave = &px["wave"];
    assert!(
        wave["near_trace"].as_u64() > Some(2000),
        "the waveform draws: {wave}"
    );
    let wave_points = b.eval(s, "rotorwatch.charts.wave.points");
    assert!(
        wave_points.as_u64() > Some(1000),
        "waveform points: {wave_points}"
    );
    let ylabel = b.eval(s, "rotorwatch.charts.raw.u.axes[1].label");
    assert_eq!(
        ylabel, "dB re 1 m/s² (amplitude)",
        "the dB reference is stated"
    );
    let lines = b.eval(s, "document.querySelectorAll('#lines tr').length");
    assert!(
        lines.as_u64() > Some(5),
        "the defect-line table has rows: {lines}"
    );
    let why = b.eval(
        s,
        "[...document.querySelectorAll('#lines tr')].filter(tr => tr.cells[6] && tr.cells[6].textContent === 'yes').map(tr => tr.cells[7].textContent)",
    );
    assert!(
        why.as_array().is_some_and(
            |w| !w.is_empty() && w.iter().all(|t| t.as_str().is_some_and(|t| !t.is_empty()))
        ),
        "every significant line says why it matters: {why}"
    );
    // No two cursor labels overlap.
    let overlaps = b.eval(
        s,
        r#"["raw", "env"].map(k => { const l = rotorwatch.charts[k].labels || []; let n = 0;
            for (const a of l) for (const c of l) if (a !== c && a.y === c.y && a.x0 < c.x0 + c.w && c.x0 < a.x0 + a.w) n++;
            return [l.length, n]; })"#,
    );
    for (k, v) in ["raw", "env"].iter().zip(overlaps.as_array().unwrap()) {
        assert!(v[0].as_u64() > Some(3), "{k}: cursor labels drawn: {v}");
        assert_eq!(v[1], 0, "{k}: overlapping cursor labels: {v}");
    }
    // The readout under the pointer: frequency, order and amplitude.
    let readout = b.eval(
        s,
        r#"(() => { const u = rotorwatch.charts.raw.u; u.setCursor({ left: u.bbox.width / 2 / uPlot.pxRatio, top: 40 });
            return document.getElementById('raw-readout').textContent; })()"#,
    );
    assert!(
        readout
            .as_str()
            .is_some_and(|r| r.contains(" Hz · order ") && r.contains(" dB")),
        "readout: {readout}"
    );
    b.eval(s, "document.getElementById('sidebands').click(), 1");
    std::thread::sleep(Duration::from_millis(500));
    b.screenshot(s, &target_dir().join("demo-ball.png"));

    // Zoom: the whole band, then a drag over 50-150 Hz; the zoomed chart holds more
    // points of that range (the server's full resolution) than the whole band did.
    let count = "rotorwatch.charts.raw.u.data[0].filter(f => f >= 50 && f <= 150).length";
    b.eval(s, "rotorwatch.charts.raw.zoomTo(null).then(() => 1)");
    let whole = b.eval(s, count).as_u64().unwrap();
    b.eval(
        s,
        r#"(() => { const u = rotorwatch.charts.raw.u, a = u.valToPos(50, "x"), z = u.valToPos(150, "x");
            u.setSelect({ left: a, top: 0, width: z - a, height: u.bbox.height / uPlot.pxRatio }, true); return 1; })()"#,
    );
    let zoomed = wait_for("the zoomed spectrum", Duration::from_secs(10), || {
        let n = b.eval(s, count).as_u64()?;
        (n > whole).then_some(n)
    });
    let range = b.eval(s, "rotorwatch.charts.raw.s.range_hz");
    eprintln!("zoom: {whole} points in 50-150 Hz over the whole band, {zoomed} zoomed ({range})");
    b.screenshot(s, &target_dir().join("demo-ball-zoomed.png"));

    // Back to the defect lines (the zoom above left FTF out of view), then live: the page
    // refreshes and stays drawn with every family's cursor.
    b.eval(s, "document.getElementById('raw-lines').click(), 1");
    std::thread::sleep(Duration::from_millis(1500));
    let first = b.eval(s, "document.getElementById('status').textContent");
    wait_for("a live refresh", Duration::from_secs(10), || {
        let now = b.eval(s, "document.getElementById('status').textContent");
        (now != first).then_some(())
    });
    let again = pixels(&mut b, s, &["raw", "env"]);
    spectra_ok(&again).unwrap_or_else(|e| panic!("after a refresh: {e}"));
    let status = b.eval(s, "document.getElementById('status').textContent");
    assert!(
        status.as_str().is_some_and(|t| t.starts_with("updated ")),
        "status: {status}"
    );

    // The condition history of the demo (its data_dir holds history.sqlite from the
    // start): the trend of velocity RMS over the demo's own minutes, with the ISO 20816
    // zones and the rise to danger marked.
    let t = wait_for("the trend", Duration::from_secs(20), || {
        let t = b.eval(s, TREND_STATE);
        (t["points"].as_u64() >= Some(5)).then_some(t)
    });
    assert_trend_drawn(&mut b, s, "demo", &t);
    let (x0, x1) = (t["x"][0].as_f64().unwrap(), t["x"][1].as_f64().unwrap());
    assert_eq!(t["x"], t["span"], "the x axis is pinned to the data: {t}");
    assert!(
        x1 > x0 && x1 - x0 < 10.0 * 60e3,
        "the x axis spans the demo's minutes, not years: {t}"
    );
    assert!(
        t["first"].as_f64().unwrap() >= x0 && t["last"].as_f64().unwrap() <= x1,
        "every point inside the x axis: {t}"
    );
    assert!(
        t["drawn_marks"].as_u64() >= Some(1)
            && t["mark_labels"]
                .as_array()
                .unwrap()
                .iter()
                .any(|l| l == "bearing-verdict → danger"),
        "the rise to danger is marked and labelled: {t}"
    );
    // The waterfall: the snapshots of the first report and of the transition to danger.
    let wf = wait_for("the waterfall", Duration::from_secs(20), || {
        let w = b.eval(s, WATERFALL_STATE);
        (w["rows"].as_u64() >= Some(2)).then_some(w)
    });
    assert!(
        wf["coloured"].as_f64().unwrap() > 0.9 * wf["area"].as_f64().unwrap(),
        "every waterfall row is drawn: {wf}"
    );
    screenshot_of(
        &mut b,
        s,
        "#history-views",
        &target_dir().join("demo-ball-history.png"),
    );

    // The overlay: the snapshot at the transition to danger on the current spectra, and
    // its waveform in the channel's unit.
    let picked = b.eval(
        s,
        r#"(() => { const p = document.getElementById("snap-pick"); const o = [...p.options].find(o => o.textContent.includes("→ danger"));
            if (!o) return null; p.value = o.value; p.dispatchEvent(new Event("change")); return o.textContent; })()"#,
    );
    assert!(picked.is_string(), "a snapshot at the transition is listed");
    let overlay = wait_for("the overlay", Duration::from_secs(10), || {
        let o = b.eval(
            s,
            r#"[rotorwatch.charts.raw.overlayPoints, rotorwatch.charts.env.overlayPoints, (document.getElementById("env-overlay") || {}).textContent || "",
                rotorwatch.charts.snapwave ? rotorwatch.charts.snapwave.points : 0, rotorwatch.charts.snapwave ? rotorwatch.charts.snapwave.u.axes[1].label : ""]"#,
        );
        (o[0].as_u64() > Some(100) && o[1].as_u64() > Some(100) && o[3].as_u64() > Some(1000))
            .then_some(o)
    });
    assert!(
        overlay[2]
            .as_str()
            .is_some_and(|l| l.contains("snapshot of") && l.contains("→ danger")),
        "the overlay is labelled: {overlay}"
    );
    assert_eq!(
        overlay[4], "acceleration, m/s²",
        "the snapshot waveform in the channel's unit"
    );
    let over = json!({"overlay": "#e07a5f", "trace": "#1d3557"});
    for id in ["raw", "env"] {
        let px = colour_pixels(&mut b, s, id, over.clone(), 60);
        assert!(
            px["overlay"].as_u64() > Some(200),
            "#{id}: the overlaid spectrum is drawn: {px}"
        );
    }
    let px = colour_pixels(&mut b, s, "snapwave", over.clone(), 60);
    assert!(
        px["trace"].as_u64() > Some(1000),
        "the snapshot waveform draws: {px}"
    );

    // A harmonic set by clicking the envelope spectrum's largest peak between 50 and 150 Hz
    // (the ball's 2xBSF lines), with live updates held so that the data under the pointer
    // stays.
    b.eval(s, "document.getElementById('hold').click(), 1");
    let peak = b.eval(
        s,
        r#"(() => { const u = rotorwatch.charts.env.u; u.over.scrollIntoView({ block: "center" });
            let best = -1; u.data[0].forEach((f, i) => { if (f >= 50 && f <= 150 && u.data[1][i] !== null && (best < 0 || u.data[1][i] > u.data[1][best])) best = i; });
            const r = u.over.getBoundingClientRect(), f = u.data[0][best];
            return { hz: f, x: r.left + u.valToPos(f, "x"), y: r.top + u.valToPos(u.data[1][best], "y") + 3, bin: u.data[0][best + 1] - f }; })()"#,
    );
    click_at(
        &mut b,
        s,
        peak["x"].as_f64().unwrap(),
        peak["y"].as_f64().unwrap(),
    );
    let set = wait_for("the harmonic set", Duration::from_secs(5), || {
        let v = b.eval(
            s,
            r#"[document.getElementById("set-info").textContent, rotorwatch.charts.env.labels.filter(l => /^H\d+$/.test(l.text)).map(l => l.text)]"#,
        );
        v[0].as_str()?.starts_with("harmonic set on").then_some(v)
    });
    let set_hz = b.eval(s, "page.st.set");
    let hz = peak["hz"].as_f64().unwrap();
    assert!(
        (set_hz.as_f64().unwrap() - hz).abs() <= 1.01 * peak["bin"].as_f64().unwrap(),
        "the set is on the clicked peak {peak}: {set_hz} ({set})"
    );
    // How many harmonics fit depends on which line was the largest (2xBSF or its second
    // harmonic, as the defect grows) against the chart's range: at least two, each within
    // the range, H1 first.
    let x_max = b
        .eval(s, "rotorwatch.charts.env.u.scales.x.max")
        .as_f64()
        .unwrap();
    let labels: Vec<u32> = set[1]
        .as_array()
        .map(|l| {
            l.iter()
                .filter_map(|t| t.as_str()?.strip_prefix('H')?.parse().ok())
                .collect()
        })
        .unwrap_or_default();
    let set_hz = set_hz.as_f64().unwrap();
    assert!(
        labels.len() >= 2
            && labels[0] == 1
            && labels
                .iter()
                .all(|&n| f64::from(n) * set_hz <= x_max * 1.001),
        "the set's cursors are labelled H1, H2, … within the chart's {x_max} Hz: {set}"
    );
    for id in ["raw", "env"] {
        let px = colour_pixels(&mut b, s, id, json!({"set": "#d0368a"}), 12);
        assert!(
            px["set"].as_u64() > Some(300),
            "#{id}: the harmonic set's cursors are drawn: {px}"
        );
    }
    b.screenshot(s, &target_dir().join("demo-ball-overlay-set.png"));

    // The one expected failure is the refused acknowledgement.
    let errors: Vec<String> = b
        .errors()
        .into_iter()
        .filter(|e| {
            !(e.contains("status of 401") && e.contains(&format!("/api/v1/alarms/{id}/ack")))
        })
        .collect();
    assert!(errors.is_empty(), "console errors:\n{}", errors.join("\n"));
    eprintln!(
        "viewer: danger in the list {list_delay:.1?} after the API, on its page after {page_delay:.1?}; {} rows; raw {} / env {} / wave {}; done after {:.1?}",
        rows.len(),
        px["raw"],
        px["env"],
        px["wave"],
        t0.elapsed()
    );
    drop(b);
    drop(demo);
}

/// `rotorwatch serve` of a replayed FEMTO run: the viewer shows its condition history on
/// the recording's own clock (December 2010), not the browser's.
#[test]
fn viewer_shows_a_replayed_history_on_its_own_clock() {
    let Some(run) = common::data("femto/Bearing1_1") else {
        return;
    };
    let Some(chromium) = tool("chromium") else {
        return;
    };
    let t0 = Instant::now();
    let tmp = tempfile::tempdir().expect("a temporary directory");
    let out = tmp.path().join("replay");
    let o = Command::new(stack::BIN)
        .args(["replay", "-q", "--out"])
        .arg(&out)
        .arg(&run)
        .output()
        .expect("rotorwatch replay runs");
    assert!(
        o.status.success(),
        "replay failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    // The replay's configuration on a stream of this test's own. Nothing publishes on
    // it, so it goes stale and raises a sensor fault dated now, years after the
    // recording, with the retention running every second: the served history and the
    // replay's transitions must survive that (they age from their own newest rows).
    let stream = stack::unique("viewer-replay");
    let config = std::fs::read_to_string(out.join("config.toml")).expect("the replay's config");
    let config: String = config
        .lines()
        .map(|l| match l.split_once(" = ") {
            Some(("name" | "stream", "\"replay\"")) => {
                format!("{} = \"{stream}\"", l.split_once(" = ").unwrap().0)
            }
            Some(("stale_after_ms", _)) => "stale_after_ms = 500".to_string(),
            Some(("burst_period_s", _)) => "burst_period_s = 1.0".to_string(),
            Some(("retention_every_s", _)) => "retention_every_s = 1.0".to_string(),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert!(
        config.contains(&format!("stream = \"{stream}\"")),
        "the stream renamed: {config}"
    );
    let config_path = out.join("serve.toml");
    std::fs::write(&config_path, config).expect("the served config");
    let port = stack::free_port();
    let log = tmp.path().join("serve.log");
    let mut child = Command::new(stack::BIN)
        .args(["serve", "--config"])
        .arg(&config_path)
        .arg("--history")
        .arg(out.join("history.db"))
        .args([
            "--bind",
            &format!("127.0.0.1:{port}"),
            "--no-build-signatures",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("a log file"))
        .spawn()
        .expect("rotorwatch serve starts");
    struct Kill<'a>(&'a mut Child);
    impl Drop for Kill<'_> {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let serving = Kill(&mut child);
    wait_for("the served replay", Duration::from_secs(30), || {
        get_json(port, "/api/v1/channels/horiz/trend")
            .is_some_and(|(st, _)| st == 200)
            .then_some(())
    });
    // A stream that never delivered is a sensor fault after the engine's grace of 60 s.
    wait_for(
        "the stale stream's sensor fault",
        Duration::from_secs(120),
        || {
            get_json(port, "/api/v1/alarms")
                .and_then(|(_, a)| a["alarms"].as_array().cloned())
                .is_some_and(|a| a.iter().any(|x| x["level"] == "sensor_fault"))
                .then_some(())
        },
    );
    // Retention passes after the fault (one a second).
    std::thread::sleep(Duration::from_secs(3));
    let (b, session) = open_page(&chromium);
    let mut b = b;
    let s = session.as_str();
    navigate(&mut b, s, port, "#/channel/horiz");

    // The whole life: points on the recording's clock, the ISO 20816 zones, and the
    // transitions the replay recorded (as many as the alarm store keeps) marked.
    let first_ms = 1_291_196_379_066.0; // 2010-12-01T09:39:39Z, the first record
    let last_ms = 1_291_224_399_066.0; // 2010-12-01T17:26:39Z, the last
    let t = wait_for("the trend", Duration::from_secs(20), || {
        let t = b.eval(s, TREND_STATE);
        (t["points"].as_u64() >= Some(100)).then_some(t)
    });
    assert_trend_drawn(&mut b, s, "replay", &t);
    let (x0, x1) = (t["x"][0].as_f64().unwrap(), t["x"][1].as_f64().unwrap());
    assert_eq!(t["x"], t["span"], "the x axis is pinned to the data: {t}");
    assert!(
        (x0 - first_ms).abs() < 120e3 && (x1 - last_ms).abs() < 120e3,
        "the x axis spans the recording, {first_ms} to {last_ms} ms: {t}"
    );
    let alarms = get_json(port, "/api/v1/alarms/history?channel=horiz&limit=1000")
        .expect("the alarm history")
        .1;
    let in_run = alarms["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|x| x["time_ms"].as_f64().is_some_and(|t| t >= x0 && t <= x1))
        .count();
    assert!(in_run >= 3, "the replay's transitions are served: {alarms}");
    assert_eq!(
        t["marks"].as_u64(),
        Some(in_run as u64),
        "every transition of the run is marked: {t}"
    );
    assert_eq!(t["drawn_marks"], t["marks"], "{t}");
    assert!(
        t["mark_labels"]
            .as_array()
            .unwrap()
            .iter()
            .any(|l| l == "iso20816-velocity → danger"),
        "the ISO 20816 rise to danger is labelled: {t}"
    );
    let wf = wait_for("the waterfall", Duration::from_secs(30), || {
        let w = b.eval(s, WATERFALL_STATE);
        (w["rows"].as_u64() >= Some(30)).then_some(w)
    });
    assert!(
        wf["coloured"].as_f64().unwrap() > 0.9 * wf["area"].as_f64().unwrap(),
        "every waterfall row is drawn: {wf}"
    );
    assert!(
        wf["options"].as_u64() >= wf["rows"].as_u64(),
        "every snapshot can be picked: {wf}"
    );
    b.screenshot(s, &target_dir().join("replay-horiz.png"));

    // One hour: the x axis is that hour, ending with the recording.
    b.eval(
        s,
        "document.querySelector('input[name=span][value=\"1 h\"]').click(), 1",
    );
    let h = wait_for("the last hour", Duration::from_secs(20), || {
        let t = b.eval(s, TREND_STATE);
        let x = t["x"].as_array()?;
        (x[1].as_f64()? - x[0].as_f64()? == 3600e3).then_some(t)
    });
    assert!(
        (h["x"][1].as_f64().unwrap() - last_ms).abs() < 120e3 && h["points"].as_u64() > Some(10),
        "the last hour of the recording: {h}"
    );
    screenshot_of(
        &mut b,
        s,
        "#history-views",
        &target_dir().join("replay-horiz-last-hour.png"),
    );

    let errors = b.errors();
    assert!(errors.is_empty(), "console errors:\n{}", errors.join("\n"));
    eprintln!(
        "replayed history: {} trend points from {} to {} ms, {} transitions marked, {} waterfall rows of {} snapshots; done after {:.1?}",
        t["points"],
        x0,
        x1,
        t["marks"],
        wf["rows"],
        wf["options"],
        t0.elapsed()
    );
    drop(b);
    drop(serving);
}
