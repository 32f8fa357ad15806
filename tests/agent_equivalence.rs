//! One agent, two clocks: the executive's control period (`spfc_agent::control::inputs`,
//! `period`, `tell`, with its real formation link and ring) and the lockstep simulator's agent
//! (`spfc_lab::sim::agent::Agent::step`) are fed the same scripted poses, robot states and
//! neighbour messages, and must command the same wheels and report the same state, bit for
//! bit, every period. The script walks through waiting, the synchronised start, tracking off
//! the lane, a base that stops being ready, and a neighbour that falls silent.

use ringbuf::HeapRb;
use ringbuf::traits::{Producer, Split};
use spfc_agent::consensus::{Inbound, WireCounters};
use spfc_agent::control::{self, ControlSettings};
use spfc_agent::link::Link;
use spfc_core::agent::Agent;
use spfc_core::control::Reason;
use spfc_core::formation::{Formation, path_hash};
use spfc_hal::base::{BaseState, OiMode};
use spfc_hal::pose::PoseSample;
use spfc_lab::scenario::{Scenario, resolve};
use spfc_lab::sim::agent::Agent as SimAgent;
use spfc_lab::sim::robot::{Observation, Robot};
use spfc_wire::message::{Repr, Status};
use std::sync::Arc;
use std::time::{Duration, Instant};

const PERIOD: f64 = 0.1;
const STEPS: usize = 260;
/// Mocap latency (s) and how long before the step the frame arrived.
const LATENCY: f64 = 0.008;
const ARRIVED_BEFORE: f64 = 0.004;

/// The triangle with every address on the discard port: the link's sends go nowhere.
fn formation() -> Formation {
    let text = include_str!("../config/triangle/formation.toml")
        .replace("127.0.0.1:7101", "127.0.0.2:9")
        .replace("127.0.0.1:7102", "127.0.0.3:9")
        .replace("127.0.0.1:7103", "127.0.0.4:9");
    Formation::parse("triangle.toml", &text, spfc_wire::Key::new(&[5; 32])).unwrap()
}

/// The scripted world at step k: (now, pose, base state, neighbour messages with arrival).
struct World {
    now: f64,
    pose: (f64, f64, f64),
    base: BaseState,
    inbox: Vec<(Repr, f64)>,
}

fn world(k: usize, sc: &Scenario, hash: u64) -> World {
    let now = 0.013 + k as f64 * PERIOD;
    // The robot starts 6 cm off its lane, 0.2 rad off its heading, and drives along the path
    // from t = 2 s (roughly what a good controller would make of it).
    let s = (0.18 * (now - 2.0)).max(0.0);
    let p = sc.path.pose(s);
    let off = 0.06 * (-(now / 4.0)).exp();
    let pose = (
        p.x - off * p.theta.sin(),
        p.y + off * p.theta.cos(),
        p.theta + 0.2 * (-(now / 3.0)).exp(),
    );
    let mode = if (120..128).contains(&k) {
        OiMode::Passive
    } else {
        OiMode::Safe
    };
    let base = BaseState {
        connected: true,
        mode,
        ..BaseState::default()
    };
    let running = if now > 1.5 {
        Status::RUNNING
    } else {
        Status::empty()
    };
    let mut inbox = Vec::new();
    for (id, ds) in [(2u32, -0.6), (3u32, -0.6)] {
        // Neighbour 3 falls silent for 1.5 s.
        if id == 3 && (170..185).contains(&k) {
            continue;
        }
        let at = now - 0.02;
        inbox.push((
            Repr {
                agent: id,
                epoch: 7,
                sequence: k as u64 + 1,
                sent_ns: ((at - 0.001) * 1e9) as u64,
                path_hash: hash,
                s: (s + ds - 0.03 * (now * 0.7).sin()).max(ds),
                sdot: 0.18,
                ey: 0.01,
                status: Status::READY | running,
            },
            at,
        ));
    }
    World {
        now,
        pose,
        base,
        inbox,
    }
}

