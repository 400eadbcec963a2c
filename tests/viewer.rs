//! The built-in viewer in a real browser: headless Chromium (Debian's `chromium`) driven
//! through the Chrome DevTools protocol over `--remote-debugging-pipe` (fd 3 in, fd 4 out,
//! messages ended by NUL), so the test needs no WebSocket client and no npm package.
//!
//! Against `rotorwatch serve --demo` it checks that the channel list shows both demo
//! channels, that a click opens a channel page whose two canvases hold the spectrum trace
//! and every defect family's cursor (read back pixel by pixel), that the page refreshes
//! live, and that no console error or uncaught exception occurs. Screenshots land in
//! `target/viewer/`.
//!
//! Without Chromium the test says why and passes, unless `ROTORWATCH_REQUIRE_DATA=1`.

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

/// Pixels of each canvas: drawn at all, near the trace colour, and exactly each defect
/// family's cursor colour (cursors sit on pixel centres, so they are not blended). The
/// colours are the viewer's, written out here so that the page cannot grade itself.
const CANVAS_PIXELS: &str = r##"(() => {
  const rgb = h => [1, 3, 5].map(i => parseInt(h.slice(i, i + 2), 16));
  const families = { ftf: "#8e44ad", bsf: "#16a085", "2xbsf": "#27ae60", bpfo: "#d35400", bpfi: "#c0392b" };
  const trace = rgb("#1d3557");
  const out = {};
  for (const id of ["raw", "env"]) {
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
})()"##;

fn canvases_ok(px: &Value) -> Result<(), String> {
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

#[test]
fn viewer_lists_channels_and_draws_both_spectra_with_cursors_in_chromium() {
    let Some(chromium) = tool("chromium") else {
        return;
    };
    let t0 = Instant::now();
    let demo = Demo::start(0.0);
    let port = demo.port;
    // Both spectra of the channel exist before the browser asks for them.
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
    // And the signature match, once the demo has built its library.
    wait_for("the signature match", Duration::from_secs(120), || {
        get_json(port, "/api/v1/channels/demo-ball")
            .filter(|(s, v)| *s == 200 && v["report"]["signature_match"]["available"] == true)
            .map(|_| ())
    });
    let t_demo = t0.elapsed();

    let mut b = Browser::launch(&chromium);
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
    let s = session.as_str();
    for m in ["Runtime.enable", "Log.enable", "Page.enable"] {
        b.call(Some(s), m, json!({}));
    }
    b.call(
        Some(s),
        "Emulation.setDeviceMetricsOverride",
        json!({"width": 1280, "height": 1100, "deviceScaleFactor": 1, "mobile": false}),
    );
    // The error collector works: a console error on the blank page is seen, then cleared.
    b.eval(s, "console.error('probe'), 1");
    wait_for("the probe console error", Duration::from_secs(5), || {
        let _ = b.eval(s, "1");
        (!b.errors().is_empty()).then_some(())
    });
    b.events.clear();

    // The channel list.
    b.call(
        Some(s),
        "Page.navigate",
        json!({"url": format!("http://127.0.0.1:{port}/")}),
    );
    let rows = wait_for("both channels listed", Duration::from_secs(20), || {
        let v = b.eval(
            s,
            "[...document.querySelectorAll('#channels tr.ch')].map(tr => [...tr.cells].map(td => td.textContent))",
        );
        let rows = v.as_array()?.clone();
        let ids: Vec<&str> = rows.iter().filter_map(|r| r[0].as_str()).collect();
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
    }
    let list_png = target_dir().join("channels.png");
    b.screenshot(s, &list_png);

    // A click opens the ball channel's page, which draws both spectra with cursors.
    b.eval(
        s,
        "document.querySelector('tr.ch[data-id=\"demo-ball\"]').click(), 1",
    );
    let px = wait_for("both spectra drawn", Duration::from_secs(20), || {
        let hash = b.eval(s, "location.hash");
        if hash != "#/channel/demo-ball" {
            return None;
        }
        let px = b.eval(s, CANVAS_PIXELS);
        canvases_ok(&px).ok().map(|_| px)
    });
    let verdict = b.eval(s, "document.getElementById('verdict').textContent");
    let matched = b.eval(s, "document.getElementById('match').textContent");
    assert!(
        matched.as_str().is_some_and(|m| m.contains("similarity")),
        "the page shows the signature match: {matched}"
    );
    let lines = b.eval(s, "document.querySelectorAll('#lines tr').length");
    assert!(
        lines.as_u64() > Some(5),
        "the defect-line table has rows: {lines}"
    );
    let page_png = target_dir().join("demo-ball.png");
    let bytes = b.screenshot(s, &page_png);

    // Zoomed on the cursors, the raw spectrum still holds its trace and every cursor,
    // and the cursors spread out: more pixels of them than across the whole band.
    b.eval(s, "document.getElementById('raw-zoom').click(), 1");
    let zoomed = b.eval(s, CANVAS_PIXELS);
    canvases_ok(&zoomed).unwrap_or_else(|e| panic!("zoomed: {e}"));
    let cursor_pixels = |p: &Value| -> u64 {
        p["raw"]["families"]
            .as_object()
            .map_or(0, |m| m.values().filter_map(Value::as_u64).sum())
    };
    assert!(
        cursor_pixels(&zoomed) > cursor_pixels(&px),
        "zooming separates the cursors: {} then {}",
        px["raw"],
        zoomed["raw"]
    );
    b.screenshot(s, &target_dir().join("demo-ball-zoomed.png"));

    // Live: the page redraws itself (status time changes) and stays drawn.
    let first = b.eval(s, "document.getElementById('status').textContent");
    wait_for("a live refresh", Duration::from_secs(10), || {
        let now = b.eval(s, "document.getElementById('status').textContent");
        (now != first).then_some(())
    });
    let again = b.eval(s, CANVAS_PIXELS);
    canvases_ok(&again).unwrap_or_else(|e| panic!("after a refresh: {e}"));
    let status = b.eval(s, "document.getElementById('status').textContent");
    assert!(
        status.as_str().is_some_and(|t| t.starts_with("updated ")),
        "status: {status}"
    );

    let errors = b.errors();
    assert!(errors.is_empty(), "console errors:\n{}", errors.join("\n"));
    eprintln!(
        "viewer: {} rows; demo-ball: {verdict}; raw {} / env {}; screenshots {} and {} ({bytes} bytes); demo ready after {t_demo:.1?}, done after {:.1?}",
        rows.len(),
        px["raw"],
        px["env"],
        list_png.display(),
        page_png.display(),
        t0.elapsed()
    );
    drop(b);
    drop(demo);
}
