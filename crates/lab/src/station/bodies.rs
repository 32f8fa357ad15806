//! Which mocap rigid body is which agent. By default the rigid body whose NatNet id is the
//! agent id (the lab's convention); a formation member may name another with
//! `rigid_body = ID` or `rigid_body = "NAME"` (a name is looked up in Motive's model list
//! once per connection).

use spfc_core::formation::{BodyRef, Member};

/// Does any member name its rigid body by name (so the model list must be asked for)?
pub fn needs_names(members: &[Member]) -> bool {
    members
        .iter()
        .any(|m| matches!(m.rigid_body, Some(BodyRef::Name(_))))
}

/// (rigid body id, agent id) for every member, names resolved with Motive's `names`
/// ((id, name) of each rigid body). The error names the agent and what Motive has.
pub fn resolve(members: &[Member], names: &[(i32, String)]) -> Result<Vec<(i32, u32)>, String> {
    members
        .iter()
        .map(|m| match &m.rigid_body {
            None => Ok((m.id as i32, m.id)),
            Some(BodyRef::Id(b)) => Ok((*b, m.id)),
            Some(BodyRef::Name(n)) => names
                .iter()
                .find(|(_, k)| k == n)
                .map(|(b, _)| (*b, m.id))
                .ok_or_else(|| {
                    let known: Vec<&str> = names.iter().map(|(_, k)| k.as_str()).collect();
                    format!(
                        "agent {}: rigid_body = {n:?}: Motive has no such rigid body (it has \
                         {known:?})",
                        m.id
                    )
                }),
        })
        .collect()
}

/// The agent tracked as rigid body `body`.
pub fn agent_of(map: &[(i32, u32)], body: i32) -> Option<u32> {
    map.iter().find(|(b, _)| *b == body).map(|(_, a)| *a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use spfc_core::formation::Formation;
    use spfc_wire::Key;

    fn with(lines: &[(&str, &str)]) -> Result<Formation, spfc_core::input::ConfigError> {
        let mut text = include_str!("../../../../config/triangle/formation.toml").to_string();
        for (after, line) in lines {
            text = text.replacen(after, &format!("{after}\n{line}"), 1);
        }
        Formation::parse("t.toml", &text, Key::new(&[1; 32]))
    }

    #[test]
    fn rigid_bodies_by_default_id_explicit_id_or_name() {
        let f = with(&[
            ("[agents.2]", "rigid_body = 12"),
            ("[agents.3]", "rigid_body = \"create3\""),
        ])
        .unwrap();
        assert!(needs_names(f.members()));
        let names = vec![(12, "create2".to_string()), (33, "create3".to_string())];
        let map = resolve(f.members(), &names).unwrap();
        assert_eq!(map, [(1, 1), (12, 2), (33, 3)]);
        assert_eq!(agent_of(&map, 33), Some(3));
        // Body 2 is nobody now (agent 2 is body 12).
        assert_eq!(agent_of(&map, 2), None);
        let e = resolve(f.members(), &names[..1]).unwrap_err();
        assert!(
            e.contains("agent 3") && e.contains("create3") && e.contains("create2"),
            "{e}"
        );
        let plain = with(&[]).unwrap();
        assert!(!needs_names(plain.members()));
        assert_eq!(
            resolve(plain.members(), &[]).unwrap(),
            [(1, 1), (2, 2), (3, 3)]
        );
    }

    #[test]
    fn bad_or_shared_rigid_bodies_are_refused_with_the_key() {
        let e = with(&[("[agents.2]", "rigid_body = -1")]).unwrap_err();
        assert_eq!(e.key, "agents.2.rigid_body", "{e}");
        let e = with(&[("[agents.2]", "rigid_body = \"\"")]).unwrap_err();
        assert_eq!(e.key, "agents.2.rigid_body", "{e}");
        // Agent 3 as body 1, which agent 1 is by default.
        let e = with(&[("[agents.3]", "rigid_body = 1")]).unwrap_err();
        assert_eq!(e.key, "agents.3.rigid_body", "{e}");
        assert!(e.allowed.contains("agent 1"), "{e}");
        let e = with(&[
            ("[agents.2]", "rigid_body = \"r\""),
            ("[agents.3]", "rigid_body = \"r\""),
        ])
        .unwrap_err();
        assert_eq!(e.key, "agents.3.rigid_body", "{e}");
    }
}
