//! `spfc lab init DIR` and `spfc check DIR` as processes: the folder a lab's facts give
//! (formation with the real addresses, fresh owner-only keys, agent files, station script,
//! placement sheet), bad facts refused with the flag or key named and nothing written, and a
//! lab folder broken in each way the folder check knows named by file and key.

mod common;

use common::SPFC;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spfc-labinit-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const ROBOTS: [&str; 6] = [
    "--robot",
    "1,192.168.1.21,/dev/create",
    "--robot",
    "2,192.168.1.22,/dev/create",
    "--robot",
    "3,192.168.1.23,/dev/ttyUSB0",
];

fn init(dir: &Path, extra: &[&str]) -> Output {
    Command::new(SPFC)
        .args(["lab", "init"])
        .arg(dir)
        .args(["--motive", "192.168.1.10", "--station", "192.168.1.5"])
        .args(extra)
        .output()
        .unwrap()
}

fn check(dir: &Path) -> Output {
    Command::new(SPFC).arg("check").arg(dir).output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn mode(p: &Path) -> u32 {
    std::fs::metadata(p).unwrap().permissions().mode() & 0o777
}

#[test]
fn a_lab_folder_from_the_facts_has_real_addresses_fresh_keys_and_passes_the_check() {
    let d = scratch("ok").join("lab");
    let o = init(&d, &[&ROBOTS[..], &["--start", "1,2,90"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    // The formation: the lab's addresses and station, the shipped triangle's shape and gain
    // (2.0, not the thesis's 0.3), keys that are not the shipped test keys (read with
    // test_keys = false, as a real lab's agents read them).
    let f = spfc_config::read_formation(&d.join("formation.toml")).unwrap();
    assert!(!f.test_keys);
    assert_eq!(f.gain, 2.0);
    assert_eq!(f.station, Some("192.168.1.5:7200".parse().unwrap()));
    let addrs: Vec<String> = f.members().iter().map(|m| m.address.to_string()).collect();
    assert_eq!(
        addrs,
        [
            "192.168.1.21:7101",
            "192.168.1.22:7101",
            "192.168.1.23:7101"
        ]
    );
    assert_eq!(mode(&d.join("formation.key")), 0o600);
    assert_eq!(mode(&d.join("station.key")), 0o600);
    assert_eq!(mode(&d.join("station.pub")), 0o644);
    // Fresh keys each time: a second lab gets other ones.
    let d2 = scratch("ok2").join("lab");
    assert!(init(&d2, &ROBOTS).status.success());
    let key = |d: &Path| std::fs::read_to_string(d.join("formation.key")).unwrap();
    assert_ne!(key(&d), key(&d2));
    // Each agent file loads as `spfc run` loads it, with its own netbook and serial device.
    for (id, iface, port) in [
        (1, "192.168.1.21", "/dev/create"),
        (3, "192.168.1.23", "/dev/ttyUSB0"),
    ] {
        let c = spfc_config::load(&d.join(format!("robot{id}.toml"))).unwrap();
        assert_eq!(c.agent.id, id);
        assert_eq!(c.mocap.interface, iface);
        assert_eq!(c.mocap.server, "192.168.1.10:1510");
        assert_eq!(c.robot.port, port);
        assert_eq!(c.log.dir, format!("/var/log/spfc/robot{id}"));
        assert_eq!(c.controller.wheel_speed_max, Some(0.5));
    }
    // The placement: front robot at (1, 2) facing +y; agent 2 is 0.6 m behind and 0.25 m to
    // its left (−x when facing +y): (0.75, 1.4).
    let csv = std::fs::read_to_string(d.join("placement.csv")).unwrap();
    assert!(csv.contains("1,1.0000,2.0000,90.000"), "{csv}");
    assert!(csv.contains("2,0.7500,1.4000,90.000"), "{csv}");
    assert!(csv.contains("3,1.2500,1.4000,90.000"), "{csv}");
    let sheet = std::fs::read_to_string(d.join("placement.md")).unwrap();
    // Motive's frame with Y up: Motive z = −floor y.
    assert!(
        sheet.contains("| 2 | 192.168.1.22 | 0.750 | 1.400 | 90.0 | 0.750 | 0.000 | -1.400 |"),
        "{sheet}"
    );
    let png = std::fs::read(d.join("placement.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let sh = std::fs::read_to_string(d.join("station.sh")).unwrap();
    assert!(
        sh.contains("--mocap 192.168.1.10:1510 --mocap-interface 192.168.1.5"),
        "{sh}"
    );
    assert_eq!(mode(&d.join("station.sh")), 0o755);
    let o = check(&d);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("ok (lab folder: formation \"triangle\" of 3 agents, 3 agent files, station 192.168.1.5:7200)"), "{}", text(&o));
}

#[test]
fn the_same_facts_from_a_file_give_the_same_folder_and_its_errors_name_the_file_and_key() {
    let base = scratch("facts");
    let facts = base.join("facts.toml");
    std::fs::write(
        &facts,
        "motive = \"192.168.1.10\"\nstation = \"192.168.1.5\"\nformation = \"triangle\"\nstart = [1.0, 2.0, 90.0]\n\
         [[robot]]\nid = 1\naddress = \"192.168.1.21\"\nserial = \"/dev/create\"\n\
         [[robot]]\nid = 2\naddress = \"192.168.1.22\"\nserial = \"/dev/create\"\n\
         [[robot]]\nid = 3\naddress = \"192.168.1.23\"\nserial = \"/dev/ttyUSB0\"\n",
    )
    .unwrap();
    let d = base.join("lab");
    let o = Command::new(SPFC)
        .args(["lab", "init"])
        .arg(&d)
        .arg("--facts")
        .arg(&facts)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let csv = std::fs::read_to_string(d.join("placement.csv")).unwrap();
    assert!(csv.contains("2,0.7500,1.4000,90.000"), "{csv}");
    assert!(check(&d).status.success());
    // A bad address in the file: named with the file and the robot's key.
    let bad = std::fs::read_to_string(&facts)
        .unwrap()
        .replace("192.168.1.22", "192.168.1.x");
    std::fs::write(&facts, bad).unwrap();
    let d2 = base.join("lab2");
    let o = Command::new(SPFC)
        .args(["lab", "init"])
        .arg(&d2)
        .arg("--facts")
        .arg(&facts)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("facts.toml") && t.contains("robot[1].address") && t.contains("192.168.1.x"),
        "{t}"
    );
    assert!(!d2.exists(), "wrote a folder for bad facts");
}

/// `spfc lab init` with `args` fails with exit 2, says each of `says`, and writes nothing.
fn refused(name: &str, args: &[&str], says: &[&str]) {
    let base = scratch(name);
    let d = base.join("lab");
    let o = init(&d, args);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{name}: {t}");
    for s in says {
        assert!(t.contains(s), "{name}: {s:?} not in: {t}");
    }
    assert!(!d.exists(), "{name}: wrote {}", d.display());
    let left: Vec<_> = std::fs::read_dir(&base)
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name())
        .collect();
    assert!(left.is_empty(), "{name}: left {left:?}");
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn bad_facts_are_refused_by_name_and_nothing_is_written() {
    refused(
        "dup-address",
        &[
            "--robot",
            "1,192.168.1.21,/dev/create",
            "--robot",
            "2,192.168.1.21,/dev/create",
            "--robot",
            "3,192.168.1.23,/dev/create",
        ],
        &[
            "--robot",
            "192.168.1.21 (robots 1 and 2)",
            "its own address",
        ],
    );
    refused(
        "dup-id",
        &[
            "--robot",
            "1,192.168.1.21,/dev/create",
            "--robot",
            "1,192.168.1.22,/dev/create",
            "--robot",
            "3,192.168.1.23,/dev/create",
        ],
        &["--robot", "id 1", "given twice"],
    );
    refused(
        "unknown-formation",
        &[&ROBOTS[..], &["--formation", "square"]].concat(),
        &["--formation", "square", "triangle, six-lab, twelve-lab"],
    );
    refused(
        "sim-only",
        &[&ROBOTS[..], &["--formation", "six"]].concat(),
        &["--formation", "simulation-only", "six-lab"],
    );
    refused(
        "missing-robot",
        &ROBOTS[..4],
        &["--robot", "ids [1, 2]", "missing [3]"],
    );
    refused(
        "station-on-a-netbook",
        &[
            "--robot",
            "1,192.168.1.5,/dev/create",
            "--robot",
            "2,192.168.1.22,/dev/create",
            "--robot",
            "3,192.168.1.23,/dev/create",
        ],
        &["--robot", "the station's"],
    );
    refused(
        "bad-start",
        &[&ROBOTS[..], &["--start", "1,2"]].concat(),
        &["--start", "X,Y,THETA"],
    );
    // Keys to reuse that cannot be read, or whose secret others can read.
    let keys = scratch("keys-src");
    let k = keys.display().to_string();
    refused(
        "no-keys",
        &[&ROBOTS[..], &["--keys", &k]].concat(),
        &["--keys", "cannot read", "formation.key"],
    );
    let o = Command::new(SPFC)
        .args(["keygen", "--formation"])
        .arg(&keys)
        .arg("--force")
        .output()
        .unwrap();
    assert!(o.status.success());
    std::fs::set_permissions(
        keys.join("formation.key"),
        std::fs::Permissions::from_mode(0o644),
    )
    .unwrap();
    refused(
        "open-key",
        &[&ROBOTS[..], &["--keys", &k]].concat(),
        &["--keys", "mode 644", "chmod 600"],
    );
    // Good keys are reused as they are.
    std::fs::set_permissions(
        keys.join("formation.key"),
        std::fs::Permissions::from_mode(0o600),
    )
    .unwrap();
    let d = scratch("keys-ok").join("lab");
    assert!(
        init(&d, &[&ROBOTS[..], &["--keys", &k]].concat())
            .status
            .success()
    );
    let read = |p: &Path| std::fs::read_to_string(p).unwrap();
    assert_eq!(
        read(&d.join("formation.key")),
        read(&keys.join("formation.key"))
    );
    assert_eq!(
        read(&d.join("station.key")),
        read(&keys.join("station.key"))
    );
}

#[test]
fn an_existing_folder_is_kept_unless_forced() {
    let d = scratch("exists");
    std::fs::write(d.join("notes.txt"), "ours").unwrap();
    let o = init(&d, &ROBOTS);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("not empty; pass --force"), "{}", text(&o));
    let names: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name())
        .collect();
    assert_eq!(names, ["notes.txt"]);
    let o = init(&d, &[&ROBOTS[..], &["--force"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    assert!(d.join("formation.toml").exists() && d.join("notes.txt").exists());
    assert!(check(&d).status.success());
}

/// A fresh lab folder, then `edit` on it, then `spfc check DIR` must fail saying each of `says`.
fn broken(name: &str, edit: impl FnOnce(&Path), says: &[&str]) {
    let d = scratch(&format!("broken-{name}")).join("lab");
    assert!(init(&d, &ROBOTS).status.success());
    edit(&d);
    let o = check(&d);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{name}: {t}");
    for s in says {
        assert!(t.contains(s), "{name}: {s:?} not in: {t}");
    }
    let _ = std::fs::remove_dir_all(d.parent().unwrap());
}

fn replace_in(f: &Path, from: &str, to: &str) {
    let t = std::fs::read_to_string(f).unwrap();
    assert!(t.contains(from), "{from} not in {}", f.display());
    std::fs::write(f, t.replace(from, to)).unwrap();
}

#[test]
fn a_broken_lab_folder_is_named_by_file_key_and_fix() {
    broken(
        "dup-address",
        |d| {
            replace_in(
                &d.join("formation.toml"),
                "192.168.1.22:7101",
                "192.168.1.21:7101",
            )
        },
        &[
            "formation.toml:21: agents.1.address = 192.168.1.21:7101",
            "agent 2 has it too",
        ],
    );
    broken(
        "no-agent-file",
        |d| std::fs::remove_file(d.join("robot3.toml")).unwrap(),
        &["agents.3 = (no agent file)", "[agent] id = 3"],
    );
    broken(
        "stray-agent",
        |d| {
            let t = std::fs::read_to_string(d.join("robot3.toml")).unwrap();
            std::fs::write(d.join("robot4.toml"), t.replace("id = 3", "id = 4")).unwrap();
        },
        &["robot4.toml", "agent.id = 4"],
    );
    broken(
        "dup-id",
        |d| {
            let t = std::fs::read_to_string(d.join("robot3.toml")).unwrap();
            std::fs::write(d.join("robot3b.toml"), t).unwrap();
        },
        &["robot3b.toml: agent.id = 3", "robot3.toml is agent 3 too"],
    );
    broken(
        "no-station",
        |d| {
            replace_in(
                &d.join("formation.toml"),
                "station = \"192.168.1.5:7200\"\n",
                "",
            )
        },
        &["formation.toml: station = (missing)"],
    );
    broken(
        "open-secret",
        |d| {
            std::fs::set_permissions(
                d.join("station.key"),
                std::fs::Permissions::from_mode(0o644),
            )
            .unwrap()
        },
        &["station.key: mode 644", "chmod 600"],
    );
    broken(
        "open-group-key",
        |d| {
            std::fs::set_permissions(
                d.join("formation.key"),
                std::fs::Permissions::from_mode(0o640),
            )
            .unwrap()
        },
        &["key_file", "mode 640", "chmod 600"],
    );
    broken(
        "two-motives",
        |d| {
            replace_in(
                &d.join("robot2.toml"),
                "192.168.1.10:1510",
                "192.168.1.11:1510",
            )
        },
        &[
            "robot2.toml: mocap.server = \"192.168.1.11:1510\"",
            "robot1.toml says \"192.168.1.10:1510\"",
        ],
    );
    broken(
        "other-body",
        |d| {
            replace_in(
                &d.join("robot2.toml"),
                "rigid_body = 2",
                "rigid_body = \"create2\"",
            )
        },
        &[
            "robot2.toml: agent.rigid_body = \"create2\"",
            "agents.2.rigid_body is 2",
        ],
    );
}
