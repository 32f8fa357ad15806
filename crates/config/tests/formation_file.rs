//! Reading a formation file with its key files: every problem names the key and says what to do.

const TRIANGLE: &str = r#"name = "triangle"
key_file = "formation.key"

[agents.1]
delta_s = 0.0
ey_ref = 0.0
address = "127.0.0.1:7101"
neighbours = [2, 3]

[agents.2]
delta_s = -0.6
ey_ref = 0.25
address = "127.0.0.1:7102"
neighbours = [1, 3]

[agents.3]
delta_s = -0.6
ey_ref = -0.25
address = "127.0.0.1:7103"
neighbours = [1, 2]
"#;

#[test]
fn missing_key_file_names_the_key() {
    let dir = std::env::temp_dir().join(format!("spfc-formation-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("f.toml");
    std::fs::write(&f, TRIANGLE).unwrap();
    let e = spfc_config::read_formation(&f).unwrap_err();
    assert_eq!((e.key.as_str(), e.line), ("key_file", Some(2)));
    std::fs::write(dir.join("formation.key"), "abc").unwrap();
    let e = spfc_config::read_formation(&f).unwrap_err();
    assert!(e.allowed.contains("64 hex digits"), "{e}");
    use std::os::unix::fs::PermissionsExt;
    let key = dir.join("formation.key");
    std::fs::write(&key, format!("{}\n", "ab".repeat(32))).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = spfc_config::read_formation(&f).unwrap_err();
    assert!(e.allowed.contains("run `chmod 600"), "{e}");
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    // No station key: the operator could not be verified.
    let e = spfc_config::read_formation(&f).unwrap_err();
    assert_eq!(e.key, "station_key", "{e}");
    let station = spfc_wire::StationKey::from_seed(&[0x33; 32]).public();
    std::fs::write(
        dir.join("station.pub"),
        spfc_wire::to_hex32(&station.to_bytes()),
    )
    .unwrap();
    let with_station = format!("station_key = \"station.pub\"\n{TRIANGLE}");
    std::fs::write(&f, &with_station).unwrap();
    let ok = spfc_config::read_formation(&f).unwrap();
    assert_eq!(ok.members().len(), 3);
    assert_eq!(ok.operator, station);
    assert_eq!(ok.station_key_file, dir.join("station.pub"));
    // An all-zero group key only with test_keys = true.
    std::fs::write(&key, "00".repeat(32)).unwrap();
    let e = spfc_config::read_formation(&f).unwrap_err();
    assert!(e.allowed.contains("an all-zero key"), "{e}");
    std::fs::write(&f, format!("test_keys = true\n{with_station}")).unwrap();
    assert!(spfc_config::read_formation(&f).unwrap().test_keys);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn stop_keys_are_read_beside_the_file_and_each_problem_is_named() {
    let dir = std::env::temp_dir().join(format!("spfc-stop-keys-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    use std::os::unix::fs::PermissionsExt;
    let key = dir.join("formation.key");
    std::fs::write(&key, format!("{}\n", "ab".repeat(32))).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    let public = |seed: u8| spfc_wire::StationKey::from_seed(&[seed; 32]).public();
    for (file, seed) in [
        ("station.pub", 0x33),
        ("bridge.pub", 0x44),
        ("button.pub", 0x55),
    ] {
        std::fs::write(
            dir.join(file),
            spfc_wire::to_hex32(&public(seed).to_bytes()),
        )
        .unwrap();
    }
    let f = dir.join("f.toml");
    let with = |keys: &str| {
        std::fs::write(
            &f,
            format!("station_key = \"station.pub\"\nstop_keys = {keys}\n{TRIANGLE}"),
        )
        .unwrap();
        spfc_config::read_formation(&f)
    };
    let ok = with(r#"["bridge.pub", "button.pub"]"#).unwrap();
    assert_eq!(ok.stop_keys, [public(0x44), public(0x55)]);
    assert!(with("[]").unwrap().stop_keys.is_empty());
    let e = with(r#"["missing.pub"]"#).unwrap_err();
    assert_eq!((e.key.as_str(), e.line), ("stop_keys", Some(2)), "{e}");
    assert!(e.allowed.contains("cannot read"), "{e}");
    // The station's own key as a stop key: refused, it says why.
    let e = with(r#"["station.pub"]"#).unwrap_err();
    assert!(e.allowed.contains("a key of its own"), "{e}");
    std::fs::write(dir.join("bad.pub"), "00".repeat(31)).unwrap();
    let e = with(r#"["bad.pub"]"#).unwrap_err();
    assert_eq!(e.key, "stop_keys", "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
