//! What `dashboards/` and `deploy/` hold, checked against the real programs:
//!
//! - a real Prometheus scrapes `rotorwatch serve --demo` and evaluates every PromQL
//!   expression of the dashboards and of the alert rules: each must return data;
//! - `promtool` checks the scrape config and the rules and runs the rules' unit tests,
//!   `amtool` checks the Alertmanager config;
//! - `systemd-analyze` verifies the unit and rates its exposure;
//! - the compose file, the Kubernetes manifests, the Grafana provisioning and the
//!   Containerfile are parsed and the fields that matter are checked.
//!
//! A test whose program is missing says why and passes, unless `ROTORWATCH_REQUIRE_DATA=1`
//! (as CI sets): then it fails. `.ci/run` installs the programs.

mod stack;

use rotorwatch::alarms::notify::{AlertRule, ChannelLabels, am_alert};
use rotorwatch::alarms::rules::Level;
use serde_json::Value;
use serde_norway::Value as Yaml;
use stack::{BIN, Demo, encode, get_json, root, tool, wait_for};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn deploy(rel: &str) -> PathBuf {
    root().join("deploy").join(rel)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn yaml(path: &Path) -> Yaml {
    serde_norway::from_str(&read(path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every document of a YAML file.
fn yaml_docs(path: &Path) -> Vec<Yaml> {
    let text = read(path);
    serde_norway::Deserializer::from_str(&text)
        .map(|d| {
            serde::Deserialize::deserialize(d).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        })
        .collect()
}

fn run(cmd: &mut Command) -> Output {
    cmd.output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"))
}

fn assert_ok(what: &str, out: &Output) {
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn s<'a>(v: &'a Yaml, what: &str) -> &'a str {
    v.as_str()
        .unwrap_or_else(|| panic!("{what}: expected a string, found {v:?}"))
}

// ---------------------------------------------------------------------------------------
// The PromQL of the dashboards and the rules, against a real Prometheus.

/// A PromQL expression found in a dashboard, with where it was found.
#[derive(Debug)]
struct Query {
    at: String,
    expr: String,
}

/// Every PromQL expression of a Grafana dashboard: panel targets, annotations, and the
/// metric selectors of the template variables' `label_values(...)`.
fn dashboard_queries(file: &str, v: &Value, at: &str, out: &mut Vec<Query>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let here = format!("{at}.{k}");
                match (k.as_str(), x) {
                    ("expr", Value::String(e)) => out.push(Query {
                        at: format!("{file}{here}"),
                        expr: e.clone(),
                    }),
                    ("definition", Value::String(d)) if d.starts_with("label_values(") => {
                        out.push(Query {
                            at: format!("{file}{here}"),
                            expr: d.clone(),
                        })
                    }
                    _ => dashboard_queries(file, x, &here, out),
                }
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                dashboard_queries(file, x, &format!("{at}[{i}]"), out);
            }
        }
        _ => {}
    }
}

fn dashboards() -> Vec<(String, Value)> {
    let mut out = Vec::new();
    let dir = root().join("dashboards");
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    for p in paths {
        let v: Value = serde_json::from_str(&read(&p))
            .unwrap_or_else(|e| panic!("{}: not JSON: {e}", p.display()));
        out.push((p.file_name().unwrap().to_string_lossy().into_owned(), v));
    }
    assert!(out.len() >= 2, "dashboards/ has fewer than two dashboards");
    out
}

/// Grafana's variables as Grafana would expand them for the demo: the ball-defect
/// channel, its machine, and a rate interval of a minute.
fn substitute(expr: &str) -> String {
    let e = expr
        .replace("$__rate_interval", "1m")
        .replace("$__interval", "15s")
        .replace("$__range", "5m")
        .replace("${channel}", "demo-ball")
        .replace("$channel", "demo-ball")
        .replace("${machine}", "demo-compressor")
        .replace("$machine", "demo-compressor");
    assert!(
        !e.contains('$'),
        "a Grafana variable the test does not know in {expr:?}"
    );
    e
}

/// A real Prometheus on a free port, scraping `targets` every second, with the
/// repository's alert rules loaded.
struct Prometheus {
    child: Child,
    port: u16,
    _dir: tempfile::TempDir,
}

