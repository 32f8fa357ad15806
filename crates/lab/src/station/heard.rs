//! Plans the station hears but did not send itself: `spfc plan --send` (and the demo's first
//! path) also sends its signed plan to the formation's `station` address, so the page draws the
//! path the agents were given. Taken only with a valid station-key signature, newest number
//! first; the agents' own gate (start window, persisted number) is theirs, not the station's.

use super::live::Live;
use spfc_core::path::Path;
use spfc_wire::{OperatorKey, path_msg};

/// A signed plan heard on the station's socket.
#[derive(Debug, Clone)]
pub struct HeardPlan {
    pub number: u64,
    pub path: Path,
    pub start_unix_ns: u64,
}

/// The plan in `bytes` if it carries the station key's signature (checked outside the lock).
pub fn verify(bytes: &[u8], operator: &OperatorKey) -> Option<path_msg::Repr> {
    path_msg::Repr::parse_bytes(bytes, operator).ok()
}

impl Live {
    /// A signed plan (verified by [`verify`]): kept if newer than the last.
    pub fn heard_plan(&mut self, m: &path_msg::Repr) {
        if self.heard.as_ref().is_some_and(|h| h.number >= m.plan) {
            return;
        }
        if let Ok(path) = spfc_core::formation::path_from_message(m) {
            self.note_number(m.plan);
            self.heard = Some(HeardPlan {
                number: m.plan,
                path,
                start_unix_ns: m.start_unix_ns,
            });
        }
    }

    /// The plan the agents should drive: the newer of the station's own sent plan and the
    /// heard one (both are numbered by the station's counter).
    pub fn current_path(&self) -> Option<&Path> {
        let own = self.plan.as_ref().and_then(|p| Some((p.sent?, &p.path)));
        let heard = self.heard.as_ref().map(|h| (h.number, &h.path));
        let newest = match (own, heard) {
            (Some(o), Some(h)) => Some(if h.0 > o.0 { h } else { o }),
            (o, h) => o.or(h),
        };
        newest.map(|(_, p)| p)
    }

    /// The hash of [`Live::current_path`].
    pub fn current_plan_hash(&self) -> Option<u64> {
        self.current_path().map(spfc_core::formation::path_hash)
    }

    /// The path the formation stands on ([`Live::current_path`]) and the front agent's arc
    /// length on it: the one its state message reports when it drives that path, else the
    /// projection of its mocap pose.
    pub fn front_on_path(&self) -> Option<(Path, f64)> {
        let path = self.current_path()?;
        let hash = spfc_core::formation::path_hash(path);
        let front = self
            .agents
            .iter()
            .max_by(|a, b| a.delta_s.total_cmp(&b.delta_s))?;
        let reported = front
            .state
            .filter(|(m, _)| m.path_hash == hash && m.s.is_finite())
            .map(|(m, _)| m.s);
        let projected = front.pose.map(|(p, _)| {
            spfc_core::spatial::project(path, spfc_core::path::Pose2::new(p[0], p[1], p[2])).s
        });
        Some((path.clone(), reported.or(projected)?))
    }

    /// `"heard_path"` of `/api/state`: the last heard plan unless the station's own sent plan
    /// is newer (that one is `"path"`).
    pub fn heard_json(&self) -> serde_json::Value {
        let Some(h) = &self.heard else {
            return serde_json::Value::Null;
        };
        if self
            .plan
            .as_ref()
            .and_then(|p| p.sent)
            .is_some_and(|n| n >= h.number)
        {
            return serde_json::Value::Null;
        }
        let pts: Vec<[f64; 2]> = h
            .path
            .sample(0.05)
            .into_iter()
            .map(|(_, q, _)| [q.x, q.y])
            .collect();
        serde_json::json!({
            "plan": h.number, "id": self.short_id(h.number), "length": h.path.length(), "points": pts,
            "start_unix_ns": h.start_unix_ns,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_core::formation::Formation;
    use spfc_core::path::Pose2;
    use spfc_wire::Key;

    #[test]
    fn a_signed_plan_is_drawn_and_a_forged_or_older_one_is_not() {
        let text = include_str!("../../../../config/triangle/formation.toml");
        let f = Formation::parse("t.toml", text, Key::new(&[1; 32])).unwrap();
        let station = spfc_config::keys::test_station();
        let mut l = Live::new(&f);
        let path = |len: f64| Path::from_pieces(Pose2::new(0.0, 0.0, 0.0), &[(len, 0.0)]).unwrap();
        let signed = |n: u64, len: f64, key: &spfc_wire::StationKey| {
            let m = spfc_core::formation::path_message(&path(len), n, 5).unwrap();
            let mut b = [0u8; path_msg::MAX_LEN];
            let k = m.emit(&mut b, key).unwrap();
            b[..k].to_vec()
        };
        assert!(l.heard_json().is_null());
        let hear = |l: &mut Live, b: &[u8]| {
            if let Some(m) = verify(b, &f.operator) {
                l.heard_plan(&m);
            }
        };
        hear(&mut l, &signed(7, 1.0, &station));
        let j = l.heard_json();
        assert_eq!((&j["plan"], &j["length"]), (&7.into(), &1.0.into()));
        let last = j["points"].as_array().unwrap().last().unwrap().clone();
        assert!((last[0].as_f64().unwrap() - 1.0).abs() < 1e-9, "{last}");
        assert_eq!(
            l.current_plan_hash(),
            Some(spfc_core::formation::path_hash(&path(1.0)))
        );
        // Older number, or another key: not taken.
        hear(&mut l, &signed(6, 2.0, &station));
        let other = spfc_wire::StationKey::from_seed(&[9; 32]);
        hear(&mut l, &signed(8, 3.0, &other));
        assert_eq!(l.heard_json()["length"], 1.0);
        // A state message or garbage is no plan.
        hear(&mut l, &[0u8; 100]);
        assert_eq!(l.heard_json()["plan"], 7);
    }
}
