//! The Foxglove well-known schemas a recording uses, as serde values and their JSON Schemas,
//! so Foxglove and Lichtblick show a run as a 3D scene without configuration. JSON encoding
//! with a `jsonschema` schema is one of the encodings Foxglove reads for its well-known
//! schemas (docs.foxglove.dev, "Message schemas": `foxglove.FrameTransform`,
//! `foxglove.PoseInFrame`, `foxglove.SceneUpdate`; field names and types as there).
//! Only the fields spfc fills are typed; every array of a primitive is present (maybe empty).

use serde::Serialize;
use serde_json::{Value, json};

/// A timestamp as Foxglove's JSON encoding writes it.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Self {
        Time {
            sec: (ns / 1_000_000_000) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// A rotation by `theta` about +z (the floor frame is z-up).
    pub fn yaw(theta: f64) -> Self {
        let (s, c) = (theta / 2.0).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    /// A floor pose (x, y in m, θ in rad CCW) at height `z`.
    pub fn floor(x: f64, y: f64, theta: f64, z: f64) -> Self {
        Pose {
            position: Vector3 { x, y, z },
            orientation: Quaternion::yaw(theta),
        }
    }
}

/// `foxglove.FrameTransform`: where `child_frame_id` is in `parent_frame_id`.
#[derive(Debug, Clone, Serialize)]
pub struct FrameTransform<'a> {
    pub timestamp: Time,
    pub parent_frame_id: &'a str,
    pub child_frame_id: &'a str,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `foxglove.PoseInFrame`.
#[derive(Debug, Clone, Serialize)]
pub struct PoseInFrame<'a> {
    pub timestamp: Time,
    pub frame_id: &'a str,
    pub pose: Pose,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

impl Color {
    /// A distinct colour per agent (1-based), from a small qualitative palette.
    pub fn agent(id: u32) -> Self {
        const P: [(f64, f64, f64); 6] = [
            (0.12, 0.47, 0.71),
            (1.0, 0.50, 0.05),
            (0.17, 0.63, 0.17),
            (0.84, 0.15, 0.16),
            (0.58, 0.40, 0.74),
            (0.55, 0.34, 0.29),
        ];
        let (r, g, b) = P[(id.max(1) as usize - 1) % P.len()];
        Color { r, g, b, a: 1.0 }
    }
}

/// `foxglove.LinePrimitive` (type 0 = line strip, 2 = line list).
#[derive(Debug, Clone, Serialize)]
pub struct LinePrimitive {
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

/// `foxglove.CylinderPrimitive` (also used for the robot's footprint).
#[derive(Debug, Clone, Serialize)]
pub struct CylinderPrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub bottom_scale: f64,
    pub top_scale: f64,
    pub color: Color,
}

/// `foxglove.SpherePrimitive`.
#[derive(Debug, Clone, Serialize)]
pub struct SpherePrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

/// `foxglove.TextPrimitive`.
#[derive(Debug, Clone, Serialize)]
pub struct TextPrimitive {
    pub pose: Pose,
    pub billboard: bool,
    pub font_size: f64,
    pub scale_invariant: bool,
    pub color: Color,
    pub text: String,
}

/// `foxglove.SceneEntity`: the primitives kinds spfc draws; the others are written empty.
#[derive(Debug, Clone, Serialize)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    /// Zero: until replaced or deleted.
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<Value>,
    pub arrows: Vec<Value>,
    pub cubes: Vec<Value>,
    pub spheres: Vec<SpherePrimitive>,
    pub cylinders: Vec<CylinderPrimitive>,
    pub lines: Vec<LinePrimitive>,
    pub triangles: Vec<Value>,
    pub texts: Vec<TextPrimitive>,
    pub models: Vec<Value>,
}

impl SceneEntity {
    pub fn new(timestamp: Time, frame_id: &str, id: &str) -> Self {
        SceneEntity {
            timestamp,
            frame_id: frame_id.into(),
            id: id.into(),
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: true,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// `foxglove.SceneUpdate`: entities added or replaced (no deletions are ever sent).
#[derive(Debug, Clone, Serialize)]
pub struct SceneUpdate {
    pub deletions: Vec<Value>,
    pub entities: Vec<SceneEntity>,
}

/// A path as a grey line strip in the floor frame, one point every 2 cm.
pub fn path_entity(path: &spfc_core::path::Path, t: Time, id: &str) -> SceneEntity {
    let mut e = SceneEntity::new(t, crate::recording::WORLD, id);
    let n = ((path.length() / 0.02).ceil() as usize).max(1);
    let points = (0..=n)
        .map(|i| {
            let p = path.pose(path.length() * i as f64 / n as f64);
            Vector3 {
                x: p.x,
                y: p.y,
                z: 0.0,
            }
        })
        .collect();
    e.lines.push(LinePrimitive {
        kind: 0,
        pose: Pose::floor(0.0, 0.0, 0.0, 0.0),
        thickness: 0.01,
        scale_invariant: false,
        points,
        color: Color {
            r: 0.6,
            g: 0.6,
            b: 0.6,
            a: 1.0,
        },
        colors: Vec::new(),
        indices: Vec::new(),
    });
    e
}

fn time_schema() -> Value {
    json!({"type": "object", "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
    }})
}

fn vector3_schema() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}
    }})
}