impl Drop for Prometheus {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Prometheus {
    fn start(bin: &Path, target_port: u16) -> Prometheus {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let port = stack::free_port();
        let config = dir.path().join("prometheus.yml");
        let rules = deploy("prometheus/rules/rotorwatch.rules.yml");
        std::fs::write(
            &config,
            format!(
                "global:\n  scrape_interval: 1s\n  evaluation_interval: 1s\n\
                 rule_files:\n  - {}\n\
                 scrape_configs:\n  - job_name: rotorwatch\n    static_configs:\n      \
                 - targets: ['127.0.0.1:{target_port}']\n",
                rules.display()
            ),
        )
        .expect("the test's Prometheus config");
        let log = std::fs::File::create(dir.path().join("prometheus.log")).expect("a log file");
        let child = Command::new(bin)
            .arg(format!("--config.file={}", config.display()))
            .arg(format!(
                "--storage.tsdb.path={}",
                dir.path().join("data").display()
            ))
            .arg(format!("--web.listen-address=127.0.0.1:{port}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("prometheus starts");
        Prometheus {
            child,
            port,
            _dir: dir,
        }
    }

    fn log(&self) -> String {
        std::fs::read_to_string(self._dir.path().join("prometheus.log")).unwrap_or_default()
    }

    /// An instant query: the result vector, or the error Prometheus gave.
    fn query(&self, expr: &str) -> Result<Vec<Value>, String> {
        let path = format!("/api/v1/query?query={}", encode(expr));
        let (status, v) = get_json(self.port, &path)
            .ok_or_else(|| format!("no answer from Prometheus:\n{}", self.log()))?;
        if status != 200 || v["status"] != "success" {
            return Err(format!("HTTP {status}: {v}"));
        }
        match &v["data"]["result"] {
            Value::Array(a) => Ok(a.clone()),
            // A scalar result ("resultType": "scalar"): one value.
            other => Ok(vec![serde_json::json!({"metric": {}, "value": other})]),
        }
    }
}

fn sample(series: &Value) -> f64 {
    series["value"][1]
        .as_str()
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN)
}

/// Splits a rule's `selection <op> <number>` into its parts.
fn split_comparison(expr: &str) -> Option<(&str, &str, f64)> {
    let e = expr.trim();
    let (rest, number) = e.rsplit_once(' ')?;
    let number: f64 = number.parse().ok()?;
    let (selection, op) = rest.trim_end().rsplit_once(' ')?;
    matches!(op, "==" | "!=" | ">" | "<" | ">=" | "<=").then_some((selection.trim(), op, number))
}

#[test]
fn prometheus_evaluates_every_dashboard_and_alert_expression() {
    let Some(prometheus) = tool("prometheus") else {
        return;
    };
    let t0 = Instant::now();
    // The ball defect from the start, so that the defect alert has a series to select.
    let demo = Demo::start(0.0);
    let t_demo = t0.elapsed();
    let prom = Prometheus::start(&prometheus, demo.port);

    // Two scrapes that carry every channel's indicators, with a window analysed between
    // them (else the histograms' rates over the minute are 0/0), and the signature match
    // of both channels (the demo builds its library in its first seconds).
    wait_for(
        "two scrapes of both channels, with their signature match",
        Duration::from_secs(120),
        || {
            let matched = prom.query("rotorwatch_match_available == 1").ok()?;
            if matched.len() != 2 {
                return None;
            }
            let r = prom
                .query("count_over_time(rotorwatch_last_report_timestamp_seconds[1m])")
                .ok()?;
            let analysed = prom
                .query("increase(rotorwatch_window_processing_seconds_count[1m])")
                .ok()?;
            (r.len() == 2
                && r.iter().all(|s| sample(s) >= 2.0)
                && analysed.iter().any(|s| sample(s) > 0.0))
            .then_some(())
        },
    );
    let t_scrapes = t0.elapsed();

    let mut failures = Vec::new();
    let mut count = 0;
    for (file, d) in dashboards() {
        let mut queries = Vec::new();
        dashboard_queries(&file, &d, "", &mut queries);
        assert!(!queries.is_empty(), "{file}: no PromQL found");
        for q in queries {
            count += 1;
            let expr = substitute(&q.expr);
            // label_values(selector, label): the selector must return series carrying
            // the label.
            let (expr, label) = match expr
                .strip_prefix("label_values(")
                .and_then(|x| x.strip_suffix(')'))
            {
                Some(inner) => {
                    let (sel, label) = inner.rsplit_once(',').expect("label_values(m, l)");
                    (sel.trim().to_string(), Some(label.trim().to_string()))
                }
                None => (expr, None),
            };
            match prom.query(&expr) {
                Err(e) => failures.push(format!("{}: {expr}: {e}", q.at)),
                Ok(r) if r.is_empty() => failures.push(format!("{}: {expr}: no data", q.at)),
                Ok(r) if !r.iter().any(|s| sample(s).is_finite()) => {
                    failures.push(format!("{}: {expr}: no finite value: {r:?}", q.at))
                }
                Ok(r) => {
                    if let Some(l) = label
                        && r.iter().any(|s| s["metric"][&l].as_str().is_none())
                    {
                        failures.push(format!("{}: {expr}: a series without label {l}", q.at));
                    }
                }
            }
        }
    }

    let rules = yaml(&deploy("prometheus/rules/rotorwatch.rules.yml"));
    let mut alerts = BTreeSet::new();
    for g in rules["groups"].as_sequence().expect("groups") {
        for r in g["rules"].as_sequence().expect("rules") {
            let name = s(&r["alert"], "alert").to_string();
            let expr = s(&r["expr"], "expr");
            count += 1;
            // As written: a valid query (empty while the demo is healthy).
            if let Err(e) = prom.query(expr) {
                failures.push(format!("rule {name}: {expr}: {e}"));
                continue;
            }
            // With its comparison as `bool`: every selected series, 0 or 1 — so a
            // selection that matches nothing fails here.
            let Some((selection, op, n)) = split_comparison(expr) else {
                failures.push(format!(
                    "rule {name}: {expr}: not of the form `selection <op> <number>`"
                ));
                continue;
            };
            let as_bool = format!("({selection}) {op} bool {n}");
            match prom.query(&as_bool) {
                Err(e) => failures.push(format!("rule {name}: {as_bool}: {e}")),
                Ok(r) if r.is_empty() => failures.push(format!("rule {name}: {as_bool}: no data")),
                Ok(_) => {}
            }
            alerts.insert(name);
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {count} expressions failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
    for a in [
        "RotorwatchBearingDefect",
        "RotorwatchStreamStale",
        "RotorwatchSequenceGapsRising",
        "RotorwatchDown",
    ] {
        assert!(alerts.contains(a), "alert rule {a} is missing");
    }

    // The rules discriminate: on the live demo the defect selection holds for the ball
    // channel only, and the pipeline alerts stay quiet.
    let defect = wait_for(
        "the demo's ball verdict in Prometheus",
        Duration::from_secs(60),
        || {
            let r = prom
                .query(r#"max by (channel, class) (rotorwatch_verdict_class{class=~"outer_race|inner_race|ball|cage"}) == 1"#)
                .ok()?;
            (!r.is_empty()).then_some(r)
        },
    );
    let hits: Vec<(String, String)> = defect
        .iter()
        .map(|s| {
            (
                s["metric"]["channel"].as_str().unwrap_or("").to_string(),
                s["metric"]["class"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect();
    assert_eq!(
        hits,
        vec![("demo-ball".to_string(), "ball".to_string())],
        "only demo-ball is a ball defect"
    );
    for quiet in [
        r#"up{job="rotorwatch"} == 0"#,
        "max by (instance, stream) (rotorwatch_stream_stale) == 1",
    ] {
        assert_eq!(
            prom.query(quiet),
            Ok(vec![]),
            "{quiet} holds on the live demo"
        );
    }

    // Prometheus evaluated the loaded rules without error, and the defect alert is
    // pending (it fires after its 5 minutes).
    let (_, rules_api) = get_json(prom.port, "/api/v1/rules").expect("/api/v1/rules");
    let loaded: Vec<&Value> = rules_api["data"]["groups"]
        .as_array()
        .expect("rule groups")
        .iter()
        .flat_map(|g| g["rules"].as_array().expect("rules"))
        .collect();
    assert_eq!(loaded.len(), alerts.len(), "Prometheus loaded every rule");
    for r in &loaded {
        assert_eq!(r["health"], "ok", "rule {} evaluates: {r}", r["name"]);
    }
    let pending = wait_for(
        "RotorwatchBearingDefect pending",
        Duration::from_secs(30),
        || {
            let (_, a) = get_json(prom.port, "/api/v1/alerts")?;
            a["data"]["alerts"]
                .as_array()?
                .iter()
                .find(|a| a["labels"]["alertname"] == "RotorwatchBearingDefect")
                .cloned()
        },
    );
    assert_eq!(pending["labels"]["channel"], "demo-ball");
    assert_eq!(pending["state"], "pending");
    eprintln!(
        "{count} expressions returned data; demo ready after {t_demo:.1?}, two scrapes after {t_scrapes:.1?}, all done after {:.1?}",
        t0.elapsed()
    );
    drop(demo);
}

#[test]
fn promtool_checks_the_config_and_the_rules_and_runs_their_unit_tests() {
    let Some(promtool) = tool("promtool") else {
        return;
    };
    let dir = deploy("prometheus");
    let t0 = Instant::now();
    let check = run(Command::new(&promtool)
        .args(["check", "config", "prometheus.yml"])
        .current_dir(&dir));
    assert_ok("promtool check config", &check);
    let rules = run(Command::new(&promtool)
        .args(["check", "rules", "rules/rotorwatch.rules.yml"])
        .current_dir(&dir));
    assert_ok("promtool check rules", &rules);
    let tests = run(Command::new(&promtool)
        .args(["test", "rules", "rules/rotorwatch.rules.test.yml"])
        .current_dir(&dir));
    assert_ok("promtool test rules", &tests);
    // Every alert has at least one unit test.
    let text = read(&dir.join("rules/rotorwatch.rules.test.yml"));
    let rules = yaml(&dir.join("rules/rotorwatch.rules.yml"));
    for g in rules["groups"].as_sequence().expect("groups") {
        for r in g["rules"].as_sequence().expect("rules") {
            let name = s(&r["alert"], "alert");
            assert!(
                text.contains(&format!("alertname: {name}\n")),
                "alert {name} has no promtool unit test"
            );
        }
    }
    eprintln!(
        "promtool: config, rules, unit tests ok in {:.1?}",
        t0.elapsed()
    );
}

#[test]
fn amtool_checks_the_alertmanager_config() {
    let Some(amtool) = tool("amtool") else {
        return;
    };
    let config = deploy("alertmanager/alertmanager.yml");
    let out = run(Command::new(&amtool).args(["check-config"]).arg(&config));
    assert_ok("amtool check-config", &out);

    // One vocabulary: every severity of the Prometheus rules and of the daemon's levels
    // is one the routes know, and amtool routes each where it belongs.
    let rules = yaml(&deploy("prometheus/rules/rotorwatch.rules.yml"));
    let mut severities = BTreeSet::new();
    for g in rules["groups"].as_sequence().unwrap() {
        for r in g["rules"].as_sequence().unwrap() {
            severities.insert(s(&r["labels"]["severity"], "severity").to_string());
        }
    }
    for l in [Level::Alert, Level::Danger, Level::SensorFault] {
        severities.insert(l.severity().to_string());
    }
    assert_eq!(
        severities,
        BTreeSet::from(["critical".to_string(), "warning".to_string()]),
        "the rules and the daemon speak one severity vocabulary"
    );
    let route = |labels: &[String]| -> String {
        let out = run(Command::new(&amtool)
            .args(["config", "routes", "test", "--config.file"])
            .arg(&config)
            .args(labels));
        assert_ok("amtool config routes test", &out);
        String::from_utf8_lossy(&out.stdout).trim().to_string()
    };
    for (level, receiver) in [
        (Level::Alert, "maintenance"),
        (Level::SensorFault, "maintenance"),
        (Level::Danger, "on-call"),
    ] {
        let labels = alert_labels(&daemon_alert(
            "m1",
            "de",
            "bearing-verdict",
            "verdict",
            level,
        ));
        assert_eq!(
            route(&labels),
            receiver,
            "the daemon's {} alarm",
            level.name()
        );
    }
    assert_eq!(
        route(&[
            "alertname=RotorwatchDown".into(),
            "severity=critical".into()
        ]),
        "on-call"
    );
    assert_eq!(
        route(&[
            "alertname=RotorwatchBearingDefect".into(),
            "severity=warning".into()
        ]),
        "maintenance"
    );
}

/// The alert the daemon sends Alertmanager for an alarm at `level`.
fn daemon_alert(machine: &str, channel: &str, rule: &str, kind: &str, level: Level) -> Value {
    am_alert(
        channel,
        AlertRule { name: rule, kind },
        level.name(),
        &ChannelLabels {
            machine: machine.into(),
            bearing: "cwru-6205".into(),
        },
        "test",
        0,
        0,
    )
}

/// An alert's labels as amtool takes them: `name=value`, alertname first.
fn alert_labels(alert: &Value) -> Vec<String> {
    let labels = alert["labels"].as_object().expect("labels");
    let mut out = vec![format!(
        "alertname={}",
        labels["alertname"].as_str().unwrap()
    )];
    out.extend(
        labels
            .iter()
            .filter(|(k, _)| *k != "alertname")
            .map(|(k, v)| format!("{k}={}", v.as_str().unwrap())),
    );
    out
}

/// What the rule RotorwatchBearingDefect fires with: its `by` labels and its own.
fn defect_rule_labels(machine: &str, channel: &str) -> Vec<String> {
    let rules = yaml(&deploy("prometheus/rules/rotorwatch.rules.yml"));
    let rule = rules["groups"]
        .as_sequence()
        .unwrap()
        .iter()
        .flat_map(|g| g["rules"].as_sequence().unwrap())
        .find(|r| r["alert"] == "RotorwatchBearingDefect")
        .expect("the rule RotorwatchBearingDefect")
        .clone();
    let expr = s(&rule["expr"], "expr");
    let by = expr
        .split_once("by (")
        .and_then(|(_, rest)| rest.split_once(')'))
        .expect("max by (...)")
        .0;
    let mut out = vec!["alertname=RotorwatchBearingDefect".to_string()];
    for l in by.split(',').map(str::trim) {
        out.push(match l {
            "machine" => format!("machine={machine}"),
            "channel" => format!("channel={channel}"),
            "instance" => "instance=host-1:8080".into(),
            "bearing" => "bearing=cwru-6205".into(),
            "class" => "class=ball".into(),
            other => panic!("the defect rule groups by {other}: give it a test value"),
        });
    }
    out.push(format!(
        "severity={}",
        s(&rule["labels"]["severity"], "severity")
    ));
    out
}

#[test]
fn alertmanager_mutes_the_defect_rule_while_the_daemon_alarm_fires() {
    let (Some(amtool), Some(am)) = (
        tool("amtool"),
        ["/usr/bin/prometheus-alertmanager", "/usr/bin/alertmanager"]
            .into_iter()
            .map(PathBuf::from)
            .find(|p| p.is_file())
            .or_else(|| tool("alertmanager")),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let port = stack::free_port();
    let mut child = Command::new(am)
        .arg(format!(
            "--config.file={}",
            deploy("alertmanager/alertmanager.yml").display()
        ))
        .arg(format!("--storage.path={}", dir.path().display()))
        .arg(format!("--web.listen-address=127.0.0.1:{port}"))
        .arg(format!(
            "--cluster.listen-address=127.0.0.1:{}",
            stack::free_port()
        ))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("Alertmanager starts");
    struct Kill<'a>(&'a mut Child);
    impl Drop for Kill<'_> {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let _kill = Kill(&mut child);
    let url = format!("--alertmanager.url=http://127.0.0.1:{port}");
    wait_for("Alertmanager to answer", Duration::from_secs(30), || {
        stack::http("GET", port, "/-/ready").filter(|(s, _)| *s == 200)
    });
    let add = |labels: &[String]| {
        let out = run(Command::new(&amtool)
            .args(["alert", "add", &url])
            .args(labels));
        assert_ok("amtool alert add", &out);
    };
    // Channel de: the daemon's verdict alarm and the defect rule; channel nde: the rule
    // and an ISO 20816 alarm of the daemon, which is another finding.
    add(&defect_rule_labels("m1", "de"));
    add(&alert_labels(&daemon_alert(
        "m1",
        "de",
        "bearing-verdict",
        "verdict",
        Level::Danger,
    )));
    add(&defect_rule_labels("m1", "nde"));
    add(&alert_labels(&daemon_alert(
        "m1",
        "nde",
        "iso20816-velocity",
        "iso20816",
        Level::Alert,
    )));
    let state = |channel: &str| -> (String, usize) {
        let out = run(Command::new(&amtool)
            .args([
                "alert",
                "query",
                "--active",
                "--inhibited",
                "-o",
                "json",
                &url,
            ])
            .arg("alertname=RotorwatchBearingDefect")
            .arg(format!("channel={channel}")));
        assert_ok("amtool alert query", &out);
        let v: Value = serde_json::from_slice(&out.stdout).expect("amtool's JSON");
        let a = &v.as_array().expect("alerts")[0];
        (
            a["status"]["state"].as_str().unwrap_or("").to_string(),
            a["status"]["inhibitedBy"].as_array().map_or(0, Vec::len),
        )
    };
    wait_for(
        "both defect alerts in Alertmanager",
        Duration::from_secs(20),
        || {
            let out = run(Command::new(&amtool)
                .args([
                    "alert",
                    "query",
                    "--active",
                    "--inhibited",
                    "-o",
                    "json",
                    &url,
                ])
                .arg("alertname=RotorwatchBearingDefect"));
            let v: Value = serde_json::from_slice(&out.stdout).ok()?;
            (v.as_array()?.len() == 2).then_some(())
        },
    );
    let (de_state, de_by) = state("de");
    assert_eq!(
        (de_state.as_str(), de_by),
        ("suppressed", 1),
        "the daemon's verdict alarm mutes the rule's alert"
    );
    let (nde_state, nde_by) = state("nde");
    assert_eq!(
        (nde_state.as_str(), nde_by),
        ("active", 0),
        "an ISO 20816 alarm does not mute a defect"
    );
}

/// The unit's directives, `key -> values` (a key may repeat).
fn unit_directives(text: &str) -> Vec<(String, String, String)> {
    let mut section = String::new();
    let mut out = Vec::new();
    for line in text.lines() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
            continue;
        }
        if let Some(sec) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = sec.to_string();
        } else if let Some((k, v)) = line.split_once('=') {
            out.push((section.clone(), k.trim().to_string(), v.trim().to_string()));
        }
    }
    out
}

#[test]
fn systemd_unit_verifies_and_is_hardened() {
    let unit = deploy("systemd/rotorwatch.service");
    let text = read(&unit);
    let d = unit_directives(&text);
    let get = |k: &str| -> Vec<&str> {
        d.iter()
            .filter(|(s, key, _)| s == "Service" && key == k)
            .map(|(_, _, v)| v.as_str())
            .collect()
    };
    // The fields that matter, before any program runs.
    assert_eq!(get("User"), ["rotorwatch"], "a dedicated user");
    assert_eq!(get("ProtectSystem"), ["strict"]);
    assert_eq!(get("StateDirectory"), ["rotorwatch"]);
    assert!(
        get("ReadWritePaths").contains(&"/dev/shm"),
        "/dev/shm is writable"
    );
    assert!(
        get("ReadWritePaths").contains(&"/tmp/iceoryx2"),
        "iceoryx2's directory is writable"
    );
    assert_eq!(
        get("PrivateTmp"),
        ["no"],
        "iceoryx2 needs the host's /tmp/iceoryx2"
    );
    assert_eq!(
        get("PrivateDevices"),
        ["no"],
        "the publisher's /dev/shm is visible"
    );
    assert_eq!(get("NoNewPrivileges"), ["yes"]);
    assert_eq!(get("CapabilityBoundingSet"), [""], "no capabilities");
    let exec = get("ExecStart");
    assert_eq!(exec.len(), 1);
    assert!(exec[0].contains(" serve --config /etc/rotorwatch/rotorwatch.toml"));
    // The config the unit names passes the daemon's own check.
    let check = run(Command::new(BIN)
        .args(["check-config"])
        .arg(deploy("rotorwatch.toml")));
    assert_ok("rotorwatch check-config deploy/rotorwatch.toml", &check);

    let Some(analyze) = tool("systemd-analyze") else {
        return;
    };
    // verify checks that the programs exist: point them at the binary under test.
    let dir = tempfile::tempdir().expect("a temporary directory");
    let copy = dir.path().join("rotorwatch.service");
    std::fs::write(&copy, text.replace("/usr/local/bin/rotorwatch", BIN)).expect("the unit copy");
    let t0 = Instant::now();
    let out = run(Command::new(&analyze).arg("verify").arg(&copy));
    assert_ok("systemd-analyze verify", &out);
    // verify only warns (exit 0) about unknown keys and bad values: any word about the
    // unit is a failure.
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        !said.contains("rotorwatch.service"),
        "systemd-analyze verify complains:\n{said}"
    );
    // Exposure 2.5 or less on systemd's 0-10 scale (the threshold is in tenths).
    let sec = run(Command::new(&analyze)
        .args(["security", "--offline=yes", "--threshold=25"])
        .arg(&copy));
    let report = String::from_utf8_lossy(&sec.stdout);
    assert!(
        sec.status.success(),
        "systemd-analyze security: exposure above 2.5:\n{report}{}",
        String::from_utf8_lossy(&sec.stderr)
    );
    let level = report
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or("")
        .trim()
        .to_string();
    eprintln!("systemd-analyze: verify ok, {level} ({:.1?})", t0.elapsed());
}

// ---------------------------------------------------------------------------------------
// Compose, Kubernetes, Grafana provisioning, the container build.

fn strings(v: &Yaml) -> Vec<String> {
    v.as_sequence()
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default()
}

/// A compose volume `host:container[:mode]` of a bind mount: the host path (relative to
/// deploy/) must exist.
fn bind_mounts(service: &Yaml) -> Vec<(PathBuf, String)> {
    strings(&service["volumes"])
        .iter()
        .filter(|v| v.starts_with('.') || v.starts_with('/'))
        .map(|v| {
            let mut parts = v.split(':');
            let host = parts.next().unwrap();
            let container = parts.next().expect("host:container").to_string();
            (deploy("").join(host), container)
        })
        .collect()
}

#[test]
fn compose_file_starts_the_demo_with_prometheus_alertmanager_and_grafana() {
    let c = yaml(&deploy("compose.yaml"));
    let svc = &c["services"];
    for name in ["rotorwatch", "prometheus", "alertmanager", "grafana"] {
        assert!(svc[name].is_mapping(), "compose service {name} is missing");
        for (host, _) in bind_mounts(&svc[name]) {
            assert!(
                host.exists(),
                "{name} mounts {} which does not exist",
                host.display()
            );
        }
    }
    let rw = &svc["rotorwatch"];
    let cmd = strings(&rw["command"]);
    assert!(
        cmd.starts_with(&["serve".into(), "--demo".into()]),
        "demo mode: {cmd:?}"
    );
    let bind = cmd
        .iter()
        .position(|a| a == "--bind")
        .map(|i| cmd[i + 1].as_str());
    assert_eq!(
        bind,
        Some("0.0.0.0:8080"),
        "reachable from the other containers"
    );
    assert!(strings(&rw["ports"]).iter().any(|p| p.ends_with(":8080")));
    assert!(
        matches!(rw["ipc"].as_str(), Some("host" | "shareable")),
        "shared memory through the IPC namespace: {:?}",
        rw["ipc"]
    );
    let user = s(&rw["user"], "rotorwatch.user");
    assert!(
        !user.starts_with("0") && !user.starts_with("root"),
        "non-root: {user}"
    );
    let file = deploy("")
        .join(s(&rw["build"]["context"], "build.context"))
        .join(s(&rw["build"]["dockerfile"], "build.dockerfile"));
    assert!(
        file.exists(),
        "the compose build's Containerfile {}",
        file.display()
    );

    // Prometheus gets the repository's scrape config and rules, and scrapes this service.
    let prom = bind_mounts(&svc["prometheus"]);
    assert!(
        prom.iter()
            .any(|(h, c)| h.ends_with("prometheus/prometheus.yml")
                && c == "/etc/prometheus/prometheus.yml")
    );
    assert!(
        prom.iter()
            .any(|(h, c)| h.ends_with("prometheus/rules") && c == "/etc/prometheus/rules")
    );
    let pcfg = yaml(&deploy("prometheus/prometheus.yml"));
    let job = pcfg["scrape_configs"]
        .as_sequence()
        .expect("scrape_configs")
        .iter()
        .find(|j| j["job_name"] == "rotorwatch")
        .expect("a scrape job named rotorwatch (the rules' `up` alert needs it)");
    let targets: Vec<String> = job["static_configs"]
        .as_sequence()
        .expect("static_configs")
        .iter()
        .flat_map(|sc| strings(&sc["targets"]))
        .collect();
    assert_eq!(targets, ["rotorwatch:8080"]);
    let am = strings(&pcfg["alerting"]["alertmanagers"][0]["static_configs"][0]["targets"]);
    assert_eq!(
        am,
        ["alertmanager:9093"],
        "Prometheus sends alerts to the compose Alertmanager"
    );
    let amm = bind_mounts(&svc["alertmanager"]);
    assert!(
        amm.iter()
            .any(|(h, _)| h.ends_with("alertmanager/alertmanager.yml"))
    );

    // Grafana: provisioning and the dashboards folder where the provider looks.
    let g = bind_mounts(&svc["grafana"]);
    let prov = g
        .iter()
        .find(|(_, c)| c == "/etc/grafana/provisioning")
        .expect("Grafana's provisioning mount");
    assert!(prov.0.ends_with("grafana/provisioning"));
    let provider = yaml(&deploy("grafana/provisioning/dashboards/rotorwatch.yaml"));
    let path = s(
        &provider["providers"][0]["options"]["path"],
        "provider path",
    );
    let dash = g
        .iter()
        .find(|(_, c)| c == path)
        .unwrap_or_else(|| panic!("nothing mounted at the provider's path {path}"));
    assert_eq!(
        dash.0.canonicalize().expect("the dashboards folder"),
        root().join("dashboards").canonicalize().unwrap()
    );
    let ds = yaml(&deploy("grafana/provisioning/datasources/prometheus.yaml"));
    assert_eq!(ds["datasources"][0]["type"], "prometheus");
    assert_eq!(
        s(&ds["datasources"][0]["url"], "url"),
        "http://prometheus:9090"
    );
}

/// The Kubernetes objects of deploy/kubernetes, by kind.
fn kube() -> Vec<Yaml> {
    let dir = deploy("kubernetes");
    let mut out = Vec::new();
    for e in std::fs::read_dir(&dir).expect("deploy/kubernetes") {
        let p = e.expect("an entry").path();
        if p.extension().is_some_and(|x| x == "yaml") {
            for d in yaml_docs(&p) {
                if d["kind"] != "Kustomization" {
                    out.push(d);
                }
            }
        }
    }
    out
}

fn one<'a>(objs: &'a [Yaml], kind: &str) -> &'a Yaml {
    let found: Vec<&Yaml> = objs.iter().filter(|o| o["kind"] == kind).collect();
    assert_eq!(found.len(), 1, "one {kind}");
    found[0]
}

/// `selector` (a label map) selects `labels`.
fn selects(selector: &Yaml, labels: &Yaml) -> bool {
    selector
        .as_mapping()
        .is_some_and(|m| !m.is_empty() && m.iter().all(|(k, v)| labels.get(k) == Some(v)))
}

#[test]
fn kubernetes_manifests_carry_what_matters() {
    let objs = kube();
    for o in &objs {
        assert!(o["apiVersion"].is_string(), "apiVersion of {o:?}");
        assert!(o["metadata"]["name"].is_string(), "metadata.name of {o:?}");
        if o["kind"] != "Namespace" {
            assert_eq!(
                o["metadata"]["namespace"], "rotorwatch",
                "{:?}",
                o["metadata"]
            );
        }
    }
    let ds = one(&objs, "DaemonSet");
    assert_eq!(ds["apiVersion"], "apps/v1");
    let pod = &ds["spec"]["template"]["spec"];
    assert_eq!(
        pod["hostIPC"],
        Yaml::Bool(true),
        "hostIPC for the shared memory"
    );
    assert!(selects(
        &ds["spec"]["selector"]["matchLabels"],
        &ds["spec"]["template"]["metadata"]["labels"]
    ));
    assert_eq!(pod["securityContext"]["runAsNonRoot"], Yaml::Bool(true));
    assert!(
        pod["securityContext"]["runAsUser"]
            .as_u64()
            .is_some_and(|u| u > 0)
    );
    let c = &pod["containers"][0];
    assert_eq!(
        c["securityContext"]["readOnlyRootFilesystem"],
        Yaml::Bool(true)
    );
    assert_eq!(
        c["securityContext"]["allowPrivilegeEscalation"],
        Yaml::Bool(false)
    );
    assert_eq!(
        strings(&c["securityContext"]["capabilities"]["drop"]),
        ["ALL"]
    );
    let args = strings(&c["args"]);
    assert!(
        args.starts_with(&["serve".into(), "--config".into()]),
        "{args:?}"
    );
    assert_eq!(c["ports"][0]["name"], "http");
    assert_eq!(c["ports"][0]["containerPort"].as_u64(), Some(8080));
    assert_eq!(c["readinessProbe"]["httpGet"]["path"], "/readyz");
    assert_eq!(c["livenessProbe"]["httpGet"]["path"], "/healthz");
    let mounts: Vec<(String, String)> = c["volumeMounts"]
        .as_sequence()
        .expect("volumeMounts")
        .iter()
        .map(|m| {
            (
                s(&m["name"], "name").into(),
                s(&m["mountPath"], "mountPath").into(),
            )
        })
        .collect();
    let volumes = pod["volumes"].as_sequence().expect("volumes");
    let volume = |path: &str| {
        let (name, _) = mounts
            .iter()
            .find(|(_, p)| p == path)
            .unwrap_or_else(|| panic!("nothing mounted at {path}"));
        volumes
            .iter()
            .find(|v| v["name"] == name.as_str())
            .unwrap_or_else(|| panic!("no volume {name}"))
    };
    assert_eq!(volume("/dev/shm")["hostPath"]["path"], "/dev/shm");
    assert_eq!(volume("/tmp/iceoryx2")["hostPath"]["path"], "/tmp/iceoryx2");
    let config = volume("/etc/rotorwatch");
    let cm_name = s(&config["configMap"]["name"], "configMap.name");

    // The ConfigMap is the repository's example config, which the daemon accepts.
    let cm = one(&objs, "ConfigMap");
    assert_eq!(cm["metadata"]["name"], cm_name);
    let toml = s(&cm["data"]["rotorwatch.toml"], "rotorwatch.toml");
    assert_eq!(
        toml,
        read(&deploy("rotorwatch.toml")),
        "the ConfigMap is deploy/rotorwatch.toml"
    );

    // Service -> pods, ServiceMonitor -> Service, by labels and port name.
    let svc = one(&objs, "Service");
    assert!(
        selects(
            &svc["spec"]["selector"],
            &ds["spec"]["template"]["metadata"]["labels"]
        ),
        "the Service selects the daemon's pods"
    );
    assert_eq!(svc["spec"]["ports"][0]["name"], "http");
    assert_eq!(svc["spec"]["ports"][0]["port"].as_u64(), Some(8080));
    let sm = one(&objs, "ServiceMonitor");
    assert_eq!(sm["apiVersion"], "monitoring.coreos.com/v1");
    assert!(
        selects(
            &sm["spec"]["selector"]["matchLabels"],
            &svc["metadata"]["labels"]
        ),
        "the ServiceMonitor selects the Service"
    );
    assert_eq!(sm["spec"]["endpoints"][0]["port"], "http");
    assert_eq!(sm["spec"]["endpoints"][0]["path"], "/metrics");
    // job label "rotorwatch" as the rules expect: from the Service's label.
    let job_label = s(&sm["spec"]["jobLabel"], "jobLabel");
    assert_eq!(svc["metadata"]["labels"][job_label], "rotorwatch");

    // The PrometheusRule is the rules file, verbatim.
    let pr = one(&objs, "PrometheusRule");
    assert_eq!(
        pr["spec"],
        yaml(&deploy("prometheus/rules/rotorwatch.rules.yml")),
        "PrometheusRule drifted from the rules file"
    );

    // kustomization.yaml lists every manifest.
    let k = yaml(&deploy("kubernetes/kustomization.yaml"));
    let listed: BTreeSet<String> = strings(&k["resources"]).into_iter().collect();
    let files: BTreeSet<String> = std::fs::read_dir(deploy("kubernetes"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".yaml") && n != "kustomization.yaml")
        .collect();
    assert_eq!(listed, files, "kustomization.yaml resources");
}

#[test]
fn containerfile_is_multi_stage_and_runs_without_root() {
    let text = read(&deploy("container/Containerfile"));
    let lines: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect();
    let froms: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].starts_with("FROM "))
        .collect();
    assert!(froms.len() >= 2, "multi-stage: {froms:?}");
    let build_stage = lines[froms[0]]
        .split_whitespace()
        .last()
        .expect("FROM ... AS name");
    assert!(lines[froms[0]].contains(" AS "), "the build stage is named");
    let last = &lines[*froms.last().unwrap()..];
    assert!(
        last.iter()
            .any(|l| l.starts_with(&format!("COPY --from={build_stage} "))),
        "the runtime stage copies the binary from the build stage"
    );
    assert!(
        !last.iter().any(|l| l.contains("cargo ")),
        "no toolchain in the runtime stage"
    );
    let user = last
        .iter()
        .rev()
        .find_map(|l| l.strip_prefix("USER "))
        .expect("a USER in the runtime stage");
    let uid = user.split(':').next().unwrap();
    assert!(uid != "0" && uid != "root", "runs as {user}");
    assert!(
        last.iter()
            .any(|l| l.starts_with("ENTRYPOINT [\"/usr/local/bin/rotorwatch\"]"))
    );
    assert!(
        lines
            .iter()
            .any(|l| l.contains("cargo build --release --locked"))
    );
    // The compose file and the DaemonSet run the same UID, or shared memory between the
    // daemon and a publisher of the same UID would not open.
    let compose = yaml(&deploy("compose.yaml"));
    assert_eq!(
        s(&compose["services"]["rotorwatch"]["user"], "user")
            .split(':')
            .next(),
        Some(uid)
    );
    let ds = kube()
        .into_iter()
        .find(|o| o["kind"] == "DaemonSet")
        .unwrap();
    assert_eq!(
        ds["spec"]["template"]["spec"]["securityContext"]["runAsUser"]
            .as_u64()
            .map(|u| u.to_string()),
        Some(uid.to_string())
    );
}

#[test]
fn dashboards_use_a_datasource_variable_and_link_channels_to_the_viewer() {
    let all = dashboards();
    let uids: BTreeSet<&str> = all
        .iter()
        .map(|(_, d)| d["uid"].as_str().expect("uid"))
        .collect();
    assert_eq!(uids.len(), all.len(), "unique dashboard uids");
    let mut links = 0;
    for (file, d) in &all {
        let vars = d["templating"]["list"].as_array().expect("templating.list");
        assert!(
            vars.iter()
                .any(|v| v["name"] == "datasource" && v["type"] == "datasource"),
            "{file}: a datasource variable"
        );
        let mut stack = vec![d];
        while let Some(v) = stack.pop() {
            match v {
                Value::Object(m) => {
                    if let Some(ds) = m.get("datasource")
                        && ds["type"] == "prometheus"
                    {
                        assert_eq!(ds["uid"], "${datasource}", "{file}: a fixed datasource");
                    }
                    if let Some(Value::String(url)) = m.get("url") {
                        links += 1;
                        assert!(
                            url.starts_with("http://${") && url.contains("}/#/channel/${"),
                            "{file}: a link that is not http://<daemon>/#/channel/<id>: {url}"
                        );
                    }
                    stack.extend(m.values());
                }
                Value::Array(a) => stack.extend(a),
                _ => {}
            }
        }
    }
    assert!(links >= 4, "data links to the viewer: {links}");
    let bearing = all
        .iter()
        .find(|(_, d)| d["uid"] == "rotorwatch-bearing")
        .expect("the per-bearing dashboard");
    let vars = bearing.1["templating"]["list"].as_array().unwrap();
    assert!(
        vars.iter()
            .any(|v| v["name"] == "channel" && v["type"] == "query"),
        "a channel variable"
    );
}

/// The HEALTHCHECK of the runtime stage: its exec-form command.
fn healthcheck_command() -> Vec<String> {
    let text = read(&deploy("container/Containerfile")).replace("\\\n", " ");
    let line = text
        .lines()
        .map(str::trim)
        .find(|l| l.starts_with("HEALTHCHECK "))
        .expect("a HEALTHCHECK in the Containerfile");
    let cmd = line
        .split_once(" CMD ")
        .expect("HEALTHCHECK ... CMD [...]")
        .1;
    serde_json::from_str(cmd.trim()).unwrap_or_else(|e| panic!("HEALTHCHECK CMD {cmd}: {e}"))
}

#[test]
fn containerfile_healthcheck_asks_healthz_of_a_running_daemon() {
    let cmd = healthcheck_command();
    assert_eq!(
        cmd[0], "bash",
        "the slim image has bash, no HTTP client: {cmd:?}"
    );
    let script = cmd.last().unwrap();
    assert!(script.contains("127.0.0.1/8080"), "{script}");
    assert!(script.contains("/healthz"), "{script}");
    let check = |port: u16| {
        Command::new(&cmd[0])
            .args(&cmd[1..cmd.len() - 1])
            .arg(script.replace("127.0.0.1/8080", &format!("127.0.0.1/{port}")))
            .stderr(Stdio::null())
            .status()
            .expect("bash runs")
    };
    let closed = stack::free_port();
    assert!(
        !check(closed).success(),
        "the health check passes with nothing listening"
    );
    let demo = Demo::start(3600.0);
    assert!(
        check(demo.port).success(),
        "the health check fails on a serving daemon:\n{}",
        demo.log()
    );
}

/// The DaemonSet's init container: its shell script and where it mounts each volume.
fn init_step(pod: &Yaml) -> (String, Vec<(String, String)>) {
    let init = &pod["initContainers"][0];
    let cmd = strings(&init["command"]);
    assert_eq!(cmd[..2], ["sh".to_string(), "-c".to_string()], "{cmd:?}");
    let mounts = init["volumeMounts"]
        .as_sequence()
        .expect("the init container's volumeMounts")
        .iter()
        .map(|m| {
            (
                s(&m["name"], "name").into(),
                s(&m["mountPath"], "mountPath").into(),
            )
        })
        .collect();
    (cmd[2].clone(), mounts)
}

fn uid_of_this_process() -> u32 {
    let out = run(Command::new("id").arg("-u"));
    String::from_utf8_lossy(&out.stdout)
        .trim()
        .parse()
        .expect("id -u prints a number")
}

#[test]
fn kubernetes_init_step_lets_the_pod_user_open_its_host_directories() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let objs = kube();
    let ds = one(&objs, "DaemonSet");
    let pod = &ds["spec"]["template"]["spec"];
    let uid = pod["securityContext"]["runAsUser"]
        .as_u64()
        .expect("runAsUser");
    let gid = pod["securityContext"]["runAsGroup"]
        .as_u64()
        .expect("runAsGroup");
    let (script, init_mounts) = init_step(pod);
    // Every hostPath the kubelet may create (root, 0755) is prepared by the init step, at
    // the path the daemon mounts it.
    let daemon_mounts: Vec<(String, String)> = pod["containers"][0]["volumeMounts"]
        .as_sequence()
        .unwrap()
        .iter()
        .map(|m| {
            (
                s(&m["name"], "name").into(),
                s(&m["mountPath"], "mountPath").into(),
            )
        })
        .collect();
    let created: Vec<String> = pod["volumes"]
        .as_sequence()
        .unwrap()
        .iter()
        .filter(|v| v["hostPath"]["type"] == "DirectoryOrCreate")
        .map(|v| s(&v["name"], "name").to_string())
        .collect();
    assert!(created.len() >= 2, "state and iceoryx2: {created:?}");
    for name in &created {
        let at = daemon_mounts.iter().find(|(n, _)| n == name).map(|m| &m.1);
        assert!(at.is_some(), "volume {name} is not mounted in the daemon");
        assert_eq!(
            init_mounts.iter().find(|(n, _)| n == name).map(|m| &m.1),
            at,
            "the init step prepares {name} where the daemon mounts it"
        );
    }