#[test]
fn executive_and_simulator_command_the_same_wheels_bit_for_bit() {
    let sc = Scenario::load(&resolve("triangle")).unwrap();
    let f = formation();
    let cfg = spfc_lab::sim::agent_config(&sc, 1).unwrap();
    let member = f.member(1).unwrap().clone();
    let hash = path_hash(&sc.path);
    let make = || {
        Agent::new(
            cfg.agent_settings(Some(&f)),
            Some(sc.path.clone()),
            Some((&f, 0.002)),
        )
        .unwrap()
    };

    // The executive's side: the control period's own functions and a real link.
    let mut exec = make();
    let (mut ring_in, ring_out) = HeapRb::<Inbound>::new(64).split();
    let (_ops_tx, ops_rx) = HeapRb::<spfc_agent::consensus::Taken>::new(8).split();
    let ops = (ops_rx, Arc::new(std::sync::atomic::AtomicU64::new(0)));
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let wire = Arc::new(WireCounters::default());
    let mut link = Link::new(&f, 1, ring_out, ops, sock, wire, "agent1".into()).unwrap();
    let settings = ControlSettings {
        period: Duration::from_secs_f64(PERIOD),
        pose_wait: Duration::ZERO,
        phase_lock: false,
        max_latency: cfg.mocap.max_latency,
        safety: cfg.safety.clone(),
        exit_at_end: false,
        deadline: None,
    };

    // The simulator's side.
    let robot = Robot::new((0.0, 0.0, 0.0), cfg.wheel_base(), &sc.realism, 1);
    let mut sim = SimAgent::new(1, member.delta_s, member.ey_ref, make(), robot);

    let mut reasons = std::collections::BTreeSet::new();
    let (mut moving, mut reports) = (0, 0);
    let stamp = Instant::now();
    for k in 0..STEPS {
        let w = world(k, &sc, hash);
        let received_at = w.now - ARRIVED_BEFORE;
        let (x, y, theta) = w.pose;

        for (msg, at) in &w.inbox {
            let inbound = Inbound {
                msg: *msg,
                received_at: *at,
                received_unix_ns: (at * 1e9) as u64,
            };
            assert!(ring_in.try_push(inbound).is_ok());
        }
        let sample = PoseSample {
            body_id: 1,
            x,
            y,
            theta,
            frame: k as u64,
            latency_s: LATENCY,
            received: stamp,
            parsed: stamp,
        };
        let inputs = control::inputs(
            Some((sample, received_at)),
            &w.base,
            &settings,
            w.now,
            false,
        );
        let t = control::period(&mut exec, Some(&mut link), &inputs);
        control::tell(&mut exec, Some(&mut link), &t);

        sim.inbox.extend(w.inbox.iter().copied());
        sim.frame(Observation {
            x,
            y,
            theta,
            measured_at: received_at - LATENCY,
            received_at,
        });
        sim.receive_frames(w.now);
        let sim_msg = sim.step(w.now, w.base.mode == OiMode::Safe);
        let (v, wz) = sim.core.controller().last_command();

        assert_eq!(
            (t.out.v.to_bits(), t.out.w.to_bits()),
            (v.to_bits(), wz.to_bits()),
            "step {k} (t = {:.3} s, {:?}): executive ({}, {}) vs simulator ({v}, {wz})",
            w.now,
            t.out.reason,
            t.out.v,
            t.out.w
        );
        assert_eq!(Some(t.out.reason), sim.last_reason, "step {k}");
        match (t.report, sim_msg) {
            (Some(r), Some(m)) => {
                assert_eq!(
                    (r.s.to_bits(), r.sdot.to_bits(), r.ey.to_bits(), r.status),
                    (m.s.to_bits(), m.sdot.to_bits(), m.ey.to_bits(), m.status),
                    "step {k}: state reports differ"
                );
                reports += 1;
            }
            (None, None) => {}
            (a, b) => panic!("step {k}: executive reports {a:?}, simulator {b:?}"),
        }
        reasons.insert(t.out.reason.as_str());
        if t.out.v.abs() > 0.01 {
            moving += 1;
        }
    }
    // The script reached every phase, so the comparison covered them.
    for r in [
        Reason::WaitingForStart,
        Reason::Tracking,
        Reason::BasePaused,
    ] {
        assert!(reasons.contains(r.as_str()), "never {r:?}: {reasons:?}");
    }
    assert!(moving > 100, "only {moving} moving steps");
    assert!(reports > 200, "only {reports} reports");
    assert!(exec.team().unwrap().started());
}

/// The executive's operator path: a stop-all arrives as a sticky number (never queued), plans
/// and resumes through the persister's queue. A resume sent before the newest stop-all does
/// not release it, whichever arrives first; a newer one does.
#[test]
fn a_resume_older_than_the_newest_stop_all_never_releases_it() {
    use spfc_agent::consensus::{Operator, Taken};
    use spfc_wire::command::Command;
    use std::sync::atomic::{AtomicU64, Ordering};
    let sc = Scenario::load(&resolve("triangle")).unwrap();
    let f = formation();
    let cfg = spfc_lab::sim::agent_config(&sc, 1).unwrap();
    let mut agent = Agent::new(
        cfg.agent_settings(Some(&f)),
        Some(sc.path.clone()),
        Some((&f, 0.002)),
    )
    .unwrap();
    let (_ring_in, ring_out) = HeapRb::<Inbound>::new(8).split();
    let (mut ops_tx, ops_rx) = HeapRb::<Taken>::new(8).split();
    let stop_all = Arc::new(AtomicU64::new(0));
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let wire = Arc::new(WireCounters::default());
    let mut link = Link::new(
        &f,
        1,
        ring_out,
        (ops_rx, stop_all.clone()),
        sock,
        wire,
        "agent1".into(),
    )
    .unwrap();
    let held = |a: &Agent| a.team().unwrap().operator_stopped();
    let resume = |number| Taken {
        number,
        op: Operator::Command(Command::Resume),
    };
    // Resume 5 still queued when stop-all 6 is raised: the stop holds.
    assert!(ops_tx.try_push(resume(5)).is_ok());
    stop_all.store(6, Ordering::SeqCst);
    link.operator(&mut agent, 1.0);
    assert!(held(&agent), "stop-all 6 holds, resume 5 is older");
    // Resume 7 releases it.
    assert!(ops_tx.try_push(resume(7)).is_ok());
    link.operator(&mut agent, 1.1);
    assert!(!held(&agent), "resume 7 is newer than the stop-all");
    // Stop-all 9 raised while resume 8 waits behind it in the queue: both are seen in one
    // period, the stop first, and the older resume does not undo it.
    assert!(ops_tx.try_push(resume(8)).is_ok());
    stop_all.store(9, Ordering::SeqCst);
    link.operator(&mut agent, 1.2);
    assert!(held(&agent), "stop-all 9 holds, resume 8 is older");
}
