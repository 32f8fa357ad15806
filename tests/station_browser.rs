//! The lab station in a real browser: headless Chromium (Debian's `chromium` and
//! `chromium-driver`, installed by .ci/run) driven over WebDriver against
//! `spfc demo --station … --hold` on a short straight path. From the page and from
//! `/api/state`: the robots where the emulator's ground truth had them within the last 0.15 s
//! (±3 cm), ≥ 10 updates a second; the map fits the robots and zooms by the wheel; a previewed
//! goal shows each robot against its start slot; a goal typed into the page plus Go drives the
//! front agent within 5 cm of it, the plan shown by a short id and no debug text; Stop all by
//! the Space key halfway zeroes every robot's wheel commands within 0.3 s (ground truth) and
//! each agent's acknowledgement time is shown; Resume finishes; control without the token is
//! refused (401/403); the agents' status reports fill the table (battery, OI mode, step p99,
//! neighbours, loss); an agent killed and restarted shows silent (its neighbours degraded),
//! then live again; a browser that leaves and comes back gets updates again; Escape stops all
//! while parked; without the token the page is view-only; the station outlives the browser.

mod common;
#[path = "common/station.rs"]
mod station;
#[path = "common/webdriver.rs"]
mod webdriver;

use common::{SPFC, Truth, read_truth};
use serde_json::Value;
use station::{request, signal, state, unix_s, wait_for};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A process of the test's own (the restarted agent), interrupted and reaped on drop.
struct Own(Child);

impl Drop for Own {
    fn drop(&mut self) {
        // SIGINT ends it cleanly.
        signal(self.0.id() as i32, 2);
        let t0 = Instant::now();
        while self.0.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Every robot in `seen` ((id, x, y)) within 3 cm of a ground-truth pose of the interval
/// [t0 − 0.15 s, t1] (UNIX s) — truth times are emulator times, `emu0` UNIX s.
fn assert_near_truth(
    truth: &[Truth],
    emu0: f64,
    t0: f64,
    t1: f64,
    seen: &[(usize, f64, f64)],
    what: &str,
) {
    for &(id, x, y) in seen {
        let best = truth
            .iter()
            .filter(|t| t.robot == id && t.t + emu0 >= t0 - 0.15 && t.t + emu0 <= t1)
            .map(|t| (t.x - x).hypot(t.y - y))
            .fold(f64::INFINITY, f64::min);
        eprintln!("{what}: robot {id} {:.1} mm from its truth", best * 1000.0);
        assert!(
            best <= 0.03,
            "{what}: robot {id} at ({x:.3}, {y:.3}) is {best:.3} m from its truth of the last 0.15 s"
        );
    }
}

fn page_robots(b: &webdriver::Browser) -> Vec<(usize, f64, f64)> {
    let v = b.eval(
        "return [...document.querySelectorAll('[data-agent]')].map(e => \
         [+e.dataset.agent, +e.dataset.x, +e.dataset.y]);",
    );
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r[0].as_u64().unwrap() as usize,
                r[1].as_f64().unwrap(),
                r[2].as_f64().unwrap(),
            )
        })
        .collect()
}

/// The pid of `parent`'s child whose command line names `arg` (the demo's agent processes).
fn child_pid(parent: u32, arg: &str) -> Option<i32> {
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: i32 = e.file_name().to_str()?.parse().ok()?;
        let stat = std::fs::read_to_string(e.path().join("stat")).ok()?;
        // Fields after the command name, which is in parentheses: state, ppid, ...
        let ppid: u32 = stat
            .rsplit_once(')')?
            .1
            .split_whitespace()
            .nth(1)?
            .parse()
            .ok()?;
        let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
        (ppid == parent && String::from_utf8_lossy(&cmd).contains(arg)).then_some(pid)
    })
}