    // The step run here as the kubelet would leave things, then the real daemon as the
    // pod's user on what it prepared: in a mount namespace of its own, the prepared
    // directory is iceoryx2's /tmp/iceoryx2, as the hostPath is in the pod.
    if uid_of_this_process() != 0 {
        if std::env::var("ROTORWATCH_REQUIRE_DATA").as_deref() == Ok("1") {
            panic!("this test prepares directories as root; ROTORWATCH_REQUIRE_DATA=1 requires it");
        }
        eprintln!("skipping: the init step and setpriv need root");
        return;
    }
    let (Some(setpriv), Some(unshare)) = (tool("setpriv"), tool("unshare")) else {
        return;
    };
    // Under the target directory, not /tmp: the daemon's namespace mounts its own /tmp,
    // and UID 10001 must reach every parent.
    let base = tempfile::Builder::new()
        .prefix("kube-hostpath-")
        .tempdir_in(env!("CARGO_TARGET_TMPDIR"))
        .expect("a directory");
    std::fs::set_permissions(base.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let host_dirs = |tag: &str| -> Vec<(String, PathBuf)> {
        created
            .iter()
            .map(|name| {
                let d = base.path().join(format!("{tag}-{name}"));
                std::fs::create_dir(&d).unwrap();
                std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).unwrap();
                (name.clone(), d)
            })
            .collect()
    };
    let mount_of = |name: &str| -> String {
        init_mounts
            .iter()
            .find(|(n, _)| n == name)
            .unwrap()
            .1
            .clone()
    };
    let prepare = |dirs: &[(String, PathBuf)]| {
        let mut local = script.clone();
        for (name, d) in dirs {
            local = local.replace(&mount_of(name), &d.display().to_string());
        }
        assert_ok(
            "the init step",
            &run(Command::new("sh").arg("-c").arg(&local)),
        );
    };
    let stream = stack::unique("kube");
    let config = base.path().join("rotorwatch.toml");
    std::fs::write(
        &config,
        read(&deploy("rotorwatch.toml")).replace("\"compressor-1\"", &format!("{stream:?}")),
    )
    .unwrap();
    std::fs::set_permissions(&config, std::fs::Permissions::from_mode(0o644)).unwrap();
    let dir_of = |dirs: &[(String, PathBuf)], mount: &str| -> PathBuf {
        let (name, _) = init_mounts.iter().find(|(_, p)| p == mount).unwrap();
        dirs.iter().find(|(n, _)| n == name).unwrap().1.clone()
    };
    let start = |dirs: &[(String, PathBuf)], port: u16| -> (Child, PathBuf) {
        let state = dir_of(dirs, "/var/lib/rotorwatch");
        let ice = dir_of(dirs, "/tmp/iceoryx2");
        let log = base.path().join(format!("serve-{port}.log"));
        let child = Command::new(&unshare)
            .args(["--mount", "sh", "-c"])
            .arg(
                "mount --make-rprivate / && mount -t tmpfs tmpfs /tmp && mkdir /tmp/iceoryx2 \
                 && mount --bind \"$1\" /tmp/iceoryx2 && shift && exec \"$@\"",
            )
            .arg("sh")
            .arg(&ice)
            .arg(&setpriv)
            .args([
                format!("--reuid={uid}"),
                format!("--regid={gid}"),
                "--clear-groups".into(),
            ])
            .arg(BIN)
            .args(["serve", "--no-build-signatures", "--config"])
            .arg(&config)
            .arg("--data-dir")
            .arg(&state)
            .args(["--bind", &format!("127.0.0.1:{port}")])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("unshare runs");
        (child, log)
    };

