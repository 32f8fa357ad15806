//! Closed loop: the triangle formation (docs/concepts/method.md §8) as three pure unicycle agents, each
//! with its own `Controller`, neighbour table and consensus, exchanging real encoded and
//! authenticated messages in memory — plus a spoofer whose forged messages must change nothing.

use super::*;
use crate::control::predict::arc;
use crate::control::{Controller, ControllerSettings, PoseObs, Reason, StepInput};
use crate::mpc::MpcParams;
use crate::path::{Path, Pose2};
use crate::spatial::{point_at, project};
use spfc_wire::Key;
use spfc_wire::message::{self, Repr as Message, Status};

const TRIANGLE: &str = include_str!("../../../../config/triangle/formation.toml");

struct Agent {
    id: u32,
    member: Member,
    ctl: Controller,
    table: NeighbourTable,
    pose: Pose2,
    cmd: (f64, f64),
    seq: u64,
    done: bool,
}

#[test]
fn triangle_formation_converges_in_closed_loop_despite_a_spoofer() {
    let key = Key::new(&[0x42; 32]);
    let formation = Formation::parse("triangle/formation.toml", TRIANGLE, key.clone()).unwrap();
    // C-S-C-like: 3 m straight, a left quarter turn of R = 1 m, 3 m straight.
    let path = Path::from_pieces(
        Pose2::default(),
        &[(3.0, 0.0), (std::f64::consts::FRAC_PI_2, 1.0), (3.0, 0.0)],
    )
    .unwrap();
    let mpc = MpcParams::default();
    let limits = CapLimits::from_mpc(&mpc);
    formation.check_path(&path, &limits).unwrap();
    let hash = path_hash(&path);
    let cap = SpeedCap::for_formation(&formation, limits);
    let consensus = ConsensusSettings::new(&formation, 0.0);

    // Start out of formation: agent 1 at s = 1.0 (slot), agent 2 at 0.2 (0.2 m behind its slot
    // at 0.4), agent 3 at 0.6 (0.2 m ahead), each already in its lane.
    let starts = [(1, 1.0), (2, 0.2), (3, 0.6)];
    let mut agents: Vec<Agent> = starts
        .iter()
        .map(|&(id, s)| {
            let member = formation.member(id).unwrap().clone();
            let mut set = ControllerSettings::new(mpc.clone());
            set.ey_ref = member.ey_ref;
            set.actuation_delay = 0.0;
            let (x, y) = point_at(&path, s, member.ey_ref);
            Agent {
                id,
                table: NeighbourTable::new(&formation, id, hash).unwrap(),
                ctl: Controller::new(set, path.clone()).unwrap(),
                member,
                pose: Pose2::new(x, y, 0.0),
                cmd: (0.0, 0.0),
                seq: 1_000,
                done: false,
            }
        })
        .collect();

    let formation_error = |agents: &[Agent]| -> (f64, f64) {
        let sp: Vec<_> = agents.iter().map(|a| project(&path, a.pose)).collect();
        let mut along: f64 = 0.0;
        let mut lateral: f64 = 0.0;
        for (i, a) in agents.iter().enumerate() {
            lateral = lateral.max((sp[i].ey - a.member.ey_ref).abs());
            for (j, b) in agents.iter().enumerate() {
                let want = b.member.delta_s - a.member.delta_s;
                along = along.max(((sp[j].s - sp[i].s) - want).abs());
            }
        }
        (along, lateral)
    };

    let wrong_key = Key::new(&[0x43; 32]);
    let (first_error, _) = formation_error(&agents);
    assert!(first_error > 0.39, "starts out of formation: {first_error}");
    let mut forged = 0u64;
    let mut worst_after = (0.0f64, 0.0f64);
    let mut formed_at = 0.0;
    let mut buf = [0u8; message::LEN];
    let dt = 0.05;
    let mut t = 0.0;
    for k in 0..1200 {
        if k % 2 == 0 {
            let mut outbox: Vec<(u32, [u8; message::LEN])> = Vec::new();
            for a in agents.iter_mut() {
                a.table.update(t);
                let s = project(&path, a.pose).s;
                let r = reference_speed(&consensus, a.member.delta_s, s, t, a.table.active());
                let sdot_ref = r.sdot_ref.min(cap.cap(&path, a.member.delta_s, s));
                let out = a.ctl.step(&StepInput {
                    now: t,
                    pose: Some(PoseObs {
                        pose: a.pose,
                        measured_at: t,
                        received_at: t,
                    }),
                    base_ready: true,
                    sdot_ref,
                    profile: None,
                    shutdown: false,
                    hold: false,
                    form: false,
                    isolated: false,
                });
                a.cmd = (out.v, out.w);
                a.done |= out.reason == Reason::EndOfPath;
                let sp = out.spatial.unwrap();
                let kappa = path.curvature(sp.s);
                a.seq += 1;
                let msg = Message {
                    agent: a.id,
                    epoch: 1,
                    sequence: a.seq,
                    sent_ns: (t * 1e9) as u64,
                    path_hash: hash,
                    s: sp.s,
                    sdot: out.v * sp.epsi.cos() / (1.0 - kappa * sp.ey),
                    ey: sp.ey,
                    status: Status::RUNNING,
                };
                msg.emit(&mut buf, &key).unwrap();
                outbox.push((a.id, buf));
            }
            // The spoofer: a well-formed message claiming agent 1 is 100 m ahead, sealed with
            // the wrong key, to every agent.
            let spoof = Message {
                agent: 1,
                epoch: u64::MAX,
                sequence: u64::MAX,
                sent_ns: 0,
                path_hash: hash,
                s: 100.0,
                sdot: 0.0,
                ey: 0.0,
                status: Status::RUNNING,
            };
            spoof.emit(&mut buf, &wrong_key).unwrap();
            outbox.push((0, buf));
            forged += 1;
            for a in agents.iter_mut() {
                for (from, bytes) in &outbox {
                    let to_me = *from == 0 || a.member.neighbours.contains(from);
                    if !to_me {
                        continue;
                    }
                    match Message::parse_bytes(bytes, &key) {
                        Ok(m) => a
                            .table
                            .accept(&m, t + 0.002, ((t + 0.002) * 1e9) as u64)
                            .unwrap(),
                        Err(spfc_wire::Error::BadMac) => a.table.count_bad_mac(),
                        Err(e) => panic!("{e}"),
                    }
                }
            }
        }
        if agents.iter().any(|a| a.done) {
            break;
        }
        for a in agents.iter_mut() {
            a.pose = arc(a.pose, a.cmd.0, a.cmd.1, dt);
        }
        t += dt;
        let (along, lateral) = formation_error(&agents);
        if along > 0.03 {
            formed_at = t;
        }
        if t > 20.0 {
            worst_after = (worst_after.0.max(along), worst_after.1.max(lateral));
        }
    }
    eprintln!(
        "triangle closed loop: initial formation error {first_error:.3} m, within 3 cm from \
         t = {formed_at:.1} s on; after 20 s to the end (t = {t:.1} s): max formation error \
         {:.4} m, max |e_y - e_y,ref| {:.4} m; {forged} forged messages",
        worst_after.0, worst_after.1
    );
    assert!(t > 25.0, "ran long enough: {t}");
    assert!(
        formed_at < 20.0,
        "formed before the measuring window: {formed_at}"
    );
    // Formed after 20 s, through the turn and to the end of the path.
    assert!(worst_after.0 <= 0.03, "formation error {}", worst_after.0);
    assert!(worst_after.1 <= 0.02, "lateral error {}", worst_after.1);
    for a in &agents {
        let c = a.table.counters();
        assert_eq!(c.bad_mac, forged, "agent {}: {c:?}", a.id);
        assert_eq!((c.timeouts, c.replay, c.other_path), (0, 0, 0), "{c:?}");
        assert!(c.accepted > 200, "{c:?}");
    }
}

#[test]
fn path_message_round_trips_to_the_same_path_and_hash() {
    let path =
        crate::path::dubins::shortest(Pose2::new(0.0, 0.0, 0.0), Pose2::new(4.0, 3.0, 1.5), 0.5)
            .unwrap()
            .path;
    let key = spfc_wire::StationKey::from_seed(&[9; 32]);
    let msg = path_message(&path, 5, 1_700_000_000_000_000_000).unwrap();
    assert_eq!(msg.hash(), path_hash(&path));
    let mut buf = [0u8; spfc_wire::path_msg::MAX_LEN];
    let n = msg.emit(&mut buf, &key).unwrap();
    let back = spfc_wire::path_msg::Repr::parse_bytes(&buf[..n], &key.public()).unwrap();
    let rebuilt = path_from_message(&back).unwrap();
    assert_eq!(rebuilt, path);
    assert_eq!(path_hash(&rebuilt), path_hash(&path));
    // A different goal is a different path.
    let other =
        crate::path::dubins::shortest(Pose2::new(0.0, 0.0, 0.0), Pose2::new(4.0, 3.0, 1.4), 0.5)
            .unwrap()
            .path;
    assert_ne!(path_hash(&other), path_hash(&path));
}
