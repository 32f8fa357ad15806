//! A lab session at the station, from its page in headless Chromium (through its HTTP API
//! when Chromium is not installed) against `spfc demo --station … --hold`: the scenario's path,
//! then goal after goal, each typed, previewed and sent with Go on the page. Every Go forms the robots into the new plan's
//! slots and starts: the first robot moves within 2 s of Go, no agent starts out of its slot
//! (forming timed out), and the front agent parks within 5 cm of the goal. The first goal
//! ends on a quarter circle, so the formation parks along an arc: a next plan led in by a
//! straight would put the followers' slots ~20 cm from where they stand. Then a three-goal
//! mission, drafted on the page in headless Chromium (added, one deleted, reordered; `POST
//! /api/mission` without Chromium), runs its goals in order, and Ctrl-C ends the session with exit 0.

mod common;
#[path = "common/station.rs"]
mod station;
#[path = "common/webdriver.rs"]
mod webdriver;

use common::read_truth;
use station::{Demo, all_are, all_at_the_end, start_lines, unix_s, wait_for};
use std::time::Duration;

/// Go to `goal` (x, y, heading in degrees) and wait until parked there; returns (seconds from
/// Go to the first wheel command, front agent's miss in m).
fn go_to(d: &Demo, browser: Option<&webdriver::Browser>, goal: [f64; 3]) -> (f64, f64) {
    let go_at = match browser {
        // From the page, as the operator does: the goal typed, Preview, Go.
        Some(b) => {
            b.type_into("#goal-x", &goal[0].to_string());
            b.type_into("#goal-y", &goal[1].to_string());
            b.type_into("#goal-theta", &goal[2].to_string());
            b.click("#set-goal");
            wait_for(Duration::from_secs(5), "the goal previewed", || {
                let p = &d.state()["path"];
                p["sent"].is_null()
                    && p["goal"]["x"].as_f64() == Some(goal[0])
                    && p["goal"]["y"].as_f64() == Some(goal[1])
            });
            let go_at = unix_s();
            b.click("#go");
            let reply = || {
                b.eval("return document.getElementById('reply').textContent;")
                    .as_str()
                    .unwrap_or("")
                    .to_string()
            };
            wait_for(Duration::from_secs(5), "Go sent, on the page", || {
                reply().starts_with("Go sent")
            });
            go_at
        }
        None => {
            let body = format!(
                "{{\"x\":{},\"y\":{},\"theta_deg\":{}}}",
                goal[0], goal[1], goal[2]
            );
            let (code, r) = d.control("/api/goal", &body);
            assert_eq!(code, 200, "goal {goal:?}: {r}");
            let go_at = unix_s();
            let (code, r) = d.control("/api/go", "");
            assert_eq!(code, 200, "go {goal:?}: {r}");
            go_at
        }
    };
    // Forming's timeout is 15 s: a start that waited for it still comes within 25 s.
    wait_for(Duration::from_secs(25), "running after Go", || {
        all_are(&d.state(), "running")
    });
    wait_for(Duration::from_secs(60), "parked at the goal", || {
        all_at_the_end(&d.state())
    });
    std::thread::sleep(Duration::from_millis(500));
    let truth = read_truth(&d.out.join("truth.csv"));
    // The first wheel command after Go (parked robots are commanded 0): forming or the start.
    let moved = truth
        .iter()
        .filter(|t| t.t + d.emu0 >= go_at && t.cmd != [0.0, 0.0])
        .map(|t| t.t + d.emu0 - go_at)
        .fold(f64::INFINITY, f64::min);
    let front = truth.iter().rev().find(|t| t.robot == 1).unwrap();
    (moved, (front.x - goal[0]).hypot(front.y - goal[1]))
}