    // As the kubelet leaves them: the daemon cannot open its database and exits.
    let bare = host_dirs("bare");
    let (mut child, log) = start(&bare, stack::free_port());
    let status = wait_for(
        "the daemon on root-owned directories to exit",
        Duration::from_secs(60),
        || child.try_wait().ok().flatten(),
    );
    let said = read(&log);
    assert!(
        !status.success(),
        "the daemon ran on a root-owned data_dir:\n{said}"
    );
    assert!(
        said.contains("unable to open database file"),
        "not the failure the init step prevents:\n{said}"
    );

    // Prepared by the init step: it serves, and its database belongs to the pod's user.
    let prepared = host_dirs("prepared");
    prepare(&prepared);
    for (_, d) in &prepared {
        let m = std::fs::metadata(d).unwrap();
        assert_eq!(
            (u64::from(m.uid()), u64::from(m.gid())),
            (uid, gid),
            "{}",
            d.display()
        );
    }
    let port = stack::free_port();
    let (mut child, log) = start(&prepared, port);
    let t0 = Instant::now();
    let ok = loop {
        if let Ok(Some(status)) = child.try_wait() {
            panic!(
                "the daemon exited ({status}) on prepared directories:\n{}",
                read(&log)
            );
        }
        if stack::http("GET", port, "/healthz").is_some_and(|(s, _)| s == 200) {
            break true;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            break false;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let _ = child.kill();
    let _ = child.wait();
    assert!(ok, "no /healthz in 60 s:\n{}", read(&log));
    let db = dir_of(&prepared, "/var/lib/rotorwatch").join("alarms.sqlite");
    let m =
        std::fs::metadata(&db).unwrap_or_else(|e| panic!("{}: {e}\n{}", db.display(), read(&log)));
    assert_eq!(
        u64::from(m.uid()),
        uid,
        "the database belongs to the pod's user"
    );
    let ice = dir_of(&prepared, "/tmp/iceoryx2");
    let ours = std::fs::read_dir(&ice).map(|d| d.count()).unwrap_or(0);
    assert!(
        ours > 0,
        "iceoryx2 wrote nothing in the prepared {}",
        ice.display()
    );
}
