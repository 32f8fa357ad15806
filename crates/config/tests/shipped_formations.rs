//! The formations this repository ships load with their key files and match the thesis.

use spfc_core::formation::CapLimits;
use spfc_core::path::Pose2;

fn config_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

#[test]
fn shipped_formations_are_valid_and_match_the_thesis_tables() {
    for (dir, n) in [("triangle", 3), ("six", 6), ("twelve", 12)] {
        let file = config_dir().join(dir).join("formation.toml");
        let f = spfc_config::read_formation(&file).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(f.members().len(), n, "{dir}");
        for (i, m) in f.members().iter().enumerate() {
            assert_eq!(m.id as usize, i + 1);
            assert_eq!(m.address.port() as usize, 7100 + i + 1);
            assert!(m.address.ip().is_loopback());
        }
    }
    let six = spfc_config::read_formation(&config_dir().join("six/formation.toml")).unwrap();
    // Table 2-3.
    let ds: Vec<f64> = six.members().iter().map(|m| m.delta_s).collect();
    let ey: Vec<f64> = six.members().iter().map(|m| m.ey_ref).collect();
    assert_eq!(ds, [0.0, -0.25, -0.5, -1.0, -0.75, -0.5]);
    assert_eq!(ey, [0.0, -0.1, -0.1, 0.0, 0.1, 0.1]);
    let twelve = spfc_config::read_formation(&config_dir().join("twelve/formation.toml")).unwrap();
    // Table 2-4.
    let ds: Vec<f64> = twelve.members().iter().map(|m| m.delta_s).collect();
    let ey: Vec<f64> = twelve.members().iter().map(|m| m.ey_ref).collect();
    let ds6 = [0.0, 0.0, -0.5, -0.5, -1.0, -1.0];
    assert_eq!(ds[..6], ds6);
    assert_eq!(ds[6..], ds6);
    assert_eq!(ey[..6], [-0.08, 0.08, 0.08, -0.08, -0.08, 0.08]);
    assert_eq!(ey[6..], [-0.2, 0.2, -0.2, 0.2, -0.2, 0.2]);
    // Its lanes are drivable on a Dubins path of R = 0.5 m within the default limits; at
    // R = 0.24 m the ±0.2 m inner lanes come within 4 cm of the arc centre and are refused.
    for (radius, ok) in [(0.5, true), (0.24, false)] {
        let path = spfc_core::path::dubins::shortest(
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(3.0, 2.0, 0.0),
            radius,
        )
        .unwrap()
        .path;
        let r = twelve.check_path(&path, &CapLimits::default());
        assert_eq!(r.is_ok(), ok, "R = {radius}: {r:?}");
    }
}