#[test]
fn every_go_of_a_session_forms_into_the_new_slots_and_starts_in_them() {
    let _one = common::one_demo_at_a_time();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/station-session");
    let mut d = Demo::start(
        &dir,
        "name = \"session\"\nformation = FORMATION\nformed_after = 3.0\nduration = 30.0\n\
         [path]\nfrom = [0.0, 0.0, 0.0]\nto = [1.0, 0.0, 0.0]\nradius = 1.0\n\
         [controller]\nwheel_speed_max = 0.5\n",
    );
    // The session from the page when Chromium is installed (through the API otherwise).
    let browser = webdriver::find().ok().map(|_| {
        let b = webdriver::Browser::start(dir.join("chromium-profile"));
        b.goto(&format!("http://{}/?token={}", d.http, d.token));
        b
    });
    wait_for(Duration::from_secs(40), "the scenario's path done", || {
        all_at_the_end(&d.state())
    });
    // (2, 1.05, 90°) from (1, 0, 0°) at R = 1 m: a quarter circle and 5 cm of straight, so the
    // followers park on the arc.
    for (k, goal) in [[2.0, 1.05, 90.0], [2.0, 2.2, 90.0], [0.5, 3.2, 180.0]]
        .into_iter()
        .enumerate()
    {
        let (moved, miss) = go_to(&d, browser.as_ref(), goal);
        eprintln!(
            "Go {} to {goal:?}: first motion {moved:.2} s after Go, front agent {:.1} cm from \
             the goal",
            k + 1,
            miss * 100.0
        );
        for id in 1..=3 {
            let starts = start_lines(&d.out, id);
            assert_eq!(starts.len(), k + 2, "agent {id}: {starts:?}");
            let last = starts.last().unwrap();
            assert!(
                !last.contains(spfc_logs::start::NOT_IN_SLOT),
                "Go {}: agent {id} started out of its slot: {last}",
                k + 1
            );
        }
        assert!(moved <= 2.0, "Go {}: first motion {moved:.2} s", k + 1);
        assert!(miss <= 0.05, "Go {}: front agent {miss:.3} m off", k + 1);
    }
    // A three-goal mission, run in order: each goal sent once the one before has parked (the
    // formation stands at (0.5, 3.2) facing −x).
    let goals = [[-0.3, 3.2, 180.0], [-1.1, 3.2, 180.0], [-1.9, 3.2, 180.0]];
    // Drafted on the page when Chromium is installed (added out of order with a stray goal,
    // which is deleted, then reordered: what an operator does), else sent to the API.
    match &browser {
        Some(b) => {
            for g in [goals[2], goals[0], [5.0, 5.0, 0.0], goals[1]] {
                b.type_into("#goal-x", &g[0].to_string());
                b.type_into("#goal-y", &g[1].to_string());
                b.type_into("#goal-theta", &g[2].to_string());
                b.click("#mission-add");
            }
            // [C, A, stray, B]: delete the stray, then A up and B up: [A, B, C].
            b.click("#mission-list li:nth-child(3) button[title=delete]");
            b.click("#mission-list li:nth-child(2) button[title=earlier]");
            b.click("#mission-list li:nth-child(3) button[title=earlier]");
            let drafted = b.eval(
                "return [...document.querySelectorAll('#mission-list li')].map(li => li.textContent);",
            );
            eprintln!("mission drafted on the page: {drafted}");
            b.click("#mission-run");
        }
        None => {
            let body = serde_json::json!({"goals": goals.iter().map(|g| serde_json::json!(
                {"x": g[0], "y": g[1], "theta_deg": g[2]})).collect::<Vec<_>>()});
            let (code, r) = d.control("/api/mission", &body.to_string());
            assert_eq!(code, 200, "{r}");
        }
    }
    wait_for(Duration::from_secs(5), "the mission taken", || {
        !d.state()["mission"].is_null()
    });
    let sent: Vec<[f64; 2]> = d.state()["mission"]["goals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| [g["x"].as_f64().unwrap(), g["y"].as_f64().unwrap()])
        .collect();
    assert_eq!(
        sent,
        goals.iter().map(|g| [g[0], g[1]]).collect::<Vec<_>>(),
        "the mission's goals, in order"
    );
    let mut order = Vec::new();
    wait_for(Duration::from_secs(150), "the mission finished", || {
        let m = d.state()["mission"].clone();
        let driving = m["goals"]
            .as_array()
            .unwrap()
            .iter()
            .position(|g| g["state"] == "driving");
        if let Some(i) = driving
            && order.last() != Some(&i)
        {
            order.push(i);
            if i == 1
                && let Some(b) = &browser
            {
                std::thread::sleep(Duration::from_secs(3));
                std::fs::write(dir.join("station-mission.png"), b.screenshot()).unwrap();
            }
        }
        assert!(m["failed"].is_null(), "{m}");
        m["finished"] == true
    });
    wait_for(Duration::from_secs(10), "parked at the last goal", || {
        all_at_the_end(&d.state())
    });
    std::thread::sleep(Duration::from_millis(500));
    let truth = read_truth(&d.out.join("truth.csv"));
    let front = truth.iter().rev().find(|t| t.robot == 1).unwrap();
    let last = goals[2];
    let miss = (front.x - last[0]).hypot(front.y - last[1]);
    eprintln!(
        "mission: goals driven in the order {order:?}, front agent {:.1} cm from the last",
        miss * 100.0
    );
    drop(browser);
    assert_eq!(order, [0, 1, 2]);
    assert!(miss <= 0.05, "{miss}");
    for id in 1..=3 {
        let starts = start_lines(&d.out, id);
        assert_eq!(
            starts.len(),
            7,
            "agent {id}: the scenario, 3 Go's, 3 goals: {starts:?}"
        );
        assert!(
            starts
                .iter()
                .all(|l| !l.contains(spfc_logs::start::NOT_IN_SLOT)),
            "agent {id}: {starts:?}"
        );
    }
    // With --hold, Ctrl-C ends the session: every goal reached, nothing failed, so exit 0 and
    // metrics.json says complete.
    let status = d
        .interrupt(Duration::from_secs(60))
        .expect("the demo ends on Ctrl-C");
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.out.join("metrics.json")).unwrap())
            .unwrap();
    eprintln!(
        "Ctrl-C: {status}, complete {}, incomplete {}",
        metrics["complete"], metrics["incomplete"]
    );
    assert!(status.success(), "{status}: {}", metrics["incomplete"]);
    assert_eq!(metrics["complete"], true, "{}", metrics["incomplete"]);
}