fn quaternion_schema() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}
    }})
}

fn pose_schema() -> Value {
    json!({"type": "object", "properties": {
        "position": vector3_schema(), "orientation": quaternion_schema()
    }})
}

fn color_schema() -> Value {
    json!({"type": "object", "properties": {
        "r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}
    }})
}

/// The JSON Schema of each Foxglove schema used, by name.
pub fn schema(name: &str) -> Option<Value> {
    let s = match name {
        "foxglove.FrameTransform" => json!({
            "title": name, "type": "object", "properties": {
                "timestamp": time_schema(),
                "parent_frame_id": {"type": "string"},
                "child_frame_id": {"type": "string"},
                "translation": vector3_schema(),
                "rotation": quaternion_schema()
            }
        }),
        "foxglove.PoseInFrame" => json!({
            "title": name, "type": "object", "properties": {
                "timestamp": time_schema(),
                "frame_id": {"type": "string"},
                "pose": pose_schema()
            }
        }),
        "foxglove.SceneUpdate" => {
            let array = |items: Value| json!({"type": "array", "items": items});
            let any = json!({"type": "object"});
            let line = json!({"type": "object", "properties": {
                "type": {"type": "integer", "minimum": 0, "maximum": 2},
                "pose": pose_schema(), "thickness": {"type": "number"},
                "scale_invariant": {"type": "boolean"},
                "points": array(vector3_schema()), "color": color_schema(),
                "colors": array(color_schema()), "indices": array(json!({"type": "integer"}))
            }});
            let cylinder = json!({"type": "object", "properties": {
                "pose": pose_schema(), "size": vector3_schema(),
                "bottom_scale": {"type": "number"}, "top_scale": {"type": "number"},
                "color": color_schema()
            }});
            let sphere = json!({"type": "object", "properties": {
                "pose": pose_schema(), "size": vector3_schema(), "color": color_schema()
            }});
            let text = json!({"type": "object", "properties": {
                "pose": pose_schema(), "billboard": {"type": "boolean"},
                "font_size": {"type": "number"}, "scale_invariant": {"type": "boolean"},
                "color": color_schema(), "text": {"type": "string"}
            }});
            let entity = json!({"type": "object", "properties": {
                "timestamp": time_schema(), "frame_id": {"type": "string"},
                "id": {"type": "string"}, "lifetime": time_schema(),
                "frame_locked": {"type": "boolean"},
                "metadata": array(any.clone()), "arrows": array(any.clone()),
                "cubes": array(any.clone()), "spheres": array(sphere),
                "cylinders": array(cylinder), "lines": array(line),
                "triangles": array(any.clone()), "texts": array(text),
                "models": array(any.clone())
            }});
            json!({
                "title": name, "type": "object", "properties": {
                    "deletions": array(any),
                    "entities": array(entity)
                }
            })
        }
        _ => return None,
    };
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_quaternion_is_a_rotation_about_z() {
        // 90°: (0, 0, sin 45°, cos 45°).
        let q = Quaternion::yaw(std::f64::consts::FRAC_PI_2);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((q.z - h).abs() < 1e-12 && (q.w - h).abs() < 1e-12 && q.x == 0.0);
    }

    #[test]
    fn times_split_into_seconds_and_nanoseconds() {
        assert_eq!(
            Time::from_ns(1_700_000_000_123_456_789),
            Time {
                sec: 1_700_000_000,
                nsec: 123_456_789
            }
        );
    }

    #[test]
    fn every_field_a_value_writes_is_in_its_schema() {
        let t = Time::from_ns(5);
        let e = SceneEntity::new(t, "world", "x");
        let v = serde_json::to_value(SceneUpdate {
            deletions: vec![],
            entities: vec![e],
        })
        .unwrap();
        let s = schema("foxglove.SceneUpdate").unwrap();
        let props = &s["properties"]["entities"]["items"]["properties"];
        for k in v["entities"][0].as_object().unwrap().keys() {
            assert!(props.get(k).is_some(), "{k} missing from the schema");
        }
        let f = serde_json::to_value(FrameTransform {
            timestamp: t,
            parent_frame_id: "world",
            child_frame_id: "agent1",
            translation: Vector3 {
                x: 1.0,
                y: 2.0,
                z: 0.0,
            },
            rotation: Quaternion::yaw(0.0),
        })
        .unwrap();
        let s = schema("foxglove.FrameTransform").unwrap();
        for k in f.as_object().unwrap().keys() {
            assert!(s["properties"].get(k).is_some(), "{k}");
        }
    }
}