#[test]
fn the_station_page_shows_the_lab_and_drives_it_to_a_goal_with_stop_and_resume() {
    if let Err(why) = webdriver::find() {
        eprintln!("SKIPPED: {why} (apt-get install chromium chromium-driver; .ci/run does)");
        return;
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/station-test");
    // A 1 m straight first path, so the formation is parked ~10 s after the start; agent 3's
    // wheels are held from 0.3 s to 3 s after the start (it stalls, the page must say so).
    let demo = station::Demo::start(
        &dir,
        "name = \"station\"\nformation = FORMATION\nformed_after = 3.0\nduration = 30.0\n\
         [path]\nfrom = [0.0, 0.0, 0.0]\nto = [1.0, 0.0, 0.0]\nradius = 1.0\n\
         [controller]\nwheel_speed_max = 0.5\n\
         [[fault]]\nagent = 3\nkind = \"hold\"\nfrom = 0.3\nto = 3.0\n",
    );
    let (http, token, out) = (demo.http.clone(), demo.token.clone(), demo.out.clone());
    // The truth's time 0 as the emulator states it (UNIX ns), not the demo's estimate.
    let emu0 = demo.emu0;
    let info: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("station.json")).unwrap()).unwrap();
    let estimate = info["emu_t0_unix_ns"].as_u64().unwrap() as f64 / 1e9;
    eprintln!(
        "emulator clock: {:.1} ms after the demo's estimate",
        (emu0 - estimate) * 1e3
    );
    let stderr = std::fs::read_to_string(dir.join("demo.stderr")).unwrap();
    assert!(
        stderr
            .lines()
            .any(|l| l.contains("token") && l.contains(&token)),
        "{stderr}"
    );

    // Control without the token is refused; the view is open.
    let goal = r#"{"x":2.6,"y":0.5,"theta_deg":0}"#;
    assert_eq!(request(&http, "POST", "/api/go", None, "").0, 401);
    assert_eq!(
        request(&http, "POST", "/api/stop", Some("Bearer nope"), "").0,
        403
    );
    assert_eq!(
        request(
            &http,
            "POST",
            "/api/goal",
            Some(&format!("Basic {token}")),
            goal
        )
        .0,
        401
    );

    let browser = webdriver::Browser::start(dir.join("chromium-profile"));
    browser.goto(&format!("http://{http}/?token={token}"));
    // What the map (data-status) and the table (status cell) show for agent `id`.
    let shown = |id: u32| {
        browser
            .eval(&format!(
                "const g = document.querySelector('[data-agent=\"{id}\"]'), \
                 c = document.querySelector('#agent-{id} [data-col=status]'); \
                 return (g ? g.dataset.status : '?') + '/' + (c ? c.textContent : '?');"
            ))
            .as_str()
            .unwrap()
            .to_string()
    };
    // Parked at the end of the first path: every agent heard, every robot on the map. On the
    // way, the held agent 3 is shown stalled (map and table, and in /api/state).
    let (mut stalled_page, mut stalled_api) = (false, false);
    wait_for(Duration::from_secs(40), "the first path done", || {
        let s = state(&http);
        stalled_api |= s["agents"][2]["status"] == "stalled" && s["agents"][2]["stalled"] == true;
        stalled_page |= shown(3) == "stalled/stalled";
        s["agents"]
            .as_array()
            .unwrap()
            .iter()
            .all(|a| a["status"] == "parked")
            && page_robots(&browser).len() == 3
    });
    eprintln!("held agent 3 shown stalled: page {stalled_page}, /api/state {stalled_api}");
    // The map fits what is on the floor: the robots and the path span a good part of it,
    // none outside.
    let extent = browser.eval(
        "const b = [...document.querySelectorAll('#robots circle')].map(c => [+c.getAttribute('cx'), +c.getAttribute('cy')]); \
         const xs = b.map(p => p[0]), ys = b.map(p => p[1]); \
         return [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];",
    );
    let e: Vec<f64> = extent
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    eprintln!(
        "robots on the map: x {:.0}..{:.0} px, y {:.0}..{:.0} px of 640",
        e[0], e[1], e[2], e[3]
    );
    assert!(
        e[0] >= 0.0 && e[1] <= 640.0 && e[2] >= 0.0 && e[3] <= 640.0,
        "a robot off the map: {e:?}"
    );
    assert!(
        (e[1] - e[0]).max(e[3] - e[2]) >= 0.15 * 640.0,
        "the robots are a few pixels of the map: {e:?}"
    );
    // Zoom by the wheel about the map's centre, then fit again.
    let spread = || {
        let a = browser.eval("return screenOf(0, 0).concat(screenOf(1, 0));");
        a[2].as_f64().unwrap() - a[0].as_f64().unwrap()
    };
    let before = spread();
    browser.eval(
        "const r = document.getElementById('map').getBoundingClientRect(); \
         document.getElementById('map').dispatchEvent(new WheelEvent('wheel', {deltaY: -100, \
         clientX: r.left + r.width / 2, clientY: r.top + r.height / 2, cancelable: true})); return 0;",
    );
    let zoomed = spread();
    browser.click("#fit");
    std::thread::sleep(Duration::from_millis(200));
    eprintln!(
        "1 m on the map: {before:.1} px, zoomed {zoomed:.1} px, fit again {:.1} px",
        spread()
    );
    assert!((zoomed / before - 1.2).abs() < 0.01, "{before} → {zoomed}");
    // The robots may have crept a few millimetres since: the fit is the same within 2 %.
    assert!(
        (spread() / before - 1.0).abs() < 0.02,
        "fit: {} px, was {before}",
        spread()
    );
    assert!(
        stalled_page && stalled_api,
        "the held agent was never shown stalled"
    );

    // The agents' status reports: battery, OI mode, control-step p99, neighbours
    // heard, consensus loss and reason, in /api/state and in the page's table.
    // (A report is up to 1/5 s older than the state message that said "parked".)
    wait_for(
        Duration::from_secs(5),
        "every agent's report: a p99, at the end",
        || {
            state(&http)["agents"].as_array().unwrap().iter().all(|a| {
                a["step_p99_us"].as_f64().is_some_and(|p| p > 0.0) && a["reason"] == "end_of_path"
            })
        },
    );
    std::thread::sleep(Duration::from_millis(200));
    let api = state(&http);
    let cells = browser.eval(
        "return [...document.querySelectorAll('#agents tbody tr')].map(tr => Object.fromEntries(\
         [...tr.children, ...document.getElementById('health-' + tr.children[0].textContent).children]\
         .map(td => [td.dataset.col, td.textContent])));",
    );
    for (a, c) in api["agents"]
        .as_array()
        .unwrap()
        .iter()
        .zip(cells.as_array().unwrap())
    {
        let id = &a["id"];
        eprintln!(
            "agent {id}: battery {} V ({}%), OI {}, step p99 {} µs, neighbours {}/{}, \
             consensus {} accepted {} lost, reason {}; page: {c}",
            a["battery_v"],
            a["battery_pct"],
            a["oi_mode"],
            a["step_p99_us"],
            a["neighbours_heard"],
            a["neighbours_total"],
            a["consensus_accepted"],
            a["consensus_lost"],
            a["reason"]
        );
        let volts = a["battery_v"].as_f64().unwrap_or(f64::NAN);
        assert!((13.0..=16.5).contains(&volts), "agent {id}: {a}");
        assert!(
            a["battery_pct"]
                .as_f64()
                .is_some_and(|p| p > 0.0 && p <= 100.0),
            "{a}"
        );
        assert!(
            matches!(a["oi_mode"].as_str(), Some("safe" | "full")),
            "{a}"
        );
        assert_eq!(
            (&a["neighbours_heard"], &a["neighbours_total"]),
            (&2.into(), &2.into())
        );
        assert!(
            a["consensus_accepted"].as_u64().is_some_and(|n| n > 100),
            "{a}"
        );
        assert!(
            a["consensus_loss"].as_f64().is_some_and(|l| l < 0.01),
            "{a}"
        );
        assert_eq!(
            (&a["reason"], &a["degraded"], &a["stalled"]),
            (&"end_of_path".into(), &false.into(), &false.into())
        );
        // The page shows the same figures.
        let num = |k: &str| {
            c[k].as_str()
                .and_then(|t| t.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        assert!(
            (num("battery_v") - volts).abs() < 0.02,
            "agent {id}: page {c}"
        );
        assert_eq!(c["oi_mode"], a["oi_mode"], "agent {id}: page {c}");
        assert_eq!(c["neighbours"], "2/2", "agent {id}: page {c}");
        assert!(num("step_p99_us") > 0.0, "agent {id}: page {c}");
        assert_eq!(c["reason"], "end_of_path", "agent {id}: page {c}");
        assert_eq!(c["status"], "parked", "agent {id}: page {c}");
        assert_eq!(c["on_plan"], "this", "agent {id}: page {c}");
        // The rigid body by Motive's name (lab-emu's createN, body N), not assumed.
        let body = format!("create{id} (#{id})");
        assert_eq!(
            (a["body"].as_str(), c["body"].as_str()),
            (Some(&*body), Some(&*body))
        );
    }

    // The demo's first path went out with `spfc plan --send`'s code: the station heard the
    // signed plan, draws it dashed, and every agent drives it.
    let heard = &api["heard_path"];
    let pts = heard["points"].as_array().expect("a heard path");
    let end = |p: &Value| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
    let (first, last) = (end(&pts[0]), end(pts.last().unwrap()));
    eprintln!(
        "heard plan {}: {} m from {first:?} to {last:?}",
        heard["plan"], heard["length"]
    );
    assert!(
        first.0.hypot(first.1) < 1e-6 && (last.0 - 1.0).hypot(last.1) < 1e-6,
        "{heard}"
    );
    assert!(
        api["agents"]
            .as_array()
            .unwrap()
            .iter()
            .all(|a| a["on_plan"] == true),
        "{api}"
    );
    let drawn = browser
        .eval("return document.getElementById('heard-path').getAttribute('points').split(' ').length;")
        .as_f64()
        .unwrap();
    assert!(drawn >= 10.0, "{drawn} points of the heard path on the map");

    // Updates ≥ 10 a second over the WebSocket.
    let n0 = browser
        .eval("return window.stationUpdates;")
        .as_f64()
        .unwrap();
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs(2));
    let n1 = browser
        .eval("return window.stationUpdates;")
        .as_f64()
        .unwrap();
    let rate = (n1 - n0) / t0.elapsed().as_secs_f64();
    eprintln!("page updates: {rate:.1} per second");
    assert!(rate >= 10.0, "{rate:.1} updates/s");

    // The goal through the page's fields, previewed, then Go.
    browser.type_into("#goal-x", "2.6");
    browser.type_into("#goal-y", "0.5");
    browser.type_into("#goal-theta", "0");
    browser.click("#set-goal");
    wait_for(Duration::from_secs(5), "the preview", || {
        state(&http)["path"]["goal"]["x"].as_f64() == Some(2.6)
    });
    // The same goal the thesis's way: pressed on the map at (2.6, 0.5), dragged along +x.
    browser.type_into("#goal-theta", "90");
    browser.click("#set-goal");
    wait_for(Duration::from_secs(5), "the 90° preview", || {
        state(&http)["path"]["goal"]["theta_deg"]
            .as_f64()
            .is_some_and(|t| (t - 90.0).abs() < 1e-6)
    });
    // Rendered (the map grows to hold the path, so pixels are read after it has).
    std::thread::sleep(Duration::from_millis(300));
    let at = browser.eval("return screenOf(2.6, 0.5);");
    let (gx, gy) = (at[0].as_f64().unwrap(), at[1].as_f64().unwrap());
    browser.drag((gx, gy), (gx + 60.0, gy));
    wait_for(Duration::from_secs(5), "the dragged goal", || {
        let g = &state(&http)["path"]["goal"];
        g["theta_deg"].as_f64().is_some_and(|t| t.abs() < 3.0)
    });
    let preview = state(&http)["path"].clone();
    let g = &preview["goal"];
    let off = (g["x"].as_f64().unwrap() - 2.6).hypot(g["y"].as_f64().unwrap() - 0.5);
    eprintln!(
        "goal dragged on the map: {off:.3} m from (2.6, 0.5), heading {:.1}°",
        g["theta_deg"]
    );
    assert!(off < 0.03, "dragged goal {g}");
    assert!(preview["warning"].is_null(), "{preview}");
    // Placement: every robot's start slot on the preview, and how far it stands from it.
    let placement = preview["placement"].as_array().expect("a placement");
    assert_eq!(placement.len(), 3, "{preview}");
    for p in placement {
        let id = p["id"].as_u64().unwrap();
        let cell = browser
            .eval(&format!(
                "return document.querySelector('#agent-{id} [data-col=slot]').textContent;"
            ))
            .as_str()
            .unwrap()
            .to_string();
        eprintln!(
            "agent {id}: {} cm and {}° from its start slot ({}); page: {cell:?}",
            p["dist"].as_f64().unwrap() * 100.0,
            p["angle_deg"],
            p["standing"]
        );
        assert!(
            matches!(p["standing"].as_str(), Some("in_slot" | "forming")),
            "{p}"
        );
        assert!(
            cell == "in slot" || cell.ends_with("to go"),
            "agent {id}: {cell:?}"
        );
    }
    assert!(preview["refused"].is_null(), "{preview}");
    std::fs::write(dir.join("station-placement.png"), browser.screenshot()).unwrap();
    browser.click("#go");
    let go_at = unix_s();
    wait_for(Duration::from_secs(5), "running", || {
        state(&http)["agents"]
            .as_array()
            .unwrap()
            .iter()
            .all(|a| a["status"] == "running")
    });
    std::thread::sleep(Duration::from_secs(1));
    // Plan numbers as short ids, and no debug text.
    let text = |css: &str| {
        browser
            .eval(&format!(
                "return document.querySelector('{css}').textContent;"
            ))
            .as_str()
            .unwrap()
            .to_string()
    };
    let (plan, reply) = (text("#plan"), text("#reply"));
    eprintln!("page: {plan:?} / {reply:?}");
    assert!(plan.contains("plan #"), "{plan:?}");
    for t in [&plan, &reply] {
        let digits = t
            .split(|c: char| !c.is_ascii_digit())
            .map(str::len)
            .max()
            .unwrap_or(0);
        assert!(digits < 6, "a raw number on the page: {t:?}");
        assert!(
            !t.contains('{') && !t.contains("/api/"),
            "debug text: {t:?}"
        );
    }
    // Moving: the front robot's data-x takes ≥ 10 new values a second.
    browser.eval(
        "window.xs = new Set(); new MutationObserver(() => { \
         const e = document.querySelector('[data-agent=\"1\"]'); if (e) window.xs.add(e.dataset.x); }) \
         .observe(document.getElementById('robots'), {childList: true}); return 0;",
    );
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs(1));
    let distinct = browser.eval("return window.xs.size;").as_f64().unwrap();
    let per_s = distinct / t0.elapsed().as_secs_f64();
    eprintln!("front robot's data-x: {per_s:.1} new values per second");
    assert!(per_s >= 10.0, "{per_s:.1} new positions per second");
    // Moving: the page and the API against the truth.
    let mut checks = Vec::new();
    for _ in 0..5 {
        let a = unix_s();
        let page = page_robots(&browser);
        let api: Vec<(usize, f64, f64)> = state(&http)["agents"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                (
                    r["id"].as_u64().unwrap() as usize,
                    r["x"].as_f64().unwrap(),
                    r["y"].as_f64().unwrap(),
                )
            })
            .collect();
        checks.push((a, unix_s(), page, api));
        std::thread::sleep(Duration::from_millis(200));
    }
    let shot = browser.screenshot();
    std::fs::write(dir.join("station.png"), &shot).unwrap();
    // Stop all halfway (the path is ~1.7 m: ~4 s in), by the Space key.
    let stop_at = unix_s();
    browser.press(" ");
    let pressed = unix_s();
    std::thread::sleep(Duration::from_millis(1500));
    let truth = read_truth(&out.join("truth.csv"));
    for (a, b, page, api) in &checks {
        assert_near_truth(&truth, emu0, *a, *b, page, "page");
        assert_near_truth(&truth, emu0, *a, *b, api, "/api/state");
    }
    for robot in 1..=3 {
        let rows: Vec<&Truth> = truth.iter().filter(|t| t.robot == robot).collect();
        let driving = rows
            .iter()
            .filter(|t| t.t + emu0 > go_at + 2.0 && t.t + emu0 < stop_at)
            .any(|t| t.v.abs() > 0.05);
        assert!(driving, "robot {robot} did not drive after Go");
        let zero = rows
            .iter()
            .find(|t| t.t + emu0 >= stop_at && t.cmd == [0.0, 0.0])
            .map(|t| t.t + emu0 - stop_at)
            .unwrap_or_else(|| panic!("robot {robot}: wheels never at 0 after Stop all"));
        eprintln!(
            "robot {robot}: wheel commands 0 {zero:.3} s after the Space key was sent \
             (WebDriver's key action took {:.3} s)",
            pressed - stop_at
        );
        assert!(zero <= 0.3, "robot {robot}: {zero:.3} s");
        let moved = rows
            .iter()
            .filter(|t| t.t + emu0 >= stop_at + zero + 0.01 && t.cmd != [0.0, 0.0])
            .count();
        assert_eq!(moved, 0, "robot {robot} commanded after the stop");
    }
    // Every agent took the plan Go sent (same path hash).
    let s = state(&http);
    let on_plan = s["agents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["on_plan"] == true)
        .count();
    assert_eq!(on_plan, 3, "{s}");
    let acks = state(&http)["agents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["stop_ack"] == true)
        .count();
    assert_eq!(acks, 3, "stop acknowledged by {acks} agents");
    // Each agent's acknowledgement on the page, with the time it took.
    for id in 1..=3 {
        let ack = browser
            .eval(&format!(
                "return document.querySelector('#agent-{id} [data-col=stop_ack]').textContent;"
            ))
            .as_str()
            .unwrap()
            .to_string();
        eprintln!("agent {id}: stop ack {ack:?}");
        let ms: f64 = ack
            .trim_start_matches("✓ ")
            .trim_end_matches(" ms")
            .parse()
            .unwrap_or_else(|_| panic!("agent {id}: stop ack {ack:?}"));
        assert!((0.0..1000.0).contains(&ms), "agent {id}: {ack:?}");
    }
    browser.click("#resume");
    wait_for(Duration::from_secs(30), "parked at the goal", || {
        let s = state(&http);
        s["agents"]
            .as_array()
            .unwrap()
            .iter()
            .all(|a| a["status"] == "parked")
    });
    std::thread::sleep(Duration::from_millis(500));
    let s = state(&http);
    let front = &s["agents"][0];
    let (goal_x, goal_y) = (g["x"].as_f64().unwrap(), g["y"].as_f64().unwrap());
    let miss = (front["x"].as_f64().unwrap() - goal_x).hypot(front["y"].as_f64().unwrap() - goal_y);
    eprintln!("front agent {:.3} m from the goal", miss);
    assert!(miss <= 0.05, "front agent {miss:.3} m from the goal: {s}");
    let last = read_truth(&out.join("truth.csv"));
    let t = last.iter().rev().find(|t| t.robot == 1).unwrap();
    assert!((t.x - goal_x).hypot(t.y - goal_y) <= 0.05, "truth {t:?}");
    // An agent dies without a word (SIGKILL) and comes back: on the page it turns silent and
    // its neighbours degraded, then it is live again (reporting, waiting for a path).
    let agent3 = child_pid(demo.child.id(), "agent3.toml").expect("agent 3's process");
    signal(agent3, 9);
    let killed = Instant::now();
    wait_for(Duration::from_secs(5), "agent 3 silent on the page", || {
        shown(3) == "silent/silent"
    });
    let silent_after = killed.elapsed().as_secs_f64();
    eprintln!("agent 3 silent on the page {silent_after:.2} s after SIGKILL");
    assert!(
        silent_after <= 1.0,
        "silent only {silent_after:.2} s after SIGKILL"
    );
    wait_for(
        Duration::from_secs(5),
        "agents 1 and 2 degraded on the page",
        || shown(1) == "degraded/degraded" && shown(2) == "degraded/degraded",
    );
    std::fs::write(dir.join("station-agent-lost.png"), browser.screenshot()).unwrap();
    let restarted = Own(Command::new(SPFC)
        .args(["run", "--config"])
        .arg(out.join("agent3.toml"))
        .current_dir(&out)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("agent3.restart.log")).unwrap())
        .spawn()
        .unwrap());
    let back = Instant::now();
    wait_for(
        Duration::from_secs(15),
        "agent 3 live again on the page",
        || {
            let s = shown(3);
            let (map, cell) = s.split_once('/').unwrap();
            // Its control loop runs again: a step's reason and the robot's battery reported.
            let a = &state(&http)["agents"][2];
            map == cell
                && !matches!(map, "silent" | "unknown" | "?")
                && a["reason"].as_str().is_some_and(|r| r != "none")
                && a["battery_v"].as_f64().is_some()
        },
    );
    let a3 = state(&http)["agents"][2].clone();
    eprintln!(
        "agent 3 live again on the page ({}) {:.2} s after its restart: {a3}",
        shown(3),
        back.elapsed().as_secs_f64()
    );
    assert!(a3["report_age"].as_f64().is_some_and(|t| t < 0.5), "{a3}");
    assert!(a3["battery_v"].as_f64().is_some(), "{a3}");

    // The browser disconnects (leaves the page) and comes back: updates again.
    browser.goto("about:blank");
    std::thread::sleep(Duration::from_millis(1000));
    assert_eq!(state(&http)["agents"].as_array().unwrap().len(), 3);
    browser.goto(&format!("http://{http}/?token={token}"));
    wait_for(Duration::from_secs(5), "updates after reconnecting", || {
        browser
            .eval("return window.stationUpdates;")
            .as_f64()
            .unwrap()
            >= 10.0
            && page_robots(&browser).len() == 3
    });
    let n0 = browser
        .eval("return window.stationUpdates;")
        .as_f64()
        .unwrap();
    std::thread::sleep(Duration::from_secs(1));
    let n1 = browser
        .eval("return window.stationUpdates;")
        .as_f64()
        .unwrap();
    eprintln!("after reconnecting: {:.0} updates in 1 s", n1 - n0);
    assert!(n1 - n0 >= 10.0, "{} updates/s after reconnecting", n1 - n0);
    assert!(shown(3) != "silent/silent", "{}", shown(3));
    // Escape stops all too, on this page state (parked, nothing previewed to Go): agents 1
    // and 2 acknowledge (the restarted agent 3 has no path, so it sends no state message).
    browser.press("\u{E00C}");
    wait_for(
        Duration::from_secs(3),
        "stop-all by Escape acknowledged",
        || {
            let s = state(&http);
            s["agents"][0]["stop_ack"] == true && s["agents"][1]["stop_ack"] == true
        },
    );
    drop(restarted);
    // Without the token: view only, the controls disabled, the lab still drawn.
    browser.goto(&format!("http://{http}/"));
    wait_for(Duration::from_secs(5), "the view-only page", || {
        page_robots(&browser).len() == 3
    });
    let controls = browser.eval(
        "return ['go', 'set-goal', 'resume', 'stop-all'].map(id => document.getElementById(id).disabled)\
         .concat([document.getElementById('mode').textContent]);",
    );
    eprintln!("view only: disabled go, preview, resume, stop all, mode: {controls}");
    assert_eq!(
        controls,
        serde_json::json!([true, true, true, true, "view only"]),
        "{controls}"
    );

    // The browser goes; the station stays.
    drop(browser);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(state(&http)["agents"].as_array().unwrap().len(), 3);
    let png = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/station.png");
    std::fs::write(&png, &shot).unwrap();
    drop(demo);
}
