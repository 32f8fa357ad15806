//! Paths from a segment file, for paths that are not Dubins.
//!
//! ```toml
//! start = [0.0, 0.0, 90.0]          # x (m), y (m), heading (deg)
//! [[segment]]
//! kind = "line"                     # "line" | "left" | "right"
//! length = 2.0                      # m
//! [[segment]]
//! kind = "left"
//! length = 1.5708
//! radius = 0.5                      # m, required for arcs
//! ```

use super::{Path, Pose2};
use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRepr {
    start: [f64; 3],
    #[serde(default)]
    segment: Vec<SegmentRepr>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentRepr {
    kind: String,
    length: f64,
    radius: Option<f64>,
}

/// Parse a segment file's text; `origin` names it in errors.
pub fn parse(origin: &str, text: &str) -> Result<Path, String> {
    let f: FileRepr = toml::from_str(text).map_err(|e| format!("{origin}: {e}"))?;
    let [x, y, h] = f.start;
    let mut pieces = Vec::with_capacity(f.segment.len());
    for (i, s) in f.segment.iter().enumerate() {
        let key = format!("{origin}: segment[{i}]");
        let kappa = match s.kind.as_str() {
            "line" => 0.0,
            "left" | "right" => {
                let r = s
                    .radius
                    .ok_or_else(|| format!("{key}.radius: required for kind = {:?}", s.kind))?;
                if !(r.is_finite() && r > 0.0) {
                    return Err(format!("{key}.radius = {r}: must be a finite number > 0"));
                }
                if s.kind == "left" { 1.0 / r } else { -1.0 / r }
            }
            other => {
                return Err(format!(
                    "{key}.kind = {other:?}: allowed are \"line\", \"left\", \"right\""
                ));
            }
        };
        if !(s.length.is_finite() && s.length >= 0.0) {
            return Err(format!(
                "{key}.length = {}: must be a finite number ≥ 0",
                s.length
            ));
        }
        pieces.push((s.length, kappa));
    }
    Path::from_pieces(Pose2::new(x, y, h.to_radians()), &pieces)
        .map_err(|e| format!("{origin}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_path_is_the_same_type() {
        let p = parse(
            "t.toml",
            "start = [0, 0, 0]\n[[segment]]\nkind = \"line\"\nlength = 1\n[[segment]]\nkind = \"left\"\nlength = 0.7853981633974483\nradius = 0.5\n",
        )
        .unwrap();
        let e = p.end_pose();
        assert!((e.x - 1.5).abs() < 1e-12 && (e.y - 0.5).abs() < 1e-12);
        assert_eq!(p.curvature(1.2), 2.0);
    }

    #[test]
    fn errors_name_file_key_and_value() {
        let e = parse(
            "p.toml",
            "start = [0, 0, 0]\n[[segment]]\nkind = \"zigzag\"\nlength = 1\n",
        )
        .unwrap_err();
        assert!(
            e.contains("p.toml") && e.contains("segment[0].kind") && e.contains("zigzag"),
            "{e}"
        );
        let e = parse(
            "p.toml",
            "start = [0, 0, 0]\n[[segment]]\nkind = \"left\"\nlength = 1\n",
        )
        .unwrap_err();
        assert!(e.contains("segment[0].radius"), "{e}");
        let e = parse("p.toml", "start = [0, 0]\n").unwrap_err();
        assert!(e.contains("p.toml"), "{e}");
    }
}
